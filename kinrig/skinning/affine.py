"""Per-vertex affine maps in the layout the blends produce: ``maps`` of shape (12, V).

Row ``4·i + c`` holds entry (i, c) of each vertex's 3×4 matrix [L | t], and a vertex's map sends
p ↦ L p + t. Coordinates are stored one row per axis, (3, V) "structure of arrays": every step then runs
over contiguous length-V rows, the steps work on whole blocks of rows, and they write into preallocated
buffers (the costs behind this: docs/skinning.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def apply(maps: Array, vectors: Array, out: Array, translate: bool = True) -> Array:
    """out (3, V) = L v + t (``translate``) or L v, for rest points or directions ``vectors`` (3, V).

    out_i = Σ_c L_ic v_c (+ t_i), the sum as one ``einsum`` over the (3, 3, V) block of L (one pass).
    """
    blocks = maps.reshape(3, 4, -1)
    np.einsum("icv,cv->iv", blocks[:, :3], vectors, out=out)
    if translate:
        out += blocks[:, 3]
    return out


def apply_homogeneous(maps: Array, points: Array, out: Array) -> Array:
    """out (3, V) = [L | t] [p; 1] for homogeneous rest points ``points`` (4, V) (last row ones).

    The translation rides in the same contraction: one pass instead of :func:`apply`'s product and sum.
    """
    return np.einsum("icv,cv->iv", maps.reshape(3, 4, -1), points, out=out)


def normalise(vectors: Array, scratch: Array) -> Array:
    """Scale each column of ``vectors`` (3, V) to unit length in place (zero columns stay zero).

    ``scratch`` is a length-V buffer of the working dtype.
    """
    np.einsum("iv,iv->v", vectors, vectors, out=scratch)
    np.sqrt(scratch, out=scratch)
    np.maximum(scratch, np.finfo(scratch.dtype).tiny, out=scratch)  # a degenerate vertex keeps 0, not NaN
    np.divide(vectors, scratch, out=vectors)
    return vectors
