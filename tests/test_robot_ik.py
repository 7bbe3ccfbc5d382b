"""IK on robot models: the user's MJCF loaded with kinrig's sites and targets (never edited on disk), the general
index (any joint kind), and the round trip pose → FK → solve on the shared robots and on hand-written models with
a tilted hinge, a ball and a slide."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from kinrig.cli import main
from kinrig.core.errors import InputError
from kinrig.core.index import KinematicIndex
from kinrig.core.naming import model_index
from kinrig.core.pose import rest_qpos
from kinrig.ik import IKSolver
from kinrig.io.clip import read_clip
from kinrig.io.robot_rig import RobotRig, load_robot_rig

ROBOTS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robots"
OP3 = ROBOTS / "op3" / "op3.xml"
TODDY = ROBOTS / "toddlerbot" / "toddy_mocap.xml"
GYM = ROBOTS / "gym_humanoid" / "humanoid.xml"
shared = pytest.mark.skipif(not GYM.exists(), reason="shared robot models not present")

#: a fixed-base arm: a hinge about a tilted axis, a limited ball, a tilted hinge and a slide on one body
ARM = """
<mujoco model="arm">
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <joint name="yaw" axis="0.3 0.5 0.8" range="-90 90"/>
      <geom type="capsule" size="0.02" fromto="0 0 0 0 0 0.3"/>
      <body name="upper" pos="0 0 0.3">
        <joint name="shoulder" type="ball" range="0 70"/>
        <geom type="capsule" size="0.02" fromto="0 0 0 0.3 0 0"/>
        <body name="lower" pos="0.3 0 0">
          <joint name="elbow" axis="0 1 1" range="-120 10"/>
          <joint name="reach" type="slide" axis="1 0 0" range="0 0.05"/>
          <geom type="capsule" size="0.02" fromto="0 0 0 0.25 0 0"/>
          <body name="hand" pos="0.25 0 0"><geom type="sphere" size="0.03"/></body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

#: a floating two-legged body: a free root, ball hips, hinge knees and a keyframe
WALKER = """
<mujoco model="walker">
  <worldbody>
    <body name="pelvis" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="sphere" size="0.1"/>
      <body name="left_thigh" pos="0 0.1 0">
        <joint name="left_hip" type="ball"/>
        <geom type="capsule" size="0.04" fromto="0 0 0 0 0 -0.4"/>
        <body name="left_shin" pos="0 0 -0.4">
          <joint name="left_knee" axis="0 1 0" range="0 150"/>
          <geom type="capsule" size="0.04" fromto="0 0 0 0 0 -0.4"/>
          <body name="left_foot" pos="0 0 -0.4"><geom type="sphere" size="0.05"/></body>
        </body>
      </body>
      <body name="right_thigh" pos="0 -0.1 0">
        <joint name="right_hip" type="ball"/>
        <geom type="capsule" size="0.04" fromto="0 0 0 0 0 -0.4"/>
        <body name="right_shin" pos="0 0 -0.4">
          <joint name="right_knee" axis="0 1 0" range="0 150"/>
          <geom type="capsule" size="0.04" fromto="0 0 0 0 0 -0.4"/>
          <body name="right_foot" pos="0 0 -0.4"><geom type="sphere" size="0.05"/></body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe><key name="home" qpos="0 0 0.95 1 0 0 0  1 0 0 0 0.3  1 0 0 0 0.3"/></keyframe>
</mujoco>
"""


@pytest.fixture(scope="module")
def shared_rigs() -> dict[Path, RobotRig]:
    """The shared robots, each loaded once for the module."""
    return {path: load_robot_rig(path) for path in (OP3, TODDY, GYM)}


def write(tmp_path: Path, text: str, name: str = "robot.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def random_pose(model: mujoco.MjModel, rest: np.ndarray, seed: int, spread: float = 0.6) -> np.ndarray:
    """A qpos near ``rest`` inside every range: hinges and slides uniform within ±spread (clipped to their
    range), balls turned by up to their largest angle (or ``spread``) about a random axis, a free root moved and
    turned a little."""
    rng = np.random.default_rng(seed)
    qpos = rest.copy()
    for j in range(model.njnt):
        a, kind = int(model.jnt_qposadr[j]), mujoco.mjtJoint(int(model.jnt_type[j]))
        if kind in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            low, high = rest[a] - spread, rest[a] + spread
            if model.jnt_limited[j]:
                low, high = max(low, model.jnt_range[j, 0]), min(high, model.jnt_range[j, 1])
            qpos[a] = rng.uniform(low, high)
            continue
        start = a + 3 if kind == mujoco.mjtJoint.mjJNT_FREE else a
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            qpos[a : a + 3] += rng.normal(0.0, 0.05, 3)
        largest = model.jnt_range[j, 1] if model.jnt_limited[j] else spread
        axis = rng.normal(size=3)
        turn = np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, axis / np.linalg.norm(axis), rng.uniform(0.0, 0.95 * largest))
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            turn = np.array([math.cos(0.1), *(math.sin(0.1) * axis / np.linalg.norm(axis))])
        mujoco.mju_mulQuat(qpos[start : start + 4], qpos[start : start + 4].copy(), turn)
    return qpos


def handle_positions(model: mujoco.MjModel, index: KinematicIndex, qpos: np.ndarray) -> np.ndarray:
    """FK: the handles' sites at ``qpos``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.site_xpos[index.site[index.handles]].copy()


def assert_in_range(model: mujoco.MjModel, qpos: np.ndarray) -> None:
    assert np.isfinite(qpos).all()
    for j in range(model.njnt):
        if not model.jnt_limited[j]:
            continue
        a, (low, high) = model.jnt_qposadr[j], model.jnt_range[j]
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            quat = qpos[a : a + 4] / np.linalg.norm(qpos[a : a + 4])
            assert 2 * math.atan2(np.linalg.norm(quat[1:]), abs(quat[0])) <= high + 1e-9, model.joint(j).name
        else:
            assert low - 1e-12 <= qpos[a] <= high + 1e-12, model.joint(j).name


def round_trip(model: mujoco.MjModel, seeds: range, **settings: object) -> None:
    """From the posture, solve for the handle positions of random in-range poses: each reached within tol."""
    solver = IKSolver(model, max_iters=200, **settings)  # type: ignore[arg-type]
    for seed in seeds:
        targets = handle_positions(model, solver.index, random_pose(model, solver.rest, seed))
        data = solver.new_data()
        result = solver.solve(data, targets)
        assert result.converged, (seed, result.status, result.errors.max(), solver.tol)
        assert np.abs(handle_positions(model, solver.index, data.qpos) - targets).max() <= solver.tol * (1 + 1e-9)
        assert_in_range(model, data.qpos)


# -- loading -----------------------------------------------------------------------------------------------


def test_an_arm_with_a_tilted_hinge_a_ball_and_a_slide_is_indexed_per_body(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, ARM), handles=["hand", "lower"])
    index, model = rig.index, rig.model
    assert index.names == ["base", "upper", "lower", "hand"]
    assert index.handle_names == ["hand", "lower"]
    assert index.parents.tolist() == [-1, 0, 1, 2]
    assert index.root == -1  # a fixed base
    # DOFs per joint body: the hinge 1, the ball 3, the hinge and the slide 2, the hand none
    assert [index.dofs([i]).size for i in range(4)] == [1, 3, 2, 0]
    assert index.dofs([1]).tolist() == list(range(1, 4))
    assert model_index(model).names == index.names  # what IKSolver finds from the model alone
    np.testing.assert_allclose(model.site_pos[index.site], 0.0)  # each site at its body's origin
    assert (model.site_bodyid[index.site] == index.body).all()
    # the targets start where the handles are at the posture (no keyframe: qpos0)
    np.testing.assert_allclose(
        model.body_pos[model.body_mocapid >= 0], handle_positions(model, index, model.qpos0), atol=1e-12
    )


def test_loading_adds_nothing_that_collides_or_weighs_and_leaves_the_file_alone(tmp_path: Path) -> None:
    path = write(tmp_path, WALKER)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    rig = load_robot_rig(path)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
    plain, model = rig.robot.model, rig.model
    assert rig.index.handle_names == ["left_foot", "right_foot"]
    assert rig.index.root == 0 and rig.index.dofs([0]).tolist() == list(range(6))  # the free root: 6 DOFs
    assert model.nbody == plain.nbody + 2 and model.nmocap == 2
    assert model.body_mass.sum() == pytest.approx(plain.body_mass.sum(), rel=1e-12)
    added = np.flatnonzero(model.geom_bodyid >= plain.nbody)
    assert added.size == 2 and (model.geom_contype[added] == 0).all() and (model.geom_conaffinity[added] == 0).all()
    # the posture is the IK's rest: keyframe 'home' here, the targets at the feet there
    np.testing.assert_array_equal(rest_qpos(model), rig.robot.posture)
    solver = IKSolver(model)
    at_rest = handle_positions(model, rig.index, rig.robot.posture)
    np.testing.assert_allclose(solver.positions(solver.new_data()), at_rest)


@shared
def test_a_file_with_its_own_mocap_body_and_keyframes_keeps_them(tmp_path: Path) -> None:
    prop = '<body name="prop" mocap="true" pos="1 0 0"><geom size="0.1" contype="0" conaffinity="0"/></body>'
    text = ARM.replace("<worldbody>", f"<worldbody>{prop}").replace(
        "</mujoco>", '<keyframe><key name="home" qpos="0.3 1 0 0 0 0.2 0.01" mpos="1 1 1"/></keyframe></mujoco>'
    )
    rig = load_robot_rig(write(tmp_path, text), handles=["hand"])
    model = rig.model
    home = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    np.testing.assert_array_equal(model.key_mpos[home][:3], [1, 1, 1])  # the file's own keyframe, its prop
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "rest"))
    mujoco.mj_kinematics(model, data)
    np.testing.assert_array_equal(data.qpos, rig.robot.posture)  # 'rest' is the posture ('home')
    np.testing.assert_allclose(data.mocap_pos[rig.index.mocap], handle_positions(model, rig.index, data.qpos))
    assert IKSolver(model).solve(data, data.mocap_pos[rig.index.mocap] + [0.0, 0.02, 0.0]).converged


@shared
def test_the_shared_robots_load_with_their_handles_and_a_free_root(shared_rigs: dict[Path, RobotRig]) -> None:
    for path, count in ((OP3, 5), (TODDY, 5), (GYM, 4)):
        rig = shared_rigs[path]
        assert len(rig.index.handles) == count == rig.model.nmocap
        assert rig.index.root >= 0 and rig.index.names[rig.index.root] == rig.robot.model.body(1).name
        movable = {int(b) for b in rig.robot.model.jnt_bodyid}
        assert movable <= set(rig.index.body.tolist())  # every body that moves is a joint of the index


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('<mujoco><worldbody><body name="a"><geom size="0.1"/></body></worldbody></mujoco>', "no movable joint"),
        (
            '<mujoco><worldbody><body name="link"><joint/><geom size="0.1"/></body></worldbody></mujoco>',
            "no end effector found among 1 bodies",
        ),
        (
            '<mujoco><worldbody><body name="kinrig_site_0"><joint/><geom size="0.1"/></body></worldbody></mujoco>',
            "'kinrig_site_0' starts with 'kinrig_'",
        ),
        ("<mujoco><worldbody><body", "MuJoCo cannot load it"),
    ],
)
def test_a_model_kinrig_cannot_pose_says_what_it_found_in_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(InputError, match=message) as caught:
        load_robot_rig(path)
    assert str(caught.value).startswith(f"{path}: ") and "\n" not in str(caught.value)


def test_a_plain_mjcf_without_kinrig_additions_is_refused_by_the_solver() -> None:
    model = mujoco.MjModel.from_xml_string(ARM)
    with pytest.raises(ValueError, match=r"no kinrig joint bodies \(joint_<i>\) and no kinrig sites.*load_robot_rig"):
        IKSolver(model)


def test_a_model_kinrig_made_from_a_bundle_is_sent_back_to_its_bundle() -> None:
    critter = Path(__file__).resolve().parents[1] / "models" / "critter.xml"
    with pytest.raises(InputError, match="kinrig convert.*skin.config"):
        load_robot_rig(critter)


# -- solving -----------------------------------------------------------------------------------------------


def test_the_arm_reaches_poses_of_its_tilted_hinges_ball_and_slide(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, ARM), handles=["hand", "lower"])
    round_trip(rig.model, range(12))


def test_the_arm_keeps_its_ball_inside_its_cone_on_an_unreachable_target(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, ARM), handles=["hand"])
    solver = IKSolver(rig.model, max_iters=100)
    data = solver.new_data()
    for target in ([0.0, 0.0, 1.5], [0.0, -0.6, 0.4], [-0.5, 0.0, -0.3]):
        solver.solve(data, [target])
        assert_in_range(rig.model, data.qpos)


def test_the_arm_reaches_orientations_through_its_ball(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, ARM), handles=["hand"])
    model = rig.model
    solver = IKSolver(model, max_iters=200, orientation_weights=[1.0])  # 6 rows for the arm's 6 DOFs
    hand = int(rig.index.body[rig.index.handles[0]])
    for seed in range(6):
        data = mujoco.MjData(model)
        data.qpos[:] = random_pose(model, solver.rest, seed)
        mujoco.mj_kinematics(model, data)
        targets, turn = data.site_xpos[rig.index.site[rig.index.handles]].copy(), data.xquat[[hand]].copy()
        start = solver.new_data()
        result = solver.solve(start, targets, turn)
        assert result.converged, (seed, result.status, result.errors, result.orientation_errors)
        assert result.orientation_errors[0] <= solver.orientation_tol
        assert_in_range(model, start.qpos)


def test_the_walker_moves_its_free_root_and_ball_hips(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, WALKER))
    round_trip(rig.model, range(12))
    round_trip(rig.model, range(4), posture_weight=0.2)  # the posture pull on balls and the root too


def test_a_pinned_free_root_stays_where_it_is(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, WALKER))
    solver = IKSolver(rig.model, pinned=[rig.index.root])
    data = solver.new_data()
    root = data.qpos[:7].copy()
    targets = solver.positions(data) + [[0.05, 0.0, 0.1], [-0.05, 0.0, 0.1]]
    assert solver.solve(data, targets).converged
    np.testing.assert_array_equal(data.qpos[:7], root)


def test_follow_caps_the_change_of_ball_and_free_dofs(tmp_path: Path) -> None:
    rig = load_robot_rig(write(tmp_path, WALKER))
    solver = IKSolver(rig.model)
    data = solver.new_data()
    start = data.qpos.copy()
    moves = np.linspace(0.0, 1.0, 5)[:, None, None] * np.array([[0.2, 0.1, 0.3], [0.2, -0.1, 0.3]])
    track = solver.follow(data, solver.positions(data) + moves, max_change=0.01)
    step = np.zeros(rig.model.nv)
    previous = start
    for pose in track.poses:
        mujoco.mj_differentiatePos(rig.model, step, 1.0, previous, pose)
        assert np.abs(step).max() <= 0.01 + 1e-9
        previous = pose
    assert track.capped.any()


@shared
@pytest.mark.parametrize("path", [OP3, TODDY, GYM], ids=["op3", "toddlerbot", "gym_humanoid"])
def test_the_shared_robots_reach_their_own_random_poses(path: Path, shared_rigs: dict[Path, RobotRig]) -> None:
    rig = shared_rigs[path]
    round_trip(rig.model, range(6))
    by_name = IKSolver(rig.model, handles=rig.index.handle_names[:2])  # handles named by body
    assert by_name.handle_set.handles == rig.index.handles[:2]


# -- kinrig solve ROBOT.xml --------------------------------------------------------------------------------


@shared
@pytest.mark.parametrize("named", [False, True], ids=["x-y-z-lines", "body-lines"])
def test_kinrig_solve_poses_a_robot_and_writes_its_hinges_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], named: bool, shared_rigs: dict[Path, RobotRig]
) -> None:
    rig = shared_rigs[OP3]
    solver = IKSolver(rig.model)
    goal = random_pose(rig.model, solver.rest, seed=3)
    goal[:7] = solver.rest[:7]  # the command holds the free root at the posture
    targets = handle_positions(rig.model, rig.index, goal)
    prefixes = [f"{hit.body} " if named else "" for hit in rig.found]
    lines = [prefix + " ".join(map(repr, point)) for prefix, point in zip(prefixes, targets.tolist(), strict=True)]
    (tmp_path / "targets.txt").write_text("# op3's handles\n" + "\n".join(lines) + "\n")
    out = tmp_path / "pose.csv"
    assert main(["solve", str(OP3), "--targets", str(tmp_path / "targets.txt"), "-o", str(out)]) == 0
    assert "converged" in capsys.readouterr().err
    clip = read_clip(out, rig.model)
    assert clip.dofs == tuple(joint.name for joint in rig.robot.joints)  # the robot's own joint names
    np.testing.assert_array_equal(clip.qpos[0][:7], solver.rest[:7])  # the root where the posture has it
    reached = handle_positions(rig.model, rig.index, clip.qpos[0])
    assert np.abs(reached - targets).max() <= solver.tol + 1e-6  # (+ the clip's 1e-6 degree rounding)


@shared
def test_kinrig_solve_on_a_robot_refuses_bad_input_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    targets = tmp_path / "targets.txt"
    cases = [
        (OP3, "l_el_link 0 0 0\nno_such_body 0 0 0\n", [], ":2: no body 'no_such_body'"),
        (OP3, "0 0 0\n", [], "1 targets for the robot's 5 handles"),
        (OP3, "l_el_link 0 0 0\nl_el_link 0 0 0\n", [], "a handle is given twice"),
        (OP3, "l_el_link 0 0 0\n", ["--pin", "nope"], "--pin: no joint body 'nope'"),
        (OP3, "l_el_link 0 0 0\n", ["--full"], "--full: a robot's pose is written as a clip"),
        (write(tmp_path, WALKER), "left_foot 0 0 0\n", [], "ball joint 'left_hip': a clip holds named hinges only"),
    ]
    for robot, text, extra, message in cases:
        targets.write_text(text)
        out = tmp_path / "never.csv"
        assert main(["solve", str(robot), "--targets", str(targets), "-o", str(out), *extra]) == 2, message
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
        assert not out.exists()
