"""Augmentation: more training hairstyles from each extracted one (a left-right mirror image)."""

from __future__ import annotations

import numpy as np


def mirror_strands(strands, center):
    """Reflect strands left-right (x -> 2 cx - x) about the scalp centre.

    Parameters
    ----------
    strands : list of (k_i, 3) float arrays
    center : (3,) float

    Returns
    -------
    list of (k_i, 3) float arrays
    """
    out = []
    for s in strands:
        m = np.array(s, np.float64, copy=True)
        m[:, 0] = 2.0 * center[0] - m[:, 0]
        out.append(m)
    return out
