"""Automatic skinning weights: bone heat diffusion (Baran & Popović 2007) on the cotangent Laplacian."""

from kinrig.skinning.weights.bones import Bones
from kinrig.skinning.weights.heat import bone_heat_weights
from kinrig.skinning.weights.laplacian import cotangent_laplacian

__all__ = ["Bones", "bone_heat_weights", "cotangent_laplacian"]
