"""The bundled character "critter": tools/make_character.py regenerates the committed files (the bundle byte for
byte, the MJCF as the same compiled model), and the committed bundle is a well-formed rig that exercises the
converter (mixed rotate orders, non-trivial orients and rest angles, limits, a closed outward-facing mesh with
the skeleton inside).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT, model_differences
from scipy.spatial import cKDTree

from kinrig.core.mjcf import build_model, mjcf_xml
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_frames
from kinrig.core.rig import Rig
from kinrig.core.rotations import ROTATE_ORDERS
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import default_bundle, default_model

GENERATOR = ROOT / "tools" / "make_character.py"
BUNDLE = ROOT / "data" / "critter"
MODEL = ROOT / "models" / "critter.xml"
FILES = [f"data/critter/{name}" for name in sorted(p.name for p in BUNDLE.iterdir())] + ["models/critter.xml"]


def generate(out: Path) -> None:
    pytest.importorskip("skimage", reason="the generator needs the 'tools' extra: pip install -e .[tools]")
    subprocess.run([sys.executable, str(GENERATOR), "--out", str(out)], check=True, capture_output=True, text=True)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_bundle(BUNDLE / "skin.config")


def test_committed_files_are_what_the_generator_writes(tmp_path: Path) -> None:
    first, second = tmp_path / "first", tmp_path / "second"
    generate(first)
    generate(second)
    written = sorted(str(p.relative_to(first)) for p in first.rglob("*") if p.is_file())
    assert written == sorted(FILES)
    stale = f"is stale: run python {GENERATOR.relative_to(ROOT)}"
    for name in FILES:
        fresh = (first / name).read_bytes()
        assert fresh == (second / name).read_bytes(), f"{name} differs between two runs"
        if name.endswith(".xml"):  # the model is what counts, not how its numbers were printed
            differences = model_differences(
                mujoco.MjModel.from_xml_path(str(first / name)), mujoco.MjModel.from_xml_path(str(ROOT / name))
            )
            assert not differences, f"{name} {stale}: {'; '.join(differences[:5])}"
        else:  # kinrig prints these numbers itself, rounded (the generator's docstring)
            assert fresh == (ROOT / name).read_bytes(), f"{name} {stale}"


def test_generator_refuses_a_bad_spacing(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(GENERATOR), "--out", str(tmp_path), "--spacing", "0"], capture_output=True, text=True
    )
    assert result.returncode == 2 and "--spacing" in result.stderr
    assert not any(tmp_path.iterdir())


def test_it_is_the_default_bundle() -> None:
    """The package's copy (kinrig/_data, symlinks in a checkout) is the repository's top-level bundle and MJCF."""
    assert default_bundle().resolve() == (BUNDLE / "skin.config").resolve()
    assert default_model().read_bytes() == MODEL.read_bytes()


def test_skeleton_exercises_the_converter(rig: Rig) -> None:
    assert rig.num_joints >= 20
    assert set(rig.rotate_orders) == set(ROTATE_ORDERS)
    assert np.count_nonzero(np.abs(rig.joint_orients_deg).max(axis=1) > 1.0) >= rig.num_joints // 2
    assert np.count_nonzero(np.abs(rig.rest_euler_deg).max(axis=1) > 1.0) >= rig.num_joints // 2
    names = rig.names or []
    for part in ("pelvis", "spine", "chest", "neck", "head", "tail_1", "hand_L", "hand_R", "foot_L", "foot_R"):
        assert part in names
    assert [names[h] for h in rig.handles] == ["hand_L", "hand_R", "foot_L", "foot_R", "head_top"]
    # limits cover every joint but the root and contain the rest pose
    assert sorted(rig.limits) == sorted(set(range(rig.num_joints)) - {rig.root})
    for joint, axes in rig.limits.items():
        for k, axis in enumerate("xyz"):
            assert axes[axis].lower < rig.rest_euler_deg[joint, k] < axes[axis].upper, (names[joint], axis)


def test_right_side_mirrors_the_left(rig: Rig) -> None:
    """Angles (x, y, z) on a left joint and (−x, −y, z) on its right twin give mirror-image poses."""
    names = rig.names or []
    pairs = [(i, names.index(n[:-2] + "_R")) for i, n in enumerate(names) if n.endswith("_L")]
    assert len(pairs) == 12
    euler = rig.rest_euler_deg.copy()
    offsets = np.random.default_rng(7).uniform(-30.0, 30.0, (len(pairs), 3))
    for (left, right), offset in zip(pairs, offsets, strict=True):
        euler[left] += offset
        euler[right] += offset * (-1.0, -1.0, 1.0)
    positions = rig.global_transforms(euler)[:, :3, 3]
    left, right = np.array(pairs).T
    np.testing.assert_allclose(positions[left] * (-1.0, 1.0, 1.0), positions[right], atol=1e-6)


def test_rest_pose_stands_upright_facing_minus_y(rig: Rig) -> None:
    names = rig.names or []
    positions = dict(zip(names, rig.rest_joint_positions(), strict=True))
    assert 0.9 < rig.vertices[:, 2].max() < 1.3 and abs(rig.vertices[:, 2].min()) < 1e-3  # about 1 m, on z = 0
    assert positions["head"][2] > positions["chest"][2] > positions["pelvis"][2] > positions["foot_L"][2]
    assert positions["nose"][1] < positions["head"][1] < positions["tail_tip"][1]
    # an A-pose: forearms and hands hang well clear of the torso (what automatic weights need)
    dominant = rig.weights.dominant_joint() if rig.weights else np.zeros(0, dtype=np.int64)
    torso = rig.vertices[np.isin(dominant, [names.index(n) for n in ("pelvis", "spine", "chest")])]
    for side in ("L", "R"):
        arm = rig.vertices[np.isin(dominant, [names.index(f"{n}_{side}") for n in ("forearm", "hand")])]
        gap = cKDTree(torso).query(arm)[0].min()
        assert gap > 0.05, f"the {side} arm comes within {gap:.3f} m of the torso"


def test_mesh_is_closed_manifold_and_faces_outward(rig: Rig) -> None:
    vertices, faces = rig.vertices, rig.faces
    assert 5000 <= vertices.shape[0] <= 20000
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    # every undirected edge in exactly two triangles, which use it in opposite directions (consistent winding)
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert np.unique(directed, axis=0).shape[0] == directed.shape[0]
    assert np.unique(faces).size == vertices.shape[0]  # no stray vertex
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert np.all(np.linalg.norm(np.cross(b - a, c - a), axis=1) > 0)  # no degenerate triangle
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert volume > 0.02  # outward normals enclose a positive volume (m³)
    edges = np.unique(np.sort(directed, axis=1), axis=0)
    assert vertices.shape[0] - edges.shape[0] + faces.shape[0] == 2  # one closed genus-0 surface


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Σ solid angles / 4π of the triangles seen from each point (van Oosterom–Strackee): 1 inside, 0 outside."""
    result = np.empty(len(points))
    for i, point in enumerate(points):
        a, b, c = (vertices[faces[:, k]] - point for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
        dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
        denominator = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
        result[i] = 2.0 * np.arctan2(numerator, denominator).sum() / (4.0 * np.pi)
    return result


def test_skeleton_is_inside_the_mesh(rig: Rig) -> None:
    positions = rig.rest_joint_positions()
    child = np.flatnonzero(rig.parents >= 0)
    t = np.linspace(0.0, 1.0, 6)[:, None, None]
    along_bones = (positions[rig.parents[child]] * (1 - t) + positions[child] * t).reshape(-1, 3)
    points = np.vstack([positions, along_bones])
    assert np.allclose(winding_numbers(rig.vertices, rig.faces, points), 1.0, atol=1e-6)
    clearance = np.min(np.linalg.norm(rig.vertices[None] - positions[:, None], axis=2), axis=1)
    assert clearance.min() > 0.01 * rig.size()  # the model's joint spheres (radius 1 % of size) stay covered


def test_weights_are_automatic_and_normalised(rig: Rig) -> None:
    assert rig.weights is not None
    counts = np.bincount(rig.weights.vertex, minlength=rig.vertices.shape[0])
    assert counts.min() >= 1 and counts.max() <= 4
    sums = np.bincount(rig.weights.vertex, weights=rig.weights.weight)
    assert np.abs(sums - 1.0).max() < 1e-6
    leaves = [j for j in range(rig.num_joints) if not rig.children(j)]
    assert not np.isin(rig.weights.joint, leaves).any()  # end joints drive no bone (bone-heat convention)


def test_bundle_converts_to_the_committed_model(rig: Rig) -> None:
    model = mujoco.MjModel.from_xml_path(str(MODEL))
    assert model_differences(build_model(rig), model) == []
    index = RigIndex.from_model(model)
    assert index.names == rig.names and index.handles == rig.handles
    assert model.mesh_vertnum[index.mesh] == rig.vertices.shape[0]
    rotations, positions = rest_frames(model, index)
    world = rig.global_transforms()
    np.testing.assert_allclose(positions, world[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(rotations, world[:, :3, :3], atol=1e-9)
    assert model.njnt == 3 * rig.num_joints


def test_last_bits_of_what_kinrig_computes_do_not_reach_the_file(rig: Rig) -> None:
    """The orients' quaternions, the targets' rest positions and the size come out of sines, cosines and BLAS
    products whose last bits differ between machines; the MJCF writes them rounded, so an orient one unit in
    the last place away (which moves all three by a few units in the last place) writes the same text."""
    nudged = replace(rig, joint_orients_deg=np.nextafter(rig.joint_orients_deg, np.inf))
    assert not np.array_equal(nudged.global_transforms(), rig.global_transforms())
    assert mjcf_xml(nudged) == mjcf_xml(rig)
