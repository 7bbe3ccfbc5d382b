"""``kinrig solve``: targets file in, Euler angles (degrees, the course's rest-Euler layout) out; bad files are
reported with their line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import course_config, load_course

from kinrig.cli import main
from kinrig.core.rig import Rig
from kinrig.ik import VertexHandle
from kinrig.io.bundle import read_rest_transforms


def fk_positions(rig: Rig, euler_deg: np.ndarray, joints: list[int]) -> np.ndarray:
    return rig.global_transforms(euler_deg)[joints, :3, 3]


def posed_rig_targets(rig: Rig, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(euler_deg, handle positions) of a random pose within ±20° of rest, by the rig's own numpy FK."""
    euler = rig.rest_euler_deg + np.random.default_rng(seed).uniform(-20, 20, rig.rest_euler_deg.shape)
    return euler, fk_positions(rig, euler, rig.handles)


def read_euler(path: Path, count: int) -> np.ndarray:
    values = np.array(path.read_text().split(), dtype=float)
    assert values.size == 3 * count
    return values.reshape(count, 3)


def test_solve_writes_euler_degrees_that_reach_the_targets(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rig = load_course("armadillo")
    _, targets = posed_rig_targets(rig)
    target_file = tmp_path / "targets.txt"
    target_file.write_text(
        "# the four IK handles in skin.config order\n" + "\n".join(" ".join(map(str, p.tolist())) for p in targets)
    )
    out = tmp_path / "pose.txt"
    assert main(["solve", str(course_config("armadillo")), "--targets", str(target_file), "-o", str(out)]) == 0
    assert "converged" in capsys.readouterr().err
    assert len(out.read_text().splitlines()) == 1  # one line, like the rest-Euler block
    euler = read_euler(out, rig.num_joints)
    reached = fk_positions(rig, euler, rig.handles)
    assert np.linalg.norm(reached - targets, axis=1).max() <= 1e-4 * rig.size()


def test_solve_with_named_joint_and_vertex_handles_and_full_output(tmp_path: Path) -> None:
    rig = load_course("armadillo")
    euler_goal, _ = posed_rig_targets(rig, seed=1)
    joint_target = fk_positions(rig, euler_goal, [15])[0]
    vertex = VertexHandle.from_rig(rig, 2500)
    now, rest = rig.global_transforms(euler_goal), rig.global_transforms()
    point = np.append(vertex.rest_position, 1.0)
    vertex_target = sum(
        w * (now[j] @ np.linalg.solve(rest[j], point))[:3] for j, w in zip(vertex.joints, vertex.weights, strict=True)
    )
    target_file = tmp_path / "targets.txt"
    coordinates = [" ".join(map(str, p.tolist())) for p in (joint_target, vertex_target)]
    target_file.write_text(f"15 {coordinates[0]}  # a hand\nv2500 {coordinates[1]}\n")
    out = tmp_path / "jointRestTransforms.txt"
    code = main(["solve", str(course_config("armadillo")), "--targets", str(target_file), "-o", str(out), "--full"])
    assert code == 0
    translations, euler, orients, orders = read_rest_transforms(out, rig.num_joints)
    assert np.array_equal(translations, rig.rest_translations) and np.array_equal(orients, rig.joint_orients_deg)
    assert orders == rig.rotate_orders
    assert np.linalg.norm(fk_positions(rig, euler, [15])[0] - joint_target) <= 1e-4 * rig.size()
    now = rig.global_transforms(euler)
    reached = sum(
        w * (now[j] @ np.linalg.solve(rest[j], point))[:3] for j, w in zip(vertex.joints, vertex.weights, strict=True)
    )
    assert np.linalg.norm(reached - vertex_target) <= 1e-4 * rig.size()


def test_unreachable_targets_write_the_closest_pose_and_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    target_file = tmp_path / "targets.txt"
    target_file.write_text("15 0 0 100\n")
    out = tmp_path / "pose.txt"
    code = main(
        ["solve", str(course_config("armadillo")), "--targets", str(target_file), "-o", str(out), "--max-iters", "30"]
    )
    assert code == 1 and "did NOT converge" in capsys.readouterr().err
    assert np.isfinite(read_euler(out, 22)).all()


def test_solve_prints_to_stdout_without_output(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rig = load_course("armadillo")
    target_file = tmp_path / "targets.txt"
    target_file.write_text("\n".join(" ".join(map(str, p.tolist())) for p in rig.rest_joint_positions()[rig.handles]))
    assert main(["solve", str(course_config("armadillo")), "--targets", str(target_file), "--method", "pinv"]) == 0
    printed = np.array(capsys.readouterr().out.split(), dtype=float).reshape(-1, 3)
    assert np.allclose(printed, rig.rest_euler_deg)  # at rest already: zero iterations, the rest angles


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 2\n", "targets.txt:1: expected 'x y z' or 'HANDLE x y z'"),
        ("15 0 0 0\n0 0 0\n", "targets.txt:2: mixes"),
        ("15 0 a 0\n", "targets.txt:1: coordinates"),
        ("15 0 nan 0\n", "targets.txt:1: coordinates must be finite"),
        ("99 0 0 0\n", "targets.txt:1: joint 99 is out of range"),
        ("v999999 0 0 0\n", "targets.txt:1: vertex 999999 is out of range"),
        ("hand 0 0 0\n", "targets.txt:1: handle 'hand'"),
        ("0 0 0\n", "targets.txt: 1 targets for the bundle's 4 IK handles"),
        ("# nothing\n", "targets.txt: the targets file has no targets"),
        ("15 0 0 0\n15 1 1 1\n", "a handle is given twice"),
    ],
)
def test_bad_targets_files_name_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, text: str, message: str
) -> None:
    target_file = tmp_path / "targets.txt"
    target_file.write_text(text)
    assert main(["solve", str(course_config("armadillo")), "--targets", str(target_file)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kinrig: error: ") and message in err


def test_vertex_handles_need_weights(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    target_file = tmp_path / "targets.txt"
    target_file.write_text("v10 0 0 0\n")
    code = main(["solve", str(course_config("dragon")), "--targets", str(target_file)])
    err = capsys.readouterr().err
    assert "weights file not found" in err  # the dragon's weights file is missing (a warning line)
    assert code == 2 and "needs skin weights" in err


def test_missing_targets_file_and_bad_settings(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["solve", str(course_config("armadillo")), "--targets", str(tmp_path / "none.txt")]) == 2
    assert "none.txt: targets file not found" in capsys.readouterr().err
    target_file = tmp_path / "targets.txt"
    target_file.write_text("15 0 0 0\n")
    assert main(["solve", str(course_config("armadillo")), "--targets", str(target_file), "--posture", "3"]) == 2
    assert "posture_weight" in capsys.readouterr().err


def test_help_documents_the_targets_format(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    assert "HANDLE x y z" in text and "v<N>" in text and "degrees" in text


def test_solve_pins_joints(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``--pin 0,9``: the root and the lower spine keep their rest angles; the limbs still reach."""
    rig = load_course("armadillo")
    targets = rig.rest_joint_positions()[rig.handles] + [0.03 * rig.size(), 0.0, 0.0]
    target_file = tmp_path / "targets.txt"
    target_file.write_text("\n".join(" ".join(map(str, p.tolist())) for p in targets))
    out = tmp_path / "pose.txt"
    config = str(course_config("armadillo"))
    assert main(["solve", config, "--targets", str(target_file), "--pin", "0,9", "-o", str(out)]) == 0
    euler = read_euler(out, rig.num_joints)
    assert np.array_equal(euler[[0, 9]], rig.rest_euler_deg[[0, 9]])
    assert not np.allclose(euler[10], rig.rest_euler_deg[10])
    assert main(["solve", config, "--targets", str(target_file), "--pin", "0,99"]) == 2
    assert "--pin: joint 99 is out of range" in capsys.readouterr().err


def test_solve_reads_orientation_targets(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """'quat' and 'euler ORDER a b c' lines: the handle joints' global rotations reach them; --orient holds
    another handle at its rest orientation."""
    from kinrig.core.rotations import euler_matrix, matrix_to_quat

    rig = load_course("armadillo")
    euler, _ = posed_rig_targets(rig, seed=3)
    world = rig.global_transforms(euler)
    rotation_15 = world[15, :3, :3]
    angles = np.degrees(
        [
            np.arctan2(rotation_15[2, 1], rotation_15[2, 2]),
            -np.arcsin(rotation_15[2, 0]),
            np.arctan2(rotation_15[1, 0], rotation_15[0, 0]),
        ]
    )  # R = Rz Ry Rx: order xyz
    assert np.allclose(euler_matrix(np.radians(angles), "xyz"), rotation_15)
    quat_19 = matrix_to_quat(world[19, :3, :3])
    lines = [
        "15 " + " ".join(map(str, world[15, :3, 3])) + " euler xyz " + " ".join(map(str, angles)),
        "19 " + " ".join(map(str, world[19, :3, 3])) + " quat " + " ".join(map(str, quat_19)),
        "4 " + " ".join(map(str, world[4, :3, 3])),
    ]
    target_file = tmp_path / "targets.txt"
    target_file.write_text("\n".join(lines) + "\n")
    out = tmp_path / "pose.txt"
    args = ["solve", str(course_config("armadillo")), "--targets", str(target_file), "--orient", "4", "-o", str(out)]
    assert main([*args, "--max-iters", "400"]) == 0
    assert "orientation errors" in capsys.readouterr().err
    solved = rig.global_transforms(read_euler(out, rig.num_joints))
    rest = rig.global_transforms()
    for joint, goal in ((15, rotation_15), (19, world[19, :3, :3]), (4, rest[4, :3, :3])):
        turn = solved[joint, :3, :3] @ goal.T
        assert np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)) <= 2e-4, joint
    target_file.write_text("15 0 0 0 euler abc 1 2 3\n")
    assert main(args) == 2
    assert "targets.txt:1: expected 'euler ORDER a b c'" in capsys.readouterr().err
