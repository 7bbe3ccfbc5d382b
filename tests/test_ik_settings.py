"""The solver's settings as one frozen, validated value (issue 23): :class:`~kinrig.ik.IKSettings` refuses a bad
setting in one line naming it, resolves the model-scaled defaults, and a solver's settings can be replaced as a
whole or one attribute at a time, each change checked and taking effect at the next solve."""

from __future__ import annotations

import dataclasses
import warnings

import mujoco
import numpy as np
import pytest

from kinrig.core.mjcf import build_model
from kinrig.core.pose import rest_qpos
from kinrig.ik import IKSettings, IKSolver, Status
from kinrig.ik.settings import ALPHA_SCALE, TOL_SCALE
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import default_bundle


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_model(load_bundle(default_bundle()), mesh=False)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("method", "ccd"),
        ("alpha", -1.0),
        ("alpha", "x"),
        ("max_iters", 2.5),
        ("max_iters", True),
        ("tol", 0.0),
        ("max_substep", -0.1),
        ("posture_weight", 1.5),
        ("error_damping", np.nan),
        ("max_step", np.inf),
        ("max_error", 0.0),
        ("orientation_length", -2.0),
        ("orientation_tol", 0.0),
    ],
)
def test_a_bad_setting_is_refused_in_one_line_naming_it(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"^{name} ") as raised:
        IKSettings(**{name: value})  # type: ignore[arg-type]
    assert "\n" not in str(raised.value)


def test_settings_are_frozen_and_normalised() -> None:
    settings = IKSettings(max_iters=np.int64(7), tol=np.float32(0.5))  # type: ignore[arg-type]
    assert type(settings.max_iters) is int and type(settings.tol) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.tol = 1.0  # type: ignore[misc]


def test_the_solver_holds_its_settings_resolved_for_the_model(model: mujoco.MjModel) -> None:
    solver = IKSolver(model, max_iters=12, posture_weight=0.1)
    size = solver.size
    assert solver.settings == IKSettings(
        alpha=ALPHA_SCALE * size**2,
        max_iters=12,
        tol=TOL_SCALE * size,
        posture_weight=0.1,
        max_error=size,
        orientation_length=size,
    )
    assert solver.tol == solver.settings.tol and solver.max_iters == 12


def test_replaced_settings_take_effect_at_the_next_solve(model: mujoco.MjModel) -> None:
    solver = IKSolver(model)
    data = solver.new_data()
    moved = mujoco.MjData(model)
    moved.qpos[:] = rest_qpos(model) + np.radians(np.random.default_rng(0).uniform(-25, 25, model.nv))
    targets = solver.positions(moved)
    solver.settings = dataclasses.replace(solver.settings, max_iters=1, tol=None)  # None: scaled again
    assert solver.tol == TOL_SCALE * solver.size
    first = solver.solve(data, targets)
    assert first.iterations == 1 and first.status is Status.ITERATION_CAP
    solver.max_iters = 50  # one attribute: a checked copy of the settings
    assert solver.settings.max_iters == 50
    assert solver.solve(data, targets).converged
    with pytest.raises(ValueError, match="settings"):
        solver.settings = {"tol": 1.0}  # type: ignore[assignment]
    before = solver.settings
    with pytest.raises(ValueError, match="max_step"):
        solver.max_step = -1.0
    assert solver.settings is before
