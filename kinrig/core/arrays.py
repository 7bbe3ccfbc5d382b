"""Array type aliases shared by every module (one definition, one meaning each)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Double-precision arrays: joint angles, positions, Jacobians, transforms.
FloatArray = NDArray[np.float64]
#: Arrays in a working precision chosen by the caller (skinning runs in float32 or float64).
RealArray = NDArray[np.floating]
#: Index arrays: qpos/dof addresses, body and site ids, servo ticks.
IntArray = NDArray[np.int64]
