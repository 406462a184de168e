"""Deterministic builders of the demo scenes; the .blend files they write are not tracked."""
