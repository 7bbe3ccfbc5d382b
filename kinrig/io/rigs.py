"""One place that reads a rig from a file, whatever its format: a CS520 bundle (``skin.config`` or its folder)
or a skinned glTF 2.0 character (``.glb``/``.gltf``, :mod:`kinrig.io.gltf_import`); ``limits`` (a joint info
file, the bundle's jointInfo format) adds joint limits, stiffness and orientation handles to either."""

from __future__ import annotations

from pathlib import Path

from kinrig.core.rig import Rig
from kinrig.io.bundle import load_bundle, read_joint_info
from kinrig.io.gltf_import import SUFFIXES, load_gltf


def is_gltf(path: str | Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


def load_rig(path: str | Path, limits: str | Path | None = None) -> Rig:
    """The rig at ``path`` (module docstring); every defect one InputError naming the file."""
    rig = load_gltf(path) if is_gltf(path) else load_bundle(path)
    if limits is not None:
        info = read_joint_info(Path(limits), rig.num_joints)
        rig.limits = info.limits
        rig.stiffness = {**rig.stiffness, **info.stiffness}
        rig.orient = sorted(set(rig.orient) | set(info.orient))
    return rig
