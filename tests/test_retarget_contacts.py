"""Contact-aware retargeting (kinrig.retarget.contacts) and the artifact report on every retarget
(kinrig.retarget.artifacts, kinrig.retarget.feet): hand-made cases with known answers, then the goals on the
shared captures (skipped without ../shared)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_bvh import MOTION, WALK, needs_motion

from kinrig.cli import main
from kinrig.core.naming import RigIndex
from kinrig.core.rig import Rig
from kinrig.io.bundle import load_bundle
from kinrig.io.bvh import Motion, read_bvh
from kinrig.io.clip import read_clip
from kinrig.io.paths import default_bundle
from kinrig.retarget import Retargeted, contacts, ik_model, retarget
from kinrig.retarget.align import upright_frames
from kinrig.retarget.contacts import BLEND_S, Hold, Plan, hold, quintic, settle
from kinrig.retarget.feet import Foot, RestFrames, Stance, find_feet, world_frames

UP = np.array([0.0, 0.0, 1.0])
FPS = 100.0
GOALS = {"skate_ratio": 0.25, "float_leg": 0.01, "penetration_leg": 0.005, "limit_excess_deg": 0.0, "jitter_ratio": 1.2}


@pytest.fixture(scope="module")
def critter() -> Rig:
    return load_bundle(default_bundle())


def test_quintic_blend_starts_and_ends_at_rest() -> None:
    x = np.linspace(0, 1, 101)
    s = quintic(x)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    slope = np.gradient(s, x)
    assert abs(slope[0]) < 1e-3 and abs(slope[-1]) < 1e-3  # no velocity step at either end
    assert quintic(np.array([-1.0, 2.0])).tolist() == [0.0, 1.0]


def test_a_held_foot_stays_where_its_contact_began_on_the_ground_and_blends_without_a_pop() -> None:
    """A target sliding along x at 0.3 units/s and bobbing in z, planted in frames 20–49 and 80–109 (100 fps):
    inside a contact it stands still at the contact's first position, at the given height; 0.1 s (10 frames)
    away from a contact it is the target itself; between, it moves no faster than the slide plus the blend's
    largest speed (15/8 of the offset over the blend's length)."""
    frames = 140
    t = np.arange(frames) / FPS
    world = np.stack([0.3 * t, 0.1 * np.ones(frames), 0.05 + 0.02 * np.sin(7 * t)], axis=1)
    planted = np.zeros(frames, dtype=bool)
    planted[20:50] = planted[80:110] = True
    height = 0.04
    plan = hold(world, planted, height, UP, FPS)
    held = world + plan.displacement
    for start, stop in ((20, 50), (80, 110)):
        expected = [world[start, 0], world[start, 1], height]
        np.testing.assert_allclose(held[start:stop], np.tile(expected, (stop - start, 1)), atol=1e-12)
        np.testing.assert_array_equal(plan.weight[start:stop], 1.0)
    ramp = round(BLEND_S * FPS)
    far = np.ones(frames, dtype=bool)
    for start, stop in ((20, 50), (80, 110)):
        far[max(start - ramp, 0) : stop + ramp] = False
    np.testing.assert_allclose(plan.displacement[far], 0.0, atol=1e-15)
    assert np.all(plan.weight[far] == 0)
    step = np.linalg.norm(np.diff(held, axis=0), axis=1)
    largest_offset = np.linalg.norm(plan.displacement, axis=1).max()
    slide = np.linalg.norm(np.diff(world, axis=0), axis=1).max()
    assert step.max() <= slide + 15 / 8 * largest_offset / ramp + 1e-12
    assert not hold(world, np.zeros(frames, dtype=bool), height, UP, FPS).displacement.any()


def tilted_foot(critter: Rig, frames: int, pitch_deg: float) -> tuple[Stance, np.ndarray, int]:
    """(stance of the critter's left foot, Euler angles (frames, n, 3) of the rest pose with that foot turned
    by ``pitch_deg`` about its own z hinge, the foot joint)."""
    model = ik_model(critter)
    names = critter.names or []
    foot, toe = names.index("foot_L"), names.index("toe_L")
    euler = np.tile(np.radians(critter.rest_euler_deg), (frames, 1, 1))
    euler[:, foot, 2] += math.radians(pitch_deg)
    chain = [names.index("thigh_L"), names.index("shin_L"), foot]
    joints = critter.descendants(foot)
    assert toe in joints
    left = Foot("foot_L", 0, foot, joints, 0, [0], np.zeros((0, 3)), np.zeros((0, 0)), [], chain)
    stance = Stance(
        [left],
        np.zeros((1, frames)),
        np.ones((1, frames), bool),
        0.0,
        0.0,
        1.0,
        UP,
        RestFrames.of(model, RigIndex.from_model(model)),
    )
    return stance, euler, foot


def test_settle_levels_a_held_foot_by_the_blend_weight_and_leaves_a_free_one(critter: Rig) -> None:
    """The critter's left foot pitched 20° from rest (its own z hinge): where it is held (weight 1) the settle pass
    turns it back level (as at rest, the toe too), at weight 0.5 halfway, at weight 0 not at all; the foot joint
    itself does not move."""
    frames = 3
    stance, euler, foot = tilted_foot(critter, frames, -20.0)
    weight = np.array([1.0, 0.5, 0.0])
    plan = Plan(stance.feet, [Hold(weight, np.zeros((frames, 3)))], np.zeros(frames), FPS)
    model = ik_model(critter)
    index = RigIndex.from_model(model)

    def frames_of(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qpos = np.tile(model.qpos0, (len(angles), 1))
        qpos[:, index.qpos] = angles
        return world_frames(model, index, qpos)

    rotations, positions = frames_of(euler)
    before = positions[:, foot].copy()
    rest = stance.rest

    def tilts(frames: np.ndarray) -> np.ndarray:
        """(joints, T) degrees between where the rest pose's up of each foot joint points and up."""
        pointing = np.stack([frames[:, j] @ rest.rotations[j].T @ UP for j in stance.feet[0].joints])
        return np.degrees(np.arccos(np.clip(pointing @ UP, -1, 1)))

    tilted = tilts(rotations)[0, 0]
    assert tilted == pytest.approx(20.0, abs=0.01)  # (the hinge's axis is nearly horizontal)
    settled = settle(critter, plan, stance, euler, rotations.copy(), positions)
    after_r, after_p = frames_of(settled)
    np.testing.assert_allclose(tilts(after_r)[0], [0.0, tilted / 2, tilted], atol=1e-5)
    np.testing.assert_allclose(tilts(after_r)[:, 0], 0.0, atol=1e-5)  # the toe (and its tip) level as at rest too
    np.testing.assert_allclose(after_p[:, foot], before, atol=1e-12)
    np.testing.assert_array_equal(settled[2], euler[2])
    given = rotations.copy()
    settle(critter, plan, stance, euler, given, positions.copy())
    np.testing.assert_allclose(given, after_r, rtol=0, atol=1e-10)  # settle updates the frames it is given


@needs_motion
def test_the_lowest_point_of_a_skinned_foot_is_its_lowest_vertex(critter: Rig, walk: Motion) -> None:
    """The critter's feet at rest: the lowest point is the lowest of the foot's vertices (the skin at rest is
    the mesh); the same pose 0.05 lower has it 0.05 lower."""
    joints, sources = [23, 28], [walk.index("LeftFoot"), walk.index("RightFoot")]
    model = ik_model(critter)
    rest = RestFrames.of(model, RigIndex.from_model(model))
    feet = find_feet(critter, walk, joints, sources, ["foot_L", "foot_R"], UP, rest)
    assert [len(f.vertices) > 100 for f in feet] == [True, True]
    rotations, positions = rest.rotations[None], rest.positions[None]
    for foot in feet:
        assert foot.rest_lowest == pytest.approx(float((foot.vertices @ UP).min()), abs=1e-9)
        lowered = positions - 0.05 * UP
        assert foot.lowest(UP, rotations, lowered, rest)[0] == pytest.approx(foot.rest_lowest - 0.05, abs=1e-8)


@pytest.fixture(scope="module")
def walk() -> Motion:
    if not WALK.exists():
        pytest.skip("shared motion data not found")
    return read_bvh(WALK)


@pytest.fixture(scope="module")
def walk_results(critter: Rig, walk: Motion) -> tuple[Retargeted, Retargeted]:
    return retarget(critter, walk, contacts=False), retarget(critter, walk)


@needs_motion
def test_contacts_plant_the_walks_feet(walk_results: tuple[Retargeted, Retargeted]) -> None:
    """The CMU walk onto the critter: today's retargeting skates (faster than the capture's own feet), floats and
    sinks through the ground; with contacts every goal holds."""
    before, after = (r.metrics() for r in walk_results)
    assert before["skate_ratio"] > 1.0 and before["float_leg"] > 0.03 and before["penetration_leg"] > 0.05
    assert before["jitter_ratio"] > 1.5
    for key, goal in GOALS.items():
        assert after[key] <= goal, (key, after[key])
    assert after["contact_frames.foot_L"] > 200 and after["contact_frames.foot_R"] > 200


@needs_motion
def test_contacts_keep_the_tracking_and_the_smoothness(walk_results: tuple[Retargeted, Retargeted]) -> None:
    """Held feet still follow the capture's hands and head as closely; no joint jumps where the capture does not."""
    before, after = walk_results
    assert after.quality.median.max() <= 2 * before.quality.median.max() + 1e-4
    assert after.quality.max_change_smooth_deg <= before.quality.max_change_smooth_deg + 1.0
    assert after.quality.not_converged <= before.quality.not_converged


@needs_motion
def test_a_long_clip_settles_and_is_measured_in_pieces_as_at_once(
    walk_results: tuple[Retargeted, Retargeted], critter: Rig, walk: Motion, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The walk's settle pass and report with the world frames made 100 frames at a time (as on a long clip,
    which never holds them whole): the same poses and figures as at once, to rounding."""
    whole = walk_results[1]
    monkeypatch.setattr(contacts, "WHOLE_FRAMES", 0)
    monkeypatch.setattr(contacts, "CHUNK_FRAMES", 100)
    pieces = retarget(critter, walk)
    np.testing.assert_allclose(pieces.qpos, whole.qpos, rtol=0, atol=1e-12)
    assert len(whole.qpos) > 5 * contacts.CHUNK_FRAMES  # (in pieces indeed)
    expected = whole.metrics()
    assert set(pieces.metrics()) == set(expected)
    for key, value in pieces.metrics().items():
        assert value == pytest.approx(expected[key], rel=1e-9, abs=1e-12, nan_ok=True), key
    assert pieces.artifacts is not None and whole.artifacts is not None
    assert pieces.artifacts.lines() == whole.artifacts.lines()


#: measured on the shared captures with contacts (skate ratio, floating % L, penetration % L, jitter ratio): the
#: cmu_131 dialect's clips and the pybvh fixture do not meet every goal yet (docs/clips.md: the 131 captures are
#: ~7x smoother than the walk, so the IK's own residual within its tolerance shows in the jitter and skate ratios)
NOT_YET = {
    # frames 370-400: the capture kneels on its left knee (root at 54 % of its standing height); the critter's foot
    # goes 17 % of a leg through the floor
    "131_01.bvh": "skate 0.27x, penetration 17 % (the kneel), jitter 2.9x",
    "131_02.bvh": "jitter 12x",
    "131_03.bvh": "skate 0.25x, floating 1.1 %, penetration 3.5 %, jitter 4.2x",
    # 75 frames at 30 fps; where its forearm turns 103 deg in a frame the per-frame joint-change cap drags the held
    # foot for 3 frames
    "pybvh_example.bvh": "skate 1.8x, floating 1.1 %, jitter 12x",
}
SHARED = sorted(MOTION.glob("**/*.bvh")) if MOTION.exists() else []


@needs_motion
@pytest.mark.parametrize("path", SHARED, ids=[p.name for p in SHARED])
def test_goals_on_every_shared_capture(critter: Rig, path: Path, request: pytest.FixtureRequest) -> None:
    if path.name in NOT_YET:
        request.applymarker(pytest.mark.xfail(reason=NOT_YET[path.name], strict=True))
    metrics = retarget(critter, read_bvh(path)).metrics()
    failed = {key: round(metrics[key], 4) for key, goal in GOALS.items() if not metrics[key] <= goal}
    assert not failed


@needs_motion
def test_a_smooth_capture_is_not_shaken_by_frames_the_ik_leaves_unfinished(critter: Rig) -> None:
    """CMU 131_01 (another converter's dialect) is ~7x smoother than the walk (its handles' mean third difference
    3e-4 leg lengths against 2e-3), and its legs and head reach full extension, where the IK converges slowly.
    A frame stopped at the step cap short of its target catches up in the next: a shake. With 5 steps a frame the
    hands, always within reach, shook at 11-13x the capture's; with enough steps every handle stays within 3.5x."""
    metrics = retarget(critter, read_bvh(MOTION / "cmu_131" / "131_01.bvh")).metrics()
    handles = [key.removeprefix("jitter.") for key in metrics if key.startswith("jitter.")]
    ratios = {h: metrics[f"jitter.{h}"] / metrics[f"capture_jitter.{h}"] for h in handles}
    assert ratios and max(ratios.values()) <= 3.5, ratios


def test_the_upright_frames_are_those_leaning_least() -> None:
    """A trunk (root, spine, head; y up) leaning 24° forward in most frames and 2-9° in five: those five are the
    upright frames; a trunk leaning within 10° all clip long is upright in every frame; no trunk: every frame."""
    leans = np.radians(np.r_[2.0, 5.0, 9.0, 3.0, 4.0, np.full(15, 24.0)])
    direction = np.stack([np.zeros_like(leans), np.cos(leans), np.sin(leans)], axis=1)  # (F, 3), y up, z forward
    positions = np.stack([np.zeros_like(direction), 0.3 * direction, 0.6 * direction], axis=1)  # (F, 3, 3)
    parts: list[tuple[str | None, str | None]] = [("hips", None), ("spine", None), ("head", None)]
    up = np.array([0.0, 1.0, 0.0])
    assert np.flatnonzero(upright_frames(positions, parts, up)).tolist() == [0, 1, 2, 3, 4]
    assert upright_frames(positions[:5], parts, up).all()
    legs: list[tuple[str | None, str | None]] = [("hips", None), ("thigh", "L"), ("thigh", "R")]
    assert upright_frames(positions, legs, up).all()


@needs_motion
def test_a_capture_leaning_through_most_of_the_clip_keeps_the_head_within_reach(critter: Rig) -> None:
    """CMU 131_02 leans its trunk by 24° (median) and stands upright only at the start and the end. With its median
    pose put on the critter's upright rest pose, every upright frame put the head target above the critter's
    straight spine: out of reach in 578 of 1,247 frames, the feet floating 2.2 % of a leg. With the median of the
    upright frames the head is out of reach in ~5 % of the frames and every foot goal holds."""
    result = retarget(critter, read_bvh(MOTION / "cmu_131" / "131_02.bvh"))
    head = result.mapping.index(next(m for m in result.mapping if m.startswith("head_top")))
    assert result.quality.reachable[head] >= 0.9
    metrics = result.metrics()
    for key in ("skate_ratio", "float_leg", "penetration_leg", "limit_excess_deg"):
        assert metrics[key] <= GOALS[key], (key, metrics[key])


@needs_motion
def test_the_cli_writes_the_report_into_the_header_and_the_json(tmp_path: Path, critter: Rig) -> None:
    """``--report`` writes the metrics as JSON (atomically; NaN as null) and the clip's header carries them;
    ``--puppet`` takes the servo speeds of a puppet config: the walk's T-pose → walk jump exceeds them."""
    clip, report = tmp_path / "walk.csv", tmp_path / "walk.json"
    puppet = Path(__file__).resolve().parents[1] / "hardware" / "critter.toml"
    args = ["retarget", str(WALK), "-o", str(clip), "--frames", "0:120", "--report", str(report), "--quiet"]
    assert main([*args, "--puppet", str(puppet)]) == 0
    data = json.loads(report.read_text())
    assert data["frames"] == 120 and data["clip"] == str(clip)
    metrics = data["metrics"]
    assert metrics["speed_excess_deg_s"] > 1000  # frame 0 → 1: the T-pose jump, far beyond 240 deg/s
    assert metrics["self_penetration_leg"] is None  # the critter has no collision geoms
    header = "\n".join(read_clip(clip, ik_model(critter)).metadata)
    assert "skate:" in header and "foot foot_L:" in header and "jitter:" in header
    assert main([*args, "--max-speed", "1e9"]) == 0
    assert json.loads(report.read_text())["metrics"]["speed_excess_deg_s"] == 0.0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--max-speed", "-1"], "--max-speed must be a positive number"),
        (["--ground", "nan"], "--ground must be a number"),
        (["--puppet", "missing.toml"], "missing.toml"),
    ],
)
def test_bad_report_options_are_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    bvh = tmp_path / "any.bvh"  # never read: the options are checked first
    out, report = tmp_path / "c.csv", tmp_path / "r.json"
    assert main(["retarget", str(bvh), "-o", str(out), "--report", str(report), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists() and not report.exists()


def test_speed_limits_by_dof_name(critter: Rig) -> None:
    from kinrig.retarget.artifacts import speed_limits

    model = ik_model(critter)
    index = RigIndex.from_model(model)
    limits = speed_limits(model, {"joint_21_z": 180.0, "joint_3_x": 240.0})
    assert limits is not None
    assert limits[index.qpos[21, 2]] == 180.0 and limits[index.qpos[3, 0]] == 240.0
    assert np.isinf(limits).sum() == model.nq - 2


#: a foot of many shapes on a hinge (tilted and turned by it), and a plane that does not count
SHAPES = """
<mujoco>
  <asset><mesh name="wedge" vertex="0 0 0  0.1 0 0  0 0.05 0  0 0 0.03  0.1 0.05 0.02"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="shin" pos="0 0 0.5">
      <joint name="ankle" type="hinge" axis="0.3 1 0.2"/>
      <body name="foot" pos="0 0 -0.2" euler="10 20 30">
        <geom name="sphere" type="sphere" size="0.03" pos="0.05 0 0"/>
        <geom name="capsule" type="capsule" size="0.02 0.04" pos="0 0.05 -0.02" euler="40 0 10"/>
        <geom name="cylinder" type="cylinder" size="0.025 0.03" pos="-0.04 0 0" euler="0 60 0"/>
        <geom name="box" type="box" size="0.05 0.02 0.01" pos="0 -0.03 -0.05" euler="5 15 25"/>
        <geom name="ellipsoid" type="ellipsoid" size="0.04 0.02 0.015" pos="0.02 0.02 -0.06" euler="30 -20 10"/>
        <geom name="wedge" type="mesh" mesh="wedge" pos="-0.02 -0.02 -0.07" euler="-15 35 5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def sampled_lowest(model: mujoco.MjModel, data: mujoco.MjData, geom: int, up: np.ndarray) -> float:
    """The lowest of many points on a geom's surface (directions on a fine sphere mapped onto it)."""
    rotation, centre = data.geom_xmat[geom].reshape(3, 3), data.geom_xpos[geom]
    size, kind = model.geom_size[geom], model.geom_type[geom]
    rng = np.random.default_rng(0)
    d = rng.normal(size=(40_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        points = size[0] * d
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        points = size[0] * d + np.outer(np.sign(d[:, 2]), [0, 0, size[1]])
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        rim = d[:, :2] / np.maximum(np.linalg.norm(d[:, :2], axis=1, keepdims=True), 1e-12)
        points = np.column_stack([size[0] * rim, np.sign(d[:, 2]) * size[1]])
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        points = np.sign(d) * size
    elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        points = size * d
    else:
        mesh = int(model.geom_dataid[geom])
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        points = np.asarray(model.mesh_vert[start : start + count], dtype=np.float64)
    return float(((centre + points @ rotation.T) @ up).min())


def test_the_lowest_point_of_a_robot_foot_is_that_of_its_geoms() -> None:
    """A foot of a sphere, capsule, cylinder, box, ellipsoid and mesh, turned through a range of ankle angles: the
    lowest point of each shape and of the whole foot equals the lowest of points sampled on their surfaces (the
    floor plane is not part of the foot)."""
    from kinrig.retarget.feet import foot_geoms, geom_frames, geoms_lowest

    model = mujoco.MjModel.from_xml_string(SHAPES)
    geoms = foot_geoms(model, [model.body("foot").id])
    assert sorted(model.geom(g).name for g in geoms) == sorted(
        ["sphere", "capsule", "cylinder", "box", "ellipsoid", "wedge"]
    )
    qpos = np.linspace(-1.2, 1.2, 5)[:, None]
    rotations, positions = geom_frames(model, qpos, geoms)
    data = mujoco.MjData(model)
    for k, angle in enumerate(qpos[:, 0]):
        data.qpos[0] = angle
        mujoco.mj_kinematics(model, data)
        sampled = []
        for column, geom in enumerate(geoms):
            one = geoms_lowest(model, [geom], rotations[k : k + 1, [column]], positions[k : k + 1, [column]], UP)
            sampled.append(sampled_lowest(model, data, geom, UP))
            assert one[0] == pytest.approx(sampled[-1], abs=5e-4), model.geom(geom).name  # the sampling's resolution
            assert one[0] <= sampled[-1] + 1e-12  # never above a point of the surface
        whole = geoms_lowest(model, geoms, rotations[k : k + 1], positions[k : k + 1], UP)[0]
        assert whole == pytest.approx(min(sampled), abs=5e-4)


@needs_motion
def test_a_given_ground_is_where_the_held_feet_stand(critter: Rig, walk: Motion) -> None:
    """``ground``: 2 cm above the feet's rest height; the character stands on it: the same clip 2 cm higher, its
    floating and penetration measured from the given ground the same."""
    frames = slice(1, 241)
    default = retarget(critter, walk, frames=frames)
    raised = retarget(critter, walk, frames=frames, ground=default.metrics()["ground"] + 0.02)
    mine, theirs = raised.metrics(), default.metrics()
    assert mine["ground"] == pytest.approx(theirs["ground"] + 0.02)
    for key in ("float_leg", "penetration_leg", "skate_ratio"):
        assert mine[key] == pytest.approx(theirs[key], abs=1e-6)
    assert raised.root is not None and default.root is not None
    np.testing.assert_allclose(raised.root - default.root, np.tile([0, 0, 0.02], (len(raised.root), 1)), atol=1e-9)
