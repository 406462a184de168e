import sys
from pathlib import Path

# The repository root (for ``expressive_addon``) and this folder (for shared
# test helpers such as ``bpy_scenes``) are importable from every test.
TESTS = Path(__file__).resolve().parent
for p in (str(TESTS.parent), str(TESTS)):
    if p not in sys.path:
        sys.path.insert(0, p)
