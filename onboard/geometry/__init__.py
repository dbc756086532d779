"""Planar and 3-D geometry: convex polygons and their buffers, cuboids."""
