# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender entry point of the Expressive Rendering extension.

The extension's code lives in the ``expressive_addon`` package beside this
file; Blender loads this file because it sits next to ``blender_manifest.toml``.
"""

from .expressive_addon import register, unregister  # noqa: F401
