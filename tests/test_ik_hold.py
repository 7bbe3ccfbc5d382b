"""A held pose holds (issue 12, item 4): with the targets still, repeated warm-started solves with the viewer's
settings stop moving — after at most 30 solves no joint angle changes by more than 1e-6 rad per solve — for
targets in reach and far out of reach, on the armadillo, the hand, the dragon and the critter.

Before the fix an out-of-reach target made every held solve sub-step from the handles back out to the target,
and the flat least-squares valley let the pose creep by up to 1e-2 rad per solve (the dragon's root turning).
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest
from conftest import ROOT as REPO_ROOT
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig
from kinrig.ik import IKSolver
from kinrig.io.bundle import load_bundle
from kinrig.scene.session import MAX_SUBSTEP, POSTURE

SOLVES, SETTLE, STILL = 34, 30, 1e-6


def rig_of(name: str) -> Rig:
    if name == "critter":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return load_bundle(REPO_ROOT / "data" / "critter" / "skin.config")
    return load_course(name)


@pytest.fixture(scope="module", params=["armadillo", "hand", "dragon", "critter"])
def character(request: pytest.FixtureRequest) -> tuple[Rig, mujoco.MjModel]:
    rig = rig_of(request.param)
    return rig, build_model(rig)


@pytest.mark.parametrize("reach", [0.0, 0.3, 1.0, 3.0])  # target offsets in character sizes; 0: reachable
def test_held_targets_stop_moving(character: tuple[Rig, mujoco.MjModel], reach: float) -> None:
    rig, model = character
    size = rig.size()
    solver = IKSolver(model, max_substep=MAX_SUBSTEP * size, posture_weight=POSTURE)  # the viewer's solver
    data = mujoco.MjData(model)
    for seed in range(3):
        reset_to_rest(model, data)
        rest = data.mocap_pos[solver.index.mocap].copy()
        rng = np.random.default_rng(seed)
        if reach:
            directions = rng.normal(size=rest.shape)
            directions /= np.linalg.norm(directions, axis=1, keepdims=True)
            targets = rest + reach * size * directions
        else:  # the handles of a random pose within ±15° of rest
            data.qpos += np.radians(rng.uniform(-15, 15, model.nq))
            mujoco.mj_kinematics(model, data)
            targets = data.site_xpos[solver.handle_set.sites].copy()
            reset_to_rest(model, data)
        moves = []
        for _ in range(SOLVES):
            before = data.qpos.copy()
            result = solver.solve(data, targets)
            assert np.isfinite(data.qpos).all()
            moves.append(float(np.abs(data.qpos - before).max()))
        assert max(moves[SETTLE:]) <= STILL, (seed, moves)
        if not reach:
            assert result.converged  # reached, and the hold does not stop it short


def test_held_solve_continues_an_unfinished_one(armadillo_skeleton: mujoco.MjModel) -> None:
    """The hold only refuses negligible steps: a solve cut short by max_iters is finished by the next one."""
    model = armadillo_skeleton
    solver = IKSolver(model, max_iters=2)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    targets = data.site_xpos[solver.handle_set.sites] + 0.02 * solver.size
    assert not solver.solve(data, targets).converged
    results = [solver.solve(data, targets) for _ in range(10)]
    assert results[-1].converged
