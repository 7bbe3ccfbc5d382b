"""The model core: the rig and its rotations, poses, names in the model, and the rig → MJCF converter.

:mod:`~kinrig.core.rig` (skeleton, mesh, weights, limits), :mod:`~kinrig.core.rotations` (Euler, matrices,
quaternions), :mod:`~kinrig.core.mjcf` (the converter), :mod:`~kinrig.core.naming` (what kinrig names in a model),
:mod:`~kinrig.core.pose` (rest pose, joint frames), :mod:`~kinrig.core.normals` (mesh normals),
:mod:`~kinrig.core.errors`, :mod:`~kinrig.core.arrays`. Imports nothing else of kinrig.
"""
