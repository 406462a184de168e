"""The Python lines stage: line layers drawn on a frame's passes, written as images (the reference of the compositor lines, and the path for external passes)."""
