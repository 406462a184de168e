"""The shading styles as materials: styled copies of the user's materials, OSL support, relief-map and lit-sphere images, Pick Shape, the asset library, and display colours."""

from . import osl_support  # noqa: E402,F401  (registers the node builder's 'script' key)
