# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m expressive_addon render FILE.blend --frames 1-48 --output DIR``: see :mod:`.cli`."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
