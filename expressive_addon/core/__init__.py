"""Pure NumPy core of the expressive rendering extension.

Nothing in this package imports ``bpy``. Conventions shared by every module:

* Images are NumPy arrays with row 0 at the *top* of the picture (screen order);
  shape (H, W) or (H, W, C), float32 unless stated.
* Camera space: x right, y up, z toward the camera. Image-plane vectors are
  (x, y) with y *up*, so a step of +1 in y is a step of -1 in row index.
* Depth is the distance along the view axis; background pixels hold +inf.
* Curvature is reported convex = positive (the thesis uses the opposite sign).
"""
