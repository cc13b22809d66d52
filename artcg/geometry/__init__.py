"""Geometry: hair meshes, quads, edge loops, strands, the scalp, scalp repair and hair cards (numpy, trimesh for mesh files)."""
