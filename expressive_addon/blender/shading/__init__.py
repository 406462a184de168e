"""The shading styles as materials: styled copies of the user's materials, OSL support, relief-map and lit-sphere images, Pick Shape, the asset library, and display colours."""
