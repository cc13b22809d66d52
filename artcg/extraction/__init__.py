"""Extraction: meshes -> generative inputs on the root grid (selection), datasets, the synthetic truth, and the fidelity measures of what was extracted."""
