"""IK: handle Jacobians against finite differences, the step rules against their closed forms, convergence on
the course bundles, the public API and its bad-input errors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import load_course

from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.core.rig import Rig
from kinrig.ik import IKResult, IKSolver, VertexHandle
from kinrig.ik.handles import Handle
from kinrig.ik.steps import METHODS, make_rule


@pytest.fixture(scope="module")
def armadillo() -> tuple[Rig, mujoco.MjModel]:
    rig = load_course("armadillo")
    return rig, build_model(rig)


def random_pose(model: mujoco.MjModel, rng: np.random.Generator, spread_deg: float = 25.0) -> np.ndarray:
    return rest_qpos(model) + np.radians(rng.uniform(-spread_deg, spread_deg, model.nv))


def reachable_targets(solver: IKSolver, qpos: np.ndarray) -> np.ndarray:
    """The handle positions at ``qpos``: targets that some pose reaches exactly."""
    data = mujoco.MjData(solver.model)
    data.qpos[:] = qpos
    return solver.positions(data)


def lbs_vertex(rig: Rig, euler_deg: np.ndarray, handle: VertexHandle) -> np.ndarray:
    """The skinned vertex by the course's formula on the rig's own numpy FK (no MuJoCo):
    p = Σ w_j M_global(j) M_restglobal(j)⁻¹ v."""
    now, rest = rig.global_transforms(euler_deg), rig.global_transforms()
    point = np.append(handle.rest_position, 1.0)
    return sum(
        w * (now[j] @ np.linalg.solve(rest[j], point))[:3] for j, w in zip(handle.joints, handle.weights, strict=True)
    )


def numeric_jacobian(solver: IKSolver, data: mujoco.MjData, step: float = 1e-6) -> np.ndarray:
    base = data.qpos.copy()
    columns = []
    for dof in range(solver.model.nv):
        data.qpos[:] = base
        data.qpos[dof] += step
        plus = solver.positions(data)
        data.qpos[dof] -= 2 * step
        minus = solver.positions(data)
        columns.append(((plus - minus) / (2 * step)).ravel())
    data.qpos[:] = base
    return np.array(columns).T


def analytic_jacobian(solver: IKSolver, data: mujoco.MjData) -> np.ndarray:
    mujoco.mj_kinematics(solver.model, data)
    mujoco.mj_comPos(solver.model, data)
    jac = np.zeros((3 * solver.count, solver.model.nv))
    solver.handle_set.jacobian(data, solver.handle_set.jacobian_rows(jac))
    return jac


# -- handles ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["armadillo", "hand"])
def test_joint_and_vertex_jacobians_match_finite_differences(name: str) -> None:
    rig = load_course(name)
    model = build_model(rig)
    rng = np.random.default_rng(3)
    vertices = rng.choice(rig.vertices.shape[0], 3, replace=False)
    handles: list[Handle] = [*rig.handles[:2], *(VertexHandle.from_rig(rig, int(v)) for v in vertices)]
    solver = IKSolver(model, handles)
    data = mujoco.MjData(model)
    data.qpos[:] = random_pose(model, rng, 40)
    jac = analytic_jacobian(solver, data)
    numeric = numeric_jacobian(solver, data)
    assert np.abs(jac - numeric).max() < 1e-6 * max(1.0, np.abs(numeric).max())
    assert np.abs(jac).max() > 0.1 * rig.size()  # the handles do move


def test_vertex_handle_position_is_the_skinned_vertex(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    rig, model = armadillo
    index = RigIndex.from_model(model)
    rng = np.random.default_rng(5)
    handles = [VertexHandle.from_rig(rig, int(v)) for v in rng.choice(rig.vertices.shape[0], 4, replace=False)]
    solver = IKSolver(model, handles)
    data = mujoco.MjData(model)
    data.qpos[:] = random_pose(model, rng, 60)
    positions = solver.positions(data)
    euler_deg = np.degrees(index.euler(data.qpos))
    for handle, position in zip(handles, positions, strict=True):
        assert np.allclose(position, lbs_vertex(rig, euler_deg, handle), atol=1e-9)
    reset_to_rest(model, data)
    assert np.allclose(solver.positions(data), [h.rest_position for h in handles], atol=1e-9)


def test_vertex_handle_from_rig_and_bad_arguments(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    rig, _ = armadillo
    handle = VertexHandle.from_rig(rig, 1234)
    assert handle.vertex == 1234 and np.allclose(handle.rest_position, rig.vertices[1234])
    dense = rig.weights.dense()[1234]  # type: ignore[union-attr]
    assert np.allclose(dense[handle.joints], handle.weights) and np.isclose(handle.weights.sum(), 1.0)
    with pytest.raises(ValueError, match="vertex"):
        VertexHandle.from_rig(rig, rig.vertices.shape[0])
    with pytest.raises(ValueError, match="weights"):
        VertexHandle(0, [0, 0, 0], [1, 2], [0.7, 0.7])
    with pytest.raises(ValueError, match="weights"):
        VertexHandle(0, [0, 0, 0], [1, 2], [1.5, -0.5])
    with pytest.raises(ValueError, match="rest_position"):
        VertexHandle(0, [0, np.nan, 0], [1], [1.0])
    with pytest.raises(ValueError, match="joints"):
        VertexHandle(0, [0, 0, 0], [1, 2], [1.0])


# -- step rules ---------------------------------------------------------------------------------------------


def test_dls_dual_form_equals_the_course_primal_system() -> None:
    rng = np.random.default_rng(0)
    for rows, cols in ((12, 66), (9, 4)):  # dual (3k < n) and primal
        jac, error = rng.normal(size=(rows, cols)), rng.normal(size=rows)
        step = np.zeros(cols)
        for damping in (1e-6, 0.1, 3.0):
            make_rule("dls", rows, cols)(jac, error, damping, step)
            primal = np.linalg.solve(jac.T @ jac + damping * np.eye(cols), jac.T @ error)
            assert np.allclose(step, primal, rtol=1e-6, atol=1e-9)  # the primal system is the ill-conditioned one


def test_pinv_step_is_the_pseudoinverse_also_when_rank_deficient() -> None:
    rng = np.random.default_rng(1)
    jac = rng.normal(size=(12, 30))
    error = rng.normal(size=12)
    step = np.zeros(30)
    make_rule("pinv", 12, 30)(jac, error, 0.0, step)  # full row rank: the Cholesky path
    assert np.allclose(step, np.linalg.pinv(jac) @ error, atol=1e-10)
    jac[6:9] = jac[0:3]  # two handles with the same Jacobian: rank 9
    error = rng.normal(size=12)
    step = np.zeros(30)
    make_rule("pinv", 12, 30)(jac, error, 0.0, step)
    assert np.allclose(step, np.linalg.pinv(jac, rcond=1e-8) @ error, atol=1e-9)


def test_transpose_step_length_minimises_the_linearised_error() -> None:
    rng = np.random.default_rng(2)
    jac, error = rng.normal(size=(12, 40)), rng.normal(size=12)
    step = np.zeros(40)
    make_rule("transpose", 12, 40)(jac, error, 0.0, step)
    direction = jac.T @ error
    gamma = float(step @ direction / (direction @ direction))
    assert np.allclose(step, gamma * direction)
    left = [np.linalg.norm(error - g * jac @ direction) for g in (gamma * 0.9, gamma, gamma * 1.1)]
    assert left[1] < left[0] and left[1] < left[2]


def test_unknown_method_is_refused() -> None:
    with pytest.raises(ValueError, match="method"):
        make_rule("newton", 3, 3)


# -- solving ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["armadillo", "hand", "dragon"])
@pytest.mark.parametrize("method", ["dls", "pinv"])
def test_reaches_reachable_targets(name: str, method: str) -> None:
    rig = load_course(name)
    model = build_model(rig, mesh=False)
    solver = IKSolver(model, method=method, max_iters=100)
    assert solver.handles == rig.handles
    rng = np.random.default_rng(11)
    data = mujoco.MjData(model)
    for _ in range(8):
        targets = reachable_targets(solver, random_pose(model, rng))
        reset_to_rest(model, data)
        result = solver.solve(data, targets)
        assert result.converged, result
        assert result.errors.shape == (len(rig.handles),) and (result.errors <= solver.tol).all()
        # data is left with the kinematics of the final pose
        fresh = mujoco.MjData(model)
        fresh.qpos[:] = data.qpos
        mujoco.mj_kinematics(model, fresh)
        assert np.array_equal(fresh.site_xpos, data.site_xpos)
        sites = solver.index.site[rig.handles]
        assert np.allclose(np.linalg.norm(targets - data.site_xpos[sites], axis=1), result.errors)


def test_transpose_makes_steady_progress(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    solver = IKSolver(model, method="transpose", max_iters=0)
    data = mujoco.MjData(model)
    targets = reachable_targets(solver, random_pose(model, np.random.default_rng(4)))
    errors = []
    for iters in (0, 10, 100):
        reset_to_rest(model, data)
        solver.max_iters = iters
        errors.append(solver.solve(data, targets).errors.max())
    assert errors[2] < errors[1] < errors[0] and errors[2] < 0.2 * errors[0]


def test_vertex_handles_reach_their_targets_through_the_skin(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    rig, model = armadillo
    rng = np.random.default_rng(8)
    handles: list[Handle] = [15, VertexHandle.from_rig(rig, 3000), VertexHandle.from_rig(rig, 100)]
    solver = IKSolver(model, handles, max_iters=100)
    index = RigIndex.from_model(model)
    data = mujoco.MjData(model)
    for _ in range(5):
        targets = reachable_targets(solver, random_pose(model, rng))
        reset_to_rest(model, data)
        result = solver.solve(data, targets)
        assert result.converged
        euler_deg = np.degrees(index.euler(data.qpos))
        for handle, target in zip(handles[1:], targets[1:], strict=True):
            assert isinstance(handle, VertexHandle)
            assert np.linalg.norm(lbs_vertex(rig, euler_deg, handle) - target) <= solver.tol


def test_warm_start_at_the_solution_takes_no_step(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    solver = IKSolver(model)
    data = mujoco.MjData(model)
    targets = reachable_targets(solver, random_pose(model, np.random.default_rng(6)))
    reset_to_rest(model, data)
    first = solver.solve(data, targets)
    assert first.converged and first.iterations > 0
    pose = data.qpos.copy()
    again = solver.solve(data, targets)
    assert again == IKResult(0, again.errors, True, again.orientation_errors) and np.array_equal(data.qpos, pose)


def test_new_data_is_at_rest_with_its_kinematics(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    solver = IKSolver(model)
    first, second = solver.new_data(), solver.new_data()  # the set-up's own, then a new one
    assert first is not second
    reference = mujoco.MjData(model)
    reset_to_rest(model, reference)
    for data in (first, second):
        assert np.array_equal(data.qpos, rest_qpos(model))
        assert np.array_equal(data.site_xpos, reference.site_xpos) and np.array_equal(data.xquat, reference.xquat)


def test_a_warm_start_reuses_kinematics_only_while_data_still_holds_them(
    armadillo: tuple[Rig, mujoco.MjModel],
) -> None:
    """The solve after another one from the pose it left skips the first mj_kinematics; another pose's
    kinematics in the data (its qpos put back), another data or moved mocap targets are not mistaken for it."""
    _, model = armadillo
    solver = IKSolver(model, max_iters=3)
    rng = np.random.default_rng(16)
    first, second = (reachable_targets(solver, random_pose(model, rng)) for _ in range(2))
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    solver.solve(data, first)
    left = data.qpos.copy()
    # the same second solve from a fresh data at that pose: the reference
    fresh = mujoco.MjData(model)
    fresh.qpos[:] = left
    expected = solver.solve(fresh, second)
    expected_pose = fresh.qpos.copy()
    for disturb in ("none", "other pose", "other data"):
        reset_to_rest(model, data)
        solver.solve(data, first)
        assert np.array_equal(data.qpos, left)
        solver_data = data
        if disturb == "other pose":  # another pose's kinematics in the data, its own qpos put back
            data.qpos[:] = random_pose(model, rng)
            mujoco.mj_kinematics(model, data)
            data.qpos[:] = left
        elif disturb == "other data":  # the same qpos in a data whose kinematics were never run
            solver_data = mujoco.MjData(model)
            solver_data.qpos[:] = left
        result = solver.solve(solver_data, second)
        assert np.array_equal(solver_data.qpos, expected_pose), disturb
        assert np.array_equal(result.errors, expected.errors), disturb
        check = mujoco.MjData(model)
        check.qpos[:] = solver_data.qpos
        mujoco.mj_kinematics(model, check)
        assert np.array_equal(solver_data.xpos[1:], check.xpos[1:]), disturb  # kinematics of the final pose
    # a warm solve that takes no step still brings moved mocap targets up to date
    reset_to_rest(model, data)
    solver.solve(data, first)
    here = data.site_xpos[solver.handle_set.sites].copy()  # where the handles are: no step needed
    data.mocap_pos[solver.index.mocap] += 0.5
    assert solver.solve(data, here).iterations == 0
    mocap_bodies = np.flatnonzero(model.body_mocapid >= 0)
    assert np.allclose(data.xpos[mocap_bodies], data.mocap_pos[model.body_mocapid[mocap_bodies]])


def test_method_switches_at_run_time(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    solver = IKSolver(model, max_iters=100)
    data = mujoco.MjData(model)
    targets = reachable_targets(solver, random_pose(model, np.random.default_rng(9)))
    iterations = {}
    for method in METHODS:
        solver.method = method
        assert solver.method == method
        reset_to_rest(model, data)
        iterations[method] = solver.solve(data, targets).iterations
    assert iterations["dls"] < iterations["transpose"]  # really a different rule
    with pytest.raises(ValueError, match="method"):
        solver.method = "ccd"
    assert solver.method == "transpose"


def test_targets_default_to_the_mocap_targets(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    solver = IKSolver(model)
    data = mujoco.MjData(model)
    targets = reachable_targets(solver, random_pose(model, np.random.default_rng(10)))
    reset_to_rest(model, data)
    data.mocap_pos[solver.index.mocap] = targets
    assert solver.solve(data).converged
    assert np.allclose(solver.positions(data), targets, atol=solver.tol)


def test_alpha_is_the_course_tikhonov_constant_in_radians(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    """With error_damping=0 one step is exactly the course's (JᵀJ + αI)Δθ = JᵀΔb, θ in radians."""
    _, model = armadillo
    solver = IKSolver(model, alpha=0.05, error_damping=0.0, max_iters=1, stiffness=1.0)
    data = mujoco.MjData(model)
    targets = reachable_targets(solver, random_pose(model, np.random.default_rng(12), 10))
    reset_to_rest(model, data)
    start = data.qpos.copy()
    jac = analytic_jacobian(solver, data)
    error = (targets - solver.positions(data)).ravel()
    solver.solve(data, targets)
    expected = np.linalg.solve(jac.T @ jac + 0.05 * np.eye(model.nv), jac.T @ error)
    assert np.allclose(data.qpos - start, expected, atol=1e-10)


@pytest.mark.parametrize(
    "targets",
    [np.zeros((3, 3)), np.zeros(12), np.zeros((4, 2)), [[0, 0, "a"]] * 4, "abc", None],
)
def test_targets_of_the_wrong_shape_are_refused(armadillo: tuple[Rig, mujoco.MjModel], targets: object) -> None:
    _, model = armadillo
    solver = IKSolver(model, handles=[15, 19, 4, 8])
    data = mujoco.MjData(model)
    if targets is None:  # a handle set that is not the model's own has no mocap targets to default to
        solver = IKSolver(model, handles=[15, 19])
    with pytest.raises(ValueError, match="targets"):
        solver.solve(data, targets)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("substep", [None, 0.1])
def test_non_finite_targets_are_refused_and_leave_the_pose(
    armadillo: tuple[Rig, mujoco.MjModel], bad: float, substep: float | None
) -> None:
    _, model = armadillo
    solver = IKSolver(model, max_substep=substep)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    targets = solver.positions(data)
    targets[2, 1] = bad
    with pytest.raises(ValueError, match="targets must be finite"):
        solver.solve(data, targets)
    assert np.array_equal(data.qpos, rest_qpos(model))


@pytest.mark.parametrize(
    ("options", "word"),
    [
        ({"alpha": -1.0}, "alpha"),
        ({"alpha": np.nan}, "alpha"),
        ({"tol": 0.0}, "tol"),
        ({"max_iters": -1}, "max_iters"),
        ({"max_iters": 2.5}, "max_iters"),
        ({"max_substep": 0.0}, "max_substep"),
        ({"handle_weights": [1, 1]}, "handle_weights"),
        ({"handle_weights": [1, 1, -1, 1]}, "handle_weights"),
        ({"handle_weights": [0, 0, 0, 0]}, "handle_weights"),
        ({"posture_weight": 1.5}, "posture_weight"),
        ({"posture_weight": -0.1}, "posture_weight"),
        ({"method": "newton"}, "method"),
        ({"handles": [99]}, "handles"),
        ({"handles": []}, "handles"),
        ({"max_step": 0.0}, "max_step"),
    ],
)
def test_bad_settings_name_their_parameter(armadillo: tuple[Rig, mujoco.MjModel], options: dict, word: str) -> None:
    _, model = armadillo
    with pytest.raises(ValueError, match=word):
        IKSolver(model, **options)


def test_data_of_another_model_is_refused(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    _, model = armadillo
    other = build_model(load_course("hand"), mesh=False)
    with pytest.raises(ValueError, match="data"):
        IKSolver(model).solve(mujoco.MjData(other), np.zeros((4, 3)))


@pytest.mark.parametrize(
    ("name", "value"),
    [("max_iters", -1), ("max_iters", 2.5), ("tol", 0.0), ("alpha", "x"), ("max_substep", -1.0), ("max_step", np.inf)],
)
def test_settings_are_checked_when_changed_later(
    armadillo: tuple[Rig, mujoco.MjModel], name: str, value: object
) -> None:
    _, model = armadillo
    solver = IKSolver(model)
    before = getattr(solver, name)
    with pytest.raises(ValueError, match=name):
        setattr(solver, name, value)
    assert getattr(solver, name) == before
    solver.max_substep = None  # None switches sub-stepping off
    solver.max_iters = np.int64(7)
    assert solver.max_iters == 7 and type(solver.max_iters) is int


@pytest.mark.parametrize("handle", ["15", True, 1.5, None])
def test_handles_must_be_joint_ids_or_vertex_handles(armadillo: tuple[Rig, mujoco.MjModel], handle: object) -> None:
    _, model = armadillo
    with pytest.raises(ValueError, match="handles"):
        IKSolver(model, handles=[4, handle])  # type: ignore[list-item]


@pytest.mark.parametrize("method", METHODS)
def test_unreachable_targets_are_approached_with_bounded_steps(
    armadillo: tuple[Rig, mujoco.MjModel], method: str
) -> None:
    _, model = armadillo
    solver = IKSolver(model, method=method, max_iters=1, max_step=0.5)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    start = solver.positions(data)
    targets = start + np.array([0.0, 0.0, 100.0 * solver.size])  # far out in front: out of reach
    errors = []
    for _ in range(30):
        before = data.qpos.copy()
        errors.append(solver.solve(data, targets).errors.max())
        assert np.isfinite(data.qpos).all()
        assert np.linalg.norm(data.qpos - before) <= 0.5 + 1e-12
    assert errors[-1] < errors[0] - 0.1 * solver.size  # the handles went towards the targets


def test_vertex_handle_from_a_turned_mesh(armadillo: tuple[Rig, mujoco.MjModel]) -> None:
    rig, _ = armadillo
    assert rig.weights is not None
    turned = rig.vertices[:, [0, 2, 1]] * [1.0, -1.0, 1.0]  # the mesh in another world frame
    handle = VertexHandle.from_mesh(77, turned, rig.weights)
    assert np.array_equal(handle.rest_position, turned[77])
    assert np.array_equal(handle.weights, VertexHandle.from_rig(rig, 77).weights)
    with pytest.raises(ValueError, match="vertices"):
        VertexHandle.from_mesh(0, turned[:10], rig.weights)
