"""Operators, panels and properties."""
