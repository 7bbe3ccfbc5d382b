"""The BVH reader: every channel order against scipy's rotations, the shared capture files, bad files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinrig.cli import main
from kinrig.core.errors import InputError
from kinrig.io.bvh import read_bvh
from kinrig.io.paths import find_course_data

_COURSE = find_course_data()
#: the shared captures, beside the course's bundles (``…/data/motion``), else beside the checkout
MOTION = (_COURSE.parent if _COURSE else Path(__file__).resolve().parents[1].parent / "shared" / "data") / "motion"
WALK = MOTION / "cmu_12_01_walk.bvh"
PYBVH = MOTION / "pybvh_example.bvh"
needs_motion = pytest.mark.skipif(not WALK.exists(), reason="shared motion data not found")

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def chain_bvh(rng: np.random.Generator, frames: int) -> tuple[str, list[dict]]:
    """A BVH text of a chain: a 6-channel root, one joint per rotation order (one of them with 6 channels,
    positions listed after rotations), an End Site; tabs and CRLF line ends. Returns the text and, per
    joint, its offset, order, whether it has position channels and its channel values."""
    joints: list[dict[str, Any]] = []
    lines = ["HIERARCHY"]
    depth = 0
    for j, order in enumerate(("ZXY", *ORDERS)):
        offset = rng.uniform(-1, 1, 3).round(4) if j else np.zeros(3)
        positions = j in (0, 4)
        rotations = [f"{axis}rotation" for axis in order]
        names = ["Xposition", "Yposition", "Zposition"]
        channels = (names + rotations) if j == 0 else (rotations + names if positions else rotations)
        tab = "\t" * depth
        lines += [f"{tab}{'ROOT' if j == 0 else 'JOINT'} j{j}", f"{tab}{{"]
        lines.append(f"{tab}\tOFFSET {' '.join(f'{v:.4f}' for v in offset)}")
        lines.append(f"{tab}\tCHANNELS {len(channels)} {' '.join(channels)}")
        joints.append({"offset": offset, "order": order, "positions": positions, "channels": channels})
        depth += 1
    tab = "\t" * depth
    lines += [f"{tab}End Site", f"{tab}{{", f"{tab}\tOFFSET 0.0 0.5 0.25", f"{tab}}}"]
    for d in range(depth - 1, -1, -1):
        lines.append("\t" * d + "}")
    lines += ["MOTION", f"Frames:\t{frames}", "Frame Time: 0.04"]
    values = []
    for joint in joints:
        joint["values"] = rng.uniform(-180, 180, (frames, len(joint["channels"]))).round(6)
        values.append(joint["values"])
    table = np.hstack(values)
    lines += ["  ".join(f"{v:.6f}" for v in row) for row in table]
    return "\r\n".join(lines) + "\r\n", joints


def scipy_forward(joints: list[dict], frame: int) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of the chain and its End Site at ``frame``, by scipy: channels listed
    Z Y X are the intrinsic rotation 'ZYX' (upper case in scipy)."""
    rotation = Rotation.identity()
    position = np.zeros(3)
    positions, rotations = [], []
    for joint in joints:
        channels = joint["channels"]
        values = dict(zip(channels, joint["values"][frame], strict=True))
        local = Rotation.from_euler(joint["order"], [values[f"{a}rotation"] for a in joint["order"]], degrees=True)
        translation = joint["offset"] + (
            np.array([values[f"{a}position"] for a in "XYZ"]) if "Xposition" in values else 0.0
        )
        position = position + rotation.apply(translation)
        rotation = rotation * local
        positions.append(position)
        rotations.append(rotation.as_matrix())
    positions.append(position + rotation.apply([0.0, 0.5, 0.25]))
    return np.array(positions), np.array(rotations)


def test_every_channel_order_matches_scipy(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    text, joints = chain_bvh(rng, frames=6)
    path = tmp_path / "chain.bvh"
    path.write_bytes(text.encode())
    motion = read_bvh(path)
    assert motion.names == [f"j{j}" for j in range(7)] + ["j6_End"]
    assert motion.end == [False] * 7 + [True]
    assert motion.num_frames == 6 and motion.frame_time == pytest.approx(0.04)
    positions, rotations = motion.forward()
    for frame in range(6):
        expected_p, expected_r = scipy_forward(joints, frame)
        np.testing.assert_allclose(positions[frame], expected_p, atol=1e-9)
        np.testing.assert_allclose(rotations[frame, :7], expected_r, atol=1e-12)
    some, _ = motion.forward(np.array([4, 1]))
    np.testing.assert_allclose(some, positions[[4, 1]])


BRANCHED = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT still
  {
    OFFSET 1 0 0
    CHANNELS 0
    JOINT arm
    {
      OFFSET 0 2 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 0 1
      }
    }
  }
  JOINT slider
  {
    OFFSET -1 0 0
    CHANNELS 3 Xposition Yposition Zposition
    JOINT tip
    {
      OFFSET 0 -1 0.5
      CHANNELS 3 Xrotation Zrotation Yrotation
    }
  }
  JOINT leaf
  {
    OFFSET 0 0 3
    CHANNELS 0
  }
}
MOTION
"""


def test_branched_skeleton_matches_joint_by_joint_fk(tmp_path: Path) -> None:
    """Depth order, channel-less joints inside the tree and at its leaves, position-only joints, several
    channel orders: the vectorised FK against a joint-by-joint one (scipy rotations, parents first)."""
    rng = np.random.default_rng(3)
    table = rng.uniform(-180, 180, (5, 15)).round(4)
    path = tmp_path / "branched.bvh"
    rows = "\n".join(" ".join(f"{v:.4f}" for v in row) for row in table)
    path.write_text(BRANCHED + f"Frames: 5\nFrame Time: 0.1\n{rows}\n")
    motion = read_bvh(path)
    assert motion.names == ["root", "still", "arm", "arm_End", "slider", "tip", "leaf"]
    positions, rotations = motion.forward()
    for frame in range(5):
        world_r: list[Rotation] = []
        world_p: list[np.ndarray] = []
        for j, names in enumerate(motion.channels):
            values = dict(zip(names, table[frame, motion.first[j] : motion.first[j] + len(names)], strict=True))
            order = "".join(name[0] for name in names if name.endswith("rotation"))
            local = (
                Rotation.from_euler(order, [values[f"{a}rotation"] for a in order], degrees=True)
                if order
                else Rotation.identity()
            )
            t = motion.offsets[j] + np.array([values.get(f"{a}position", 0.0) for a in "XYZ"])
            parent = motion.parents[j]
            world_p.append(t if parent < 0 else world_p[parent] + world_r[parent].apply(t))
            world_r.append(local if parent < 0 else world_r[parent] * local)
        np.testing.assert_allclose(positions[frame], world_p, atol=1e-9)
        np.testing.assert_allclose(rotations[frame], [r.as_matrix() for r in world_r], atol=1e-12)
    kept, local = motion.positions_and_local()
    np.testing.assert_array_equal(kept, positions)
    np.testing.assert_array_equal(local, motion.kinematics()[2])


@needs_motion
@pytest.mark.parametrize(
    ("path", "frames", "joints", "frame_time", "first"),
    [
        (WALK, 524, 38, 1 / 120, ("Hips", "Xposition Yposition Zposition Zrotation Yrotation Xrotation")),
        (PYBVH, 75, 29, 1 / 30, ("Hips", "Xposition Yposition Zposition Xrotation Zrotation Yrotation")),
    ],
)
def test_shared_files(path: Path, frames: int, joints: int, frame_time: float, first: tuple[str, str]) -> None:
    motion = read_bvh(path)
    assert (motion.num_frames, motion.num_joints) == (frames, joints)
    assert motion.frame_time == pytest.approx(frame_time, rel=1e-4)
    assert (motion.names[0], " ".join(motion.channels[0])) == first
    assert all(len(c) == 3 for c in motion.channels[1:] if c)  # 3 rotation channels below the root
    positions, rotations = motion.forward()
    # FK is rigid: every bone keeps its OFFSET length in every frame, every rotation stays orthonormal
    child = np.arange(1, joints)
    lengths = np.linalg.norm(positions[:, child] - positions[:, motion.parents[child]], axis=2)
    np.testing.assert_allclose(lengths, np.broadcast_to(np.linalg.norm(motion.offsets[child], axis=1), lengths.shape))
    np.testing.assert_allclose(
        rotations @ rotations.transpose(0, 1, 3, 2), np.broadcast_to(np.eye(3), rotations.shape), atol=1e-12
    )
    # an independent FK (scipy, joint by joint) of some frames agrees
    for frame in (0, frames // 2, frames - 1):
        for j in range(joints):
            parent = motion.parents[j]
            if parent < 0:
                continue
            expected = positions[frame, parent] + rotations[frame, parent] @ motion.offsets[j]
            np.testing.assert_allclose(positions[frame, j], expected, atol=1e-9)
            if motion.channels[j]:
                order = "".join(c[0] for c in motion.channels[j])
                start = motion.first[j]
                local = Rotation.from_euler(order, motion.values[frame, start : start + 3], degrees=True)
                np.testing.assert_allclose(rotations[frame, j], rotations[frame, parent] @ local.as_matrix(), atol=1e-9)


@needs_motion
def test_the_walk_walks() -> None:
    motion = read_bvh(WALK)
    positions, _ = motion.forward()
    hips = positions[:, 0]
    travel = hips[-1] - hips[0]
    assert abs(travel[2]) > 40 and abs(travel[0]) < 5  # along z, in the file's units
    head, foot = positions[:, motion.index("Head")], positions[:, motion.index("LeftFoot")]
    assert (head[:, 1] > hips[:, 1]).all() and (foot[:, 1] < hips[:, 1]).all()  # y up


GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Leg
  {
    OFFSET 0 -1 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 1 0 0 0 0 10 0 0
0 1 0 0 0 0 20 0 0
"""


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        ("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Wrotation Yrotation", 9, "unknown channel"),
        ("CHANNELS 3 Zrotation", "CHANNELS 7 Zrotation", 9, "channel count"),
        ("OFFSET 0 -1 0\n    CHANNELS", "OFFSET 0 x 0\n    CHANNELS", 8, "not a number"),
        ("Frames: 2", "Frames: 3", 20, "'Frames: 3' but 2 frame lines"),
        ("0 1 0 0 0 0 20 0 0", "0 1 0 0 0 0 20 0", 20, "8 values"),
        ("0 1 0 0 0 0 20 0 0", "0 1 0 0 0 0 2O 0 0", 20, "'2O' is not a number"),
        ("Frame Time: 0.1", "Frame Time: -0.1", 18, "frame time"),
        ("JOINT Leg", "JOINT Hips", 6, "used twice"),
        ("MOTION", "MOTIONS", None, "no MOTION"),
        ("  }\n}\nMOTION", "  }\nMOTION", 14, "file ends"),
        ("End Site", "End Sight", 10, "expected 'Site'"),
        ("ROOT Hips", "ROOT Hips\n{\n}\nROOT Other", 4, "expected 'OFFSET'"),
    ],
)
def test_bad_files_give_one_file_line_error(tmp_path: Path, old: str, new: str, line: int | None, message: str) -> None:
    assert old in GOOD
    path = tmp_path / "bad.bvh"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(InputError) as caught:
        read_bvh(path)
    text = str(caught.value)
    assert "\n" not in text and message in text
    if line is not None:
        assert text.startswith(f"{path}:{line}: ")


def test_good_file_reads(tmp_path: Path) -> None:
    path = tmp_path / "good.bvh"
    path.write_text(GOOD.replace(" ", "\t"))
    motion = read_bvh(path)
    positions, _ = motion.forward()
    # the leg turns 10° then 20° about z: its End Site swings towards +x
    np.testing.assert_allclose(positions[:, 2, 0], [np.sin(np.radians(10)), np.sin(np.radians(20))], atol=1e-12)


def test_cli_bad_bvh_exits_2_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.bvh"
    path.write_text(GOOD.replace("Frames: 2", "Frames: two"))
    out = tmp_path / "clip.csv"
    assert main(["retarget", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"kinrig: error: {path}:17: ")
    assert not out.exists()
    assert main(["retarget", str(tmp_path / "missing.bvh"), "-o", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
