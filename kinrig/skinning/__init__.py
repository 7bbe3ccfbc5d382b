"""Skinning: the rest mesh deformed by the joints' current MuJoCo frames.

- :mod:`~kinrig.skinning.lbs` linear blend skinning, :mod:`~kinrig.skinning.dqs` dual quaternion skinning
  (Kavan et al. 2007); both reduce a frame to one affine map per vertex (:mod:`~kinrig.skinning.affine`);
- :mod:`~kinrig.core.normals` area-weighted vertex normals of a triangle mesh;
- :class:`Skinner` caches the weights layout and the rest data, so a frame costs only the blend;
- :mod:`~kinrig.skinning.native` MuJoCo's own skin of the same rig (a reference and a speed peer).
"""

from kinrig.core.normals import VertexNormals
from kinrig.skinning.dqs import DualQuaternionBlend
from kinrig.skinning.lbs import LinearBlend
from kinrig.skinning.skinner import DEFAULT_NORMALS, METHODS, NORMALS, Skinner

__all__ = ["DEFAULT_NORMALS", "METHODS", "NORMALS", "DualQuaternionBlend", "LinearBlend", "Skinner", "VertexNormals"]
