"""Bundles: groups of filaments that stay within a distance of each other.
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.analysis.pairs import pairwise_distances


# ----------------------------------------------------------------------------- n filaments
def bundles(com, threshold: float):
    """Bundles: connected components of filaments whose COMs are closer than ``threshold``.

    Parameters
    ----------
    com : (..., F, 3) [b]
    threshold : float > 0 [b]

    Returns
    -------
    labels : ndarray (..., F) int
        Component label of each filament = smallest filament index in its component.
    n_bundles : ndarray (...) int
        Number of components (1 = all filaments in one bundle).

    Transitive closure by repeated boolean squaring of the adjacency matrix,
    vectorised over frames (⌈log₂ F⌉ matrix products).
    """
    thr = float(threshold)
    if not thr > 0:
        raise ValueError(f"threshold: must be > 0, got {threshold!r}")
    d = pairwise_distances(com)
    F = d.shape[-1]
    reach = (d < thr) | np.eye(F, dtype=bool)
    for _ in range(max(1, math.ceil(math.log2(max(F, 2))))):
        reach = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
    labels = np.argmax(reach, axis=-1)
    n_b = np.sum(labels == np.arange(F), axis=-1)
    return labels, n_b


def bundle_census(labels):
    """Bundles of two or more filaments and single filaments, from :func:`bundles` labels.

    ``labels``: (..., F) int.  Returns (n_bundles, n_single, largest), each (...) int:
    the number of components with ≥ 2 filaments, the number of filaments in no
    bundle, and the size of the largest component (1 when every filament is alone).
    """
    lab = np.asarray(labels)
    F = lab.shape[-1]
    sizes = np.sum(lab[..., :, None] == np.arange(F), axis=-2)  # (..., F): size of the component led by f
    return (np.sum(sizes >= 2, axis=-1), np.sum(sizes == 1, axis=-1), np.max(sizes, axis=-1))
