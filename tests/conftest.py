"""Shared fixtures: the course's bundles (read in place: kinrig.io.paths.find_course_data) and a small synthetic rig."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from kinrig.core.mjcf import build_model
from kinrig.core.pose import rest_qpos
from kinrig.core.rig import Rig, SkinWeights
from kinrig.core.rotations import ROTATE_ORDERS
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import find_course_data

COURSE_BUNDLES = ("armadillo", "hand", "dragon")


#: The repository checkout the tests run from (they use its tools/, README and top-level data).
ROOT = Path(__file__).resolve().parent.parent


def course_config(name: str) -> Path:
    """skin.config of course bundle ``name``; skips the test when the course's bundles are not here."""
    folder = find_course_data()
    path = folder / name / "skin.config" if folder is not None else None
    if path is None or not path.exists():
        pytest.skip(f"course bundle {name} not found (set KINRIG_COURSE_DATA)")
    return path


def load_course(name: str) -> Rig:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dragon's missing weights file
        return load_bundle(course_config(name))


@pytest.fixture(scope="session")
def course_rigs() -> dict[str, Rig]:
    return {name: load_course(name) for name in COURSE_BUNDLES}


def synthetic_rig(seed: int = 0) -> Rig:
    """A branching 8-joint skeleton using every rotate order, with non-zero orients and rest angles,
    a small closed mesh (an octahedron per joint) and weights."""
    rng = np.random.default_rng(seed)
    parents = np.array([-1, 0, 1, 2, 1, 4, 0, 6])
    count = parents.size
    translations = rng.uniform(-1, 1, (count, 3))
    translations[0] = [0.1, 0.2, 0.3]
    euler = rng.uniform(-60, 60, (count, 3))
    orients = rng.uniform(-90, 90, (count, 3))
    orders = [ROTATE_ORDERS[i % 6] for i in range(count)]
    octahedron = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * 0.2
    faces_one = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    rig = Rig(parents, translations, euler, orients, orders, np.zeros((0, 3)), np.zeros((0, 3), int), None, [3, 5, 7])
    centres = rig.rest_joint_positions()
    vertices = np.vstack([centres[j] + octahedron for j in range(count)])
    faces = np.vstack([faces_one + 6 * j for j in range(count)])
    vertex = np.repeat(np.arange(vertices.shape[0]), 2)
    joint = np.stack([np.repeat(np.arange(count), 6), np.repeat(parents.clip(0), 6)], axis=1).ravel()
    weight = np.tile([0.75, 0.25], vertices.shape[0])
    weights = SkinWeights.from_triples(vertex, joint, weight, vertices.shape[0], count)
    return Rig(parents, translations, euler, orients, orders, vertices, faces, weights, [3, 5, 7])


@pytest.fixture(scope="module")
def armadillo_skeleton() -> mujoco.MjModel:
    """The course armadillo's model without its mesh (skips when the course's bundles are absent)."""
    return build_model(load_course("armadillo"), mesh=False)


def random_poses(model: mujoco.MjModel, count: int, seed: int = 0, spread_deg: float = 30.0) -> np.ndarray:
    """(count, nq) poses drawn uniformly within the joint ranges (free hinges: ±spread_deg about rest)."""
    rng = np.random.default_rng(seed)
    rest = rest_qpos(model)
    low, high = rest - math.radians(spread_deg), rest + math.radians(spread_deg)
    for j in range(model.njnt):
        if model.jnt_limited[j]:
            a = model.jnt_qposadr[j]
            low[a], high[a] = max(low[a], model.jnt_range[j, 0]), min(high[a], model.jnt_range[j, 1])
    return rng.uniform(low, high, (count, model.nq))


def model_differences(actual: mujoco.MjModel, expected: mujoco.MjModel, tolerance: float = 1e-9) -> list[str]:
    """Where two compiled models differ: every array and setting of ``MjModel`` (and of its ``opt``, ``vis``,
    ``stat``), integers, names and texts exactly, floats to ``tolerance`` (absolute and relative). Empty: the
    same model, whatever digits the files it came from were printed with."""
    found: list[str] = []

    def walk(a: object, b: object, path: str, depth: int) -> None:
        for name in dir(a):
            if name.startswith("_"):
                continue
            x, y, where = getattr(a, name), getattr(b, name), f"{path}{name}"
            if callable(x):
                continue
            if isinstance(x, np.ndarray):
                y = np.asarray(y)
                if x.shape != y.shape:
                    found.append(f"{where}: shape {x.shape} != {y.shape}")
                elif x.dtype.kind in "fc":
                    if not np.allclose(x, y, rtol=tolerance, atol=tolerance, equal_nan=True):
                        worst = float(np.nanmax(np.abs(x - y)))
                        found.append(f"{where}: differs by up to {worst:.3g}")
                elif not np.array_equal(x, y):
                    found.append(f"{where}: differs")
            elif isinstance(x, float):
                if not math.isclose(x, y, rel_tol=tolerance, abs_tol=tolerance):
                    found.append(f"{where}: {x!r} != {y!r}")
            elif isinstance(x, (bool, int, str, bytes)):
                if x != y:
                    found.append(f"{where}: differs")
            elif type(x).__module__.startswith("mujoco") and depth < 3:  # MjOption, MjVisual and its parts, ...
                walk(x, y, f"{where}.", depth + 1)

    walk(actual, expected, "", 0)
    return found
