"""The module paths of kinrig before its layered layout, kept importable with a DeprecationWarning.

``import kinrig.pose`` (say) finds :mod:`kinrig.core.pose`, warns once, and is that same module object, so code
written against the old paths keeps working until it moves. Nothing in kinrig imports these names.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

#: old dotted path → the module that replaced it
MOVED: dict[str, str] = {
    "kinrig.errors": "kinrig.core.errors",
    "kinrig.arrays": "kinrig.core.arrays",
    "kinrig.rotations": "kinrig.core.rotations",
    "kinrig.rig": "kinrig.core.rig",
    "kinrig.naming": "kinrig.core.naming",
    "kinrig.pose": "kinrig.core.pose",
    "kinrig.mjcf": "kinrig.core.mjcf",
    "kinrig.skinning.normals": "kinrig.core.normals",
    "kinrig.textfile": "kinrig.io.textfile",
    "kinrig.atomic": "kinrig.io.atomic",
    "kinrig.bundle": "kinrig.io.bundle",
    "kinrig.obj": "kinrig.io.obj",
    "kinrig.clip": "kinrig.io.clip",
    "kinrig.bvh": "kinrig.io.bvh",
    "kinrig.bvh_export": "kinrig.io.bvh_export",
    "kinrig.gltf": "kinrig.io.gltf",
    "kinrig.paths": "kinrig.io.paths",
    "kinrig.progress": "kinrig.io.progress",
    "kinrig.weights.bones": "kinrig.skinning.weights.bones",
    "kinrig.weights.heat": "kinrig.skinning.weights.heat",
    "kinrig.weights.laplacian": "kinrig.skinning.weights.laplacian",
    "kinrig.weights.visibility": "kinrig.skinning.weights.visibility",
    "kinrig.weights": "kinrig.skinning.weights",
    "kinrig.viewer.character": "kinrig.scene.character",
    "kinrig.viewer.handles": "kinrig.scene.handles",
    "kinrig.viewer.playback": "kinrig.scene.playback",
    "kinrig.viewer.scene": "kinrig.scene.display",
    "kinrig.viewer.script": "kinrig.scene.script",
    "kinrig.viewer.session": "kinrig.scene.session",
    "kinrig.viewer.stage": "kinrig.scene.stage",
    "kinrig.viewer.weights_cache": "kinrig.scene.weights_cache",
    "kinrig.viewer.render": "kinrig.render.offscreen",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(f"{spec.name} is now {self.new}; the old path will go", DeprecationWarning, stacklevel=2)
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:
        pass  # already executed under its new name


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: object, target: object = None) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        return None if new is None else importlib.machinery.ModuleSpec(fullname, _Alias(new))


def install() -> None:
    """Put the finder first on ``sys.meta_path`` (once): an old submodule path such as ``kinrig.weights.heat``
    would otherwise be found again under the aliased package and run twice."""
    if not any(isinstance(finder, _Finder) for finder in sys.meta_path):
        sys.meta_path.insert(0, _Finder())
