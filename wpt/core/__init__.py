"""The shading core: NDFs, material kinds, tables and the shared shading maths (Warp functions)."""
