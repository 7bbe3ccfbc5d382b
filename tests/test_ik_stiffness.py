"""Stiffness and pinning in the IK step (issue 17): (JᵀJ + λK)Δθ = Jᵀr in both forms, K = 1 is the course's
step, pinned DOFs never move, and the default stiffness keeps a one-limb drag in that limb."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import course_config, load_course, synthetic_rig

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik import IKSolver
from kinrig.ik.stiffness import GROWTH, default_stiffness, limb
from kinrig.io.paths import default_bundle
from kinrig.scene.character import load_character
from kinrig.scene.session import MAX_SUBSTEP, POSTURE


def one_step(model: mujoco.MjModel, handles: list[int], stiffness: np.ndarray, seed: int) -> tuple:
    """(step taken by the solver, J, r) for one undamped-error dls step from rest towards FK targets, the first
    handle held at rest (with every handle moved, a solve starts relaxed to K = 1: kinrig.ik.levenberg)."""
    solver = IKSolver(model, handles, alpha=0.05, error_damping=0.0, max_iters=1, stiffness=stiffness)
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model) + np.radians(np.random.default_rng(seed).uniform(-10, 10, model.nv))
    targets = solver.positions(data)
    reset_to_rest(model, data)
    targets[0] = solver.positions(data)[0]
    start = data.qpos.copy()
    error = (targets - solver.positions(data)).ravel()
    mujoco.mj_comPos(model, data)
    jac = np.vstack(
        [
            np.vstack(mujoco.mj_jacSite(model, data, (j := np.zeros((3, model.nv))), None, s) or [j])
            for s in solver.handle_set.sites
        ]
    )
    solver.solve(data, targets)
    return data.qpos - start, jac, error


@pytest.mark.parametrize("handles", [[3, 5, 7], list(range(8))])  # 9 rows < 24 DOFs: dual; 24 rows: primal
def test_the_step_is_tikhonov_with_a_stiffness_per_dof(handles: list[int]) -> None:
    model = build_model(synthetic_rig(), mesh=False)
    stiffness = np.random.default_rng(1).uniform(0.2, 30.0, model.nv)
    step, jac, error = one_step(model, handles, stiffness, seed=2)
    primal = np.linalg.solve(jac.T @ jac + 0.05 * np.diag(stiffness), jac.T @ error)
    inverse = np.diag(1.0 / stiffness)
    dual = inverse @ jac.T @ np.linalg.solve(jac @ inverse @ jac.T + 0.05 * np.eye(jac.shape[0]), error)
    assert np.allclose(primal, dual, atol=1e-12)
    assert np.allclose(step, primal, atol=1e-10)


def test_stiffness_one_in_any_form_is_the_plain_solver(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    nv, n = model.nv, len(IKSolver(model).index.names)
    poses = []
    for stiffness in (1.0, np.ones(nv), np.ones(n)):
        solver = IKSolver(model, posture_weight=0.05, stiffness=stiffness)
        assert not solver._scaled  # the very code path of a solver without stiffness
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
        solver.solve(data, solver.positions(data) + 0.03 * solver.size)
        poses.append(data.qpos.copy())
    assert all(np.array_equal(poses[0], p) for p in poses[1:])


@pytest.mark.parametrize("method", ["dls", "pinv", "transpose"])
def test_pinned_joints_never_move(armadillo_skeleton: mujoco.MjModel, method: str) -> None:
    model = armadillo_skeleton
    pinned = [0, 9, 10, 16]  # root, spine, one upper arm
    solver = IKSolver(model, method=method, posture_weight=0.05, pinned=pinned, max_substep=0.05)
    dofs = solver.rig_index.dof[pinned].ravel()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(4):
        reset_to_rest(model, data)
        data.qpos[:] += np.radians(rng.uniform(-20, 20, model.nv))
        start = data.qpos[dofs].copy()
        targets = solver.positions(data) + rng.normal(0.0, 0.2 * solver.size, (solver.count, 3))
        for _ in range(3):
            result = solver.solve(data, targets)
            assert np.array_equal(data.qpos[dofs], start) and np.isfinite(result.errors).all()


def test_pinning_is_switched_at_run_time(armadillo_skeleton: mujoco.MjModel) -> None:
    model = armadillo_skeleton
    solver = IKSolver(model)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    targets = solver.positions(data) + [0.05 * solver.size, 0, 0]  # every handle sideways: the root helps
    solver.pin(0)
    assert solver.pinned == {0}
    root = solver.rig_index.dof[0]
    assert solver.solve(data, targets).converged and np.array_equal(data.qpos[root], rest_qpos(model)[root])
    solver.unpin(0)
    solver.stiffness = 1.0
    reset_to_rest(model, data)
    solver.solve(data, targets)
    assert not np.array_equal(data.qpos[root], rest_qpos(model)[root])
    with pytest.raises(ValueError, match="pinned"):
        solver.pinned = [99]
    with pytest.raises(ValueError, match="stiffness"):
        solver.stiffness = -1.0


def test_the_default_rule_grows_with_the_handles_a_joint_moves() -> None:
    rig = load_course("armadillo")  # handles 15 19 (arms, through spine 9 10 11), 4 8 (legs), root 0
    stiffness = default_stiffness(rig.parents, rig.handles)
    assert stiffness[[16, 17, 18, 12, 13, 14, 5, 6, 7, 1, 2, 3]].tolist() == [1.0] * 12
    assert stiffness[[9, 10, 11]].tolist() == [GROWTH] * 3 and stiffness[0] == GROWTH**3
    assert limb(rig.parents, rig.handles, 19) == [19, 18, 17, 16]


@pytest.mark.parametrize("name", ["critter", "armadillo"])
def test_a_one_limb_drag_moves_that_limb(name: str) -> None:
    """The collateral share (joint motion outside the dragged limb) of a (0.05, 0, 0.08) × size drag with the
    viewer's settings: ≤ 0.15 with the default stiffness wherever the limb alone can reach (K = 1: 0.3–0.6)."""
    character = load_character(course_config(name) if name != "critter" else default_bundle(), verbose=False)
    rig, model, index = character.rig, character.model, character.index
    size = rig.size()
    checked = 0
    for k, handle in enumerate(rig.handles):
        chain = limb(rig.parents, rig.handles, handle)
        shares = {}
        outside = set(range(rig.num_joints)) - set(chain)
        for label, pinned in (("own", outside), ("default", set())):
            solver = IKSolver(model, max_substep=MAX_SUBSTEP * size, posture_weight=POSTURE, pinned=pinned)
            data = mujoco.MjData(model)
            reset_to_rest(model, data)
            targets = data.mocap_pos[index.mocap].copy()
            targets[k] += np.array([0.05, 0.0, 0.08]) * size
            result = solver.solve(data, targets)
            moved = np.abs(data.qpos - rest_qpos(model))[index.qpos].sum(axis=1)
            shares[label] = (1.0 - moved[chain].sum() / moved.sum(), result.converged)
        if shares["own"][1]:  # the limb alone can reach it
            checked += 1
            assert shares["default"][1] and shares["default"][0] <= 0.15, (handle, shares)
    assert checked >= 3


def test_joint_info_stiffness_reaches_the_solver_through_the_model(tmp_path: Path) -> None:
    from dataclasses import replace

    from kinrig.ik.stiffness import joint_stiffness
    from kinrig.io.bundle import load_bundle, write_bundle

    rig = replace(synthetic_rig(), stiffness={0: 500.0, 2: 0.5}, orient=[5])
    loaded = load_bundle(write_bundle(rig, tmp_path / "bundle"))
    assert loaded == rig and loaded.stiffness == {0: 500.0, 2: 0.5} and loaded.orient == [5]
    text = (tmp_path / "bundle" / "jointInfo.txt").read_text()
    assert "0 joint_0 stiffness 500.0" in text or "0 - stiffness 500.0" in text
    model = build_model(loaded, mesh=False)
    solver = IKSolver(model)
    rule = default_stiffness(rig.parents, rig.handles)
    expected = rule.copy()
    expected[[0, 2]] = [500.0, 0.5]
    assert np.array_equal(joint_stiffness(solver.index, solver.handles), expected)
    assert np.array_equal(solver.stiffness[solver.rig_index.dof[2]], [0.5] * 3)
    assert solver.index.orient == [5]
    assert np.array_equal(IKSolver(model, stiffness=2.0).stiffness, np.full(model.nv, 2.0))  # explicit wins


def test_joint_info_without_stiffness_still_loads(tmp_path: Path) -> None:
    """Backward compatible: the old format (names and limits only) and a bad stiffness value."""
    from kinrig.core.errors import BundleError
    from kinrig.io.bundle import read_joint_info

    path = tmp_path / "jointInfo.txt"
    path.write_text("0 pelvis\n1 - x -45 45\n2 knee y -10 10 stiffness 7 orient\n")
    info = read_joint_info(path, 3)
    assert info.names == ["pelvis", "joint_1", "knee"] and info.stiffness == {2: 7.0} and info.orient == [2]
    assert info.limits[1]["x"].lower == -45.0
    path.write_text("0 pelvis stiffness -1\n")
    with pytest.raises(BundleError, match=r"jointInfo.txt:1: stiffness"):
        read_joint_info(path, 3)
    path.write_text("0 stiffness\n")
    with pytest.raises(BundleError, match=r"jointInfo.txt:1:"):
        read_joint_info(path, 3)


def test_a_move_of_every_handle_is_solved_with_stiffness_one(armadillo_skeleton: mujoco.MjModel) -> None:
    """No handle held (every target moved, e.g. a whole-body pose): the solve is the K = 1 solve from its first
    step; one handle held: the stiffness is in use."""
    model = armadillo_skeleton
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model) + np.radians(np.random.default_rng(4).uniform(-20, 20, model.nv))
    moved = IKSolver(model).positions(data)
    held = moved.copy()
    reset_to_rest(model, data)
    held[1] = IKSolver(model).positions(data)[1]
    for targets, same in ((moved, True), (held, False)):
        poses = []
        for stiffness in (None, 1.0):
            solver = IKSolver(model, stiffness=stiffness)
            assert solver._scaled == (stiffness is None)
            reset_to_rest(model, data)
            assert solver.solve(data, targets).converged
            poses.append(data.qpos.copy())
        assert np.array_equal(poses[0], poses[1]) == same
    # a single handle is never "every handle moved": a stiff root stays stiff
    stiff_root = np.ones(len(IKSolver(model).index.names))
    stiff_root[0] = 100.0
    poses = []
    for given in (stiff_root, 1.0):
        solver = IKSolver(model, [15], stiffness=given)
        reset_to_rest(model, data)
        assert solver.solve(data, moved[:1]).converged
        poses.append(data.qpos.copy())
    assert not np.allclose(poses[0], poses[1])
