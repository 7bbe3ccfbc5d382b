"""The characters the benchmarks run on, loaded one way, and the poses and target paths they share.

Names are those of :func:`kinrig.io.paths.character_bundle`: the bundled ``critter``, and the course's
``armadillo``, ``hand`` and ``dragon`` (read in place from ``$KINRIG_COURSE_DATA`` or ``../shared/data/cs520``
beside the checkout kinrig is imported from).
"""

from __future__ import annotations

import importlib
import sys
import warnings
from pathlib import Path
from types import ModuleType

import mujoco
import numpy as np

from kinrig.core.pose import rest_qpos
from kinrig.core.rig import Rig
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import character_bundle, find_course_data
from kinrig.scene.character import Character, load_character

#: the checkout these benchmarks belong to (its tests/ holds helpers they share with the tests)
ROOT = Path(__file__).resolve().parents[2]


def rig(name: str) -> Rig:
    """The bundle ``name`` (its loader's warnings, e.g. the dragon's missing weights file, kept quiet)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_bundle(character_bundle(name))


def character(name: str) -> Character:
    """The character ``name`` as the viewer stages it (model, weights, handles)."""
    return load_character(character_bundle(name), verbose=False)


def course_has(name: str) -> bool:
    """Whether the course's bundle ``name`` is here (benchmarks that can run without it skip it)."""
    course = find_course_data()
    return course is not None and (course / name / "skin.config").is_file()


#: the shared robots' MJCF files by name, relative to the shared robots folder
ROBOT_FILES = {
    "op3": "op3/op3.xml",
    "toddlerbot": "toddlerbot/toddy_mocap.xml",
    "gym_humanoid": "gym_humanoid/humanoid.xml",
}


def robot_path(name: str) -> Path | None:
    """The shared robot ``name``'s MJCF (``../shared/data/robots`` beside the checkout), None when absent."""
    path = ROOT.parent / "shared" / "data" / "robots" / ROBOT_FILES[name]
    return path if path.is_file() else None


def seeded_qpos(model: mujoco.MjModel, count: int, spread: float, seed: int) -> list[np.ndarray]:
    """``count`` poses: rest + uniform(−spread, spread) radians on every coordinate, from ``seed``."""
    rng = np.random.default_rng(seed)
    rest = rest_qpos(model)
    return [rest + rng.uniform(-spread, spread, model.nq) for _ in range(count)]


#: the circling target's radius, as a share of the character's size
CIRCLE_RADIUS = 0.05


def circle(rest: np.ndarray, size: float, t: float) -> np.ndarray:
    """The targets ``rest`` with the first one moved along a vertical circle of radius CIRCLE_RADIUS × ``size``,
    one turn a second, starting (t = 0) at its rest position: what a drag in the viewer does, without a mouse."""
    targets = rest.copy()
    targets[0] += CIRCLE_RADIUS * size * np.array([np.cos(2 * np.pi * t) - 1.0, 0.0, np.sin(2 * np.pi * t)])
    return targets


def test_helper(name: str) -> ModuleType:
    """A helper module from the checkout's tests/ (the Xvfb starter, the emulator's puppet configs)."""
    folder = str(ROOT / "tests")
    if folder not in sys.path:
        sys.path.append(folder)
    return importlib.import_module(name)
