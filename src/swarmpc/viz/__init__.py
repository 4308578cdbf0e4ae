"""Figures, animation and the 3D viewer (matplotlib is imported only here)."""
