"""Hypothesis-driven mutations of a valid bundle: each loads, or raises BundleError; nothing else, no hang.

A bundle that loads is a well-formed rig (one root, no cycles, finite numbers, faces and weights in range,
weight rows summing to 1), and converts: MuJoCo compiles it into a model with a body, three hinges and a site
per joint and a target per handle whose rest pose is the rig's, or the builder raises a one-line KinrigError.
"""

from __future__ import annotations

import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import synthetic_rig
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from kinrig.core.errors import BundleError, BundleWarning, KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_frames
from kinrig.core.rig import Rig
from kinrig.io.bundle import load_bundle, write_bundle

FILES = ("skin.config", "mesh.obj", "jointHierarchy.txt", "jointRestTransforms.txt", "jointWeights.txt")
GARBAGE = [
    "nan",
    "-nan",
    "inf",
    "1e400",
    "-1",
    "0",
    "99999999999999999999",
    "abc",
    "1,2",
    "",
    "*",
    "#",
    "/",
    "xyz",
    "zyx",
    "f",
    "v",
    "-0",
    "1e-320",
    "\x00",
    "é",
    "3.5",
    "*IKJointIDs",
    "2/3/4",
    "-99",
]


@pytest.fixture(scope="module")
def template() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(prefix="kinrig-fuzz-"))
    write_bundle(synthetic_rig(), folder, mesh_name="mesh.obj")
    yield folder
    shutil.rmtree(folder)


def mutate(text: str, data: st.DataObject) -> str:
    kind = data.draw(st.sampled_from(["truncate", "token", "swap", "drop_line", "dup_line", "empty", "bytes"]))
    if kind == "empty":
        return ""
    if kind == "truncate":
        return text[: data.draw(st.integers(0, max(len(text) - 1, 0)))]
    if kind == "bytes":
        at = data.draw(st.integers(0, len(text)))
        return text[:at] + data.draw(st.text(max_size=8)) + text[at:]
    lines = text.splitlines()
    if not lines:
        return text
    row = data.draw(st.integers(0, len(lines) - 1))
    if kind == "drop_line":
        del lines[row]
    elif kind == "dup_line":
        lines.insert(row, lines[row])
    else:
        tokens = lines[row].split(" ")
        col = data.draw(st.integers(0, len(tokens) - 1))
        if kind == "token":
            tokens[col] = data.draw(st.sampled_from(GARBAGE) | st.text(max_size=6))
        else:  # swap with a token of another line: counts and indices trade places
            other = lines[data.draw(st.integers(0, len(lines) - 1))].split(" ")
            tokens[col] = other[data.draw(st.integers(0, len(other) - 1))]
        lines[row] = " ".join(tokens)
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_bundle_loads_or_raises_bundle_error(template: Path, data: st.DataObject, tmp_path_factory) -> None:
    folder = tmp_path_factory.mktemp("mutant")
    for name in FILES:
        shutil.copy(template / name, folder / name)
    for name in data.draw(st.lists(st.sampled_from(FILES), min_size=1, max_size=2, unique=True)):
        path = folder / name
        path.write_text(mutate(path.read_text(), data))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BundleWarning)
            rig = load_bundle(folder / "skin.config")
    except BundleError as err:
        # one line naming the file: one of the bundle's, or another its skin.config names (e.g. by an absolute path)
        named = [folder / line.strip() for line in (folder / "skin.config").read_text(errors="replace").splitlines()]
        assert str(err).startswith(str(err.path)) and "\n" not in str(err)
        assert err.path.parent == folder or err.path in named
        event("refused")
        return
    check_rig(rig)
    try:
        model = build_model(rig)
    except KinrigError as err:
        assert "\n" not in str(err)
        event("loaded, not compiled")
        return
    check_model(model, rig)
    event("compiled")


def check_rig(rig: Rig) -> None:
    """What every loaded rig guarantees, whatever its files looked like."""
    n = rig.num_joints
    assert n >= 1 and rig.parents.shape == (n,)
    assert (rig.parents == -1).sum() == 1 and ((rig.parents >= -1) & (rig.parents < n)).all()
    assert sorted(rig.topological_order()) == list(range(n))  # every joint reachable from the root: no cycle
    for values in (rig.rest_translations, rig.rest_euler_deg, rig.joint_orients_deg):
        assert values.shape == (n, 3) and np.isfinite(values).all()
    assert np.isfinite(rig.vertices).all() and rig.vertices.ndim == 2 and rig.vertices.shape[1] == 3
    assert rig.faces.size == 0 or (rig.faces.min() >= 0 and rig.faces.max() < rig.vertices.shape[0])
    assert all(0 <= h < n for h in rig.handles)
    if rig.weights is not None:
        dense = rig.weights.dense()
        assert dense.shape == (rig.vertices.shape[0], n) and (dense >= 0).all()
        assert np.abs(dense.sum(axis=1) - 1).max() <= 1e-9


def check_model(model: mujoco.MjModel, rig: Rig) -> None:
    """The compiled model follows the naming contract and its rest pose is the rig's own."""
    index = RigIndex.from_model(model)
    assert index.num_joints == rig.num_joints and index.handles == list(rig.handles)
    assert model.njnt == 3 * rig.num_joints and model.nmocap == len(rig.handles)
    _, positions = rest_frames(model, index)
    assert np.isfinite(positions).all()
    moderate = max(np.abs(rig.rest_euler_deg).max(), np.abs(rig.joint_orients_deg).max()) <= 1e4
    if moderate and np.abs(rig.rest_translations).max() <= 1e6:  # where float64 trig of both sides agrees
        expected = rig.rest_joint_positions()
        assert np.abs(positions - expected).max() <= 1e-9 * max(1.0, float(np.abs(expected).max()))
