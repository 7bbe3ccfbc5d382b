"""Robot models (MJCF) read as they are: the shared robots' joints, their handles by name and by shape, bad
files as one line (a mutation test), and ``kinrig inspect``."""

from __future__ import annotations

import random
import re
import shutil
from pathlib import Path

import mujoco
import pytest

from kinrig.cli import main
from kinrig.core.errors import InputError
from kinrig.io.robot import describe, load_robot
from kinrig.io.robot_handles import find_handles

ROBOTS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robots"
OP3 = ROBOTS / "op3" / "op3.xml"
TODDY = ROBOTS / "toddlerbot" / "toddy_mocap.xml"
GYM = ROBOTS / "gym_humanoid" / "humanoid.xml"
pytestmark = pytest.mark.skipif(not GYM.exists(), reason="shared robot models not present")


def handles(path: Path) -> dict[str, str]:
    found, _ = find_handles(load_robot(path))
    return {hit.role: hit.body for hit in found}


@pytest.mark.parametrize(
    ("path", "hinges", "ranged", "posture"),
    [(OP3, 20, 0, "qpos0 (no keyframe)"), (TODDY, 22, 22, "keyframe 'home'"), (GYM, 17, 17, "keyframe 0 (unnamed)")],
)
def test_the_shared_robots_load_with_a_free_root_and_their_hinges(
    path: Path, hinges: int, ranged: int, posture: str
) -> None:
    robot = load_robot(path)
    assert robot.root_joint is not None  # a free root
    assert [joint.kind for joint in robot.joints] == ["hinge"] * hinges
    assert sum(joint.range is not None for joint in robot.joints) == ranged
    assert robot.posture_name == posture
    assert len(robot.actuators) == hinges


def test_op3_handles_are_its_elbow_ankle_and_head_links() -> None:
    assert handles(OP3) == {
        "head": "head_tilt_link",
        "left_hand": "l_el_link",
        "right_hand": "r_el_link",
        "left_foot": "l_ank_roll_link",
        "right_foot": "r_ank_roll_link",
    }


def test_toddlerbot_sides_come_from_where_unsided_bodies_are() -> None:
    found, missing = find_handles(load_robot(TODDY))
    by_role = {hit.role: hit for hit in found}
    assert {role: hit.body for role, hit in by_role.items()} == {
        "head": "head",
        "left_hand": "hand",
        "right_hand": "hand_2",
        "left_foot": "ank_roll_link",
        "right_foot": "ank_roll_link_2",
    }
    assert "its place" in by_role["right_hand"].why and by_role["right_hand"].rule == "name"
    assert missing == []


def test_gym_humanoid_has_no_head_and_its_lower_arms_are_hands() -> None:
    found, missing = find_handles(load_robot(GYM))
    assert {hit.role: hit.body for hit in found} == {
        "left_hand": "left_lower_arm",
        "right_hand": "right_lower_arm",
        "left_foot": "left_foot",
        "right_foot": "right_foot",
    }
    assert [miss.role for miss in missing] == ["head"]


def renamed(path: Path) -> tuple[mujoco.MjModel, dict[str, str]]:
    """The model with every body renamed ``part<i>`` (references kept), and old name → new."""
    spec = mujoco.MjSpec.from_file(str(path))
    new = {body.name: f"part{i}" for i, body in enumerate(spec.bodies[1:])}
    for body in spec.bodies[1:]:
        body.name = new[body.name]
    for light in spec.lights:
        light.targetbody = new.get(light.targetbody, light.targetbody)
    for exclude in spec.excludes:
        exclude.bodyname1 = new.get(exclude.bodyname1, exclude.bodyname1)
        exclude.bodyname2 = new.get(exclude.bodyname2, exclude.bodyname2)
    return spec.compile(), new


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        (OP3, {"head": "head_tilt_link", "left_hand": "l_el_link", "right_hand": "r_el_link",
               "left_foot": "l_ank_roll_link", "right_foot": "r_ank_roll_link"}),
        (TODDY, {"head": "head", "left_hand": "hand", "right_hand": "hand_2",
                 "left_foot": "left_toe_link", "right_foot": "right_toe_link"}),
        (GYM, {"left_hand": "left_lower_arm", "right_hand": "right_lower_arm",
               "left_foot": "left_foot", "right_foot": "right_foot"}),
    ],
)  # fmt: skip
def test_meaningless_names_fall_back_to_the_skeletons_shape(path: Path, expected: dict[str, str]) -> None:
    model, new = renamed(path)
    found, _ = find_handles(describe(path, model))
    assert {hit.role: hit.body for hit in found} == {role: new[body] for role, body in expected.items()}
    assert {hit.rule for hit in found} == {"shape"}


def test_handles_given_override_and_an_unknown_body_is_one_line() -> None:
    robot = load_robot(OP3)
    found, missing = find_handles(robot, ["l_el_link", "body_link"])
    assert [(hit.body, hit.rule) for hit in found] == [("l_el_link", "--handles"), ("body_link", "--handles")]
    with pytest.raises(InputError, match="no body 'nope'"):
        find_handles(robot, ["nope"])


@pytest.fixture(scope="module")
def copies(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The three robots copied with their asset folders (never edited in place)."""
    root = tmp_path_factory.mktemp("robots")
    out = []
    for path in (OP3, TODDY, GYM):
        folder = root / path.parent.name
        shutil.copytree(path.parent, folder)
        out.append(folder / path.name)
    return out


def mutants(text: str, rng: random.Random) -> list[str]:
    lines = text.splitlines(keepends=True)
    out = [text[: rng.randrange(len(text))] for _ in range(6)]
    for _ in range(6):
        drop = rng.randrange(len(lines))
        out.append("".join(lines[:drop] + lines[drop + 1 :]))
    numbers = list(re.finditer(r"-?\d+\.?\d*", text))
    for _ in range(6):
        hit = rng.choice(numbers)
        out.append(text[: hit.start()] + rng.choice(["x", "1e999", "nan", "-", "1 2 3 4 5"]) + text[hit.end() :])
    attributes = list(re.finditer(r" (\w+)=", text))
    for _ in range(6):
        hit = rng.choice(attributes)
        out.append(text[: hit.start(1)] + hit.group(1) + "zz" + text[hit.end(1) :])
    out.append(re.sub(r"<joint [^>]*/>", "", re.sub(r"<freejoint[^>]*/>", "", text)))
    return out


def test_every_mutant_loads_or_says_one_line_naming_the_file(copies: list[Path]) -> None:
    rng = random.Random(520)
    messages = 0
    for original in copies:
        text = original.read_text()
        for k, mutant in enumerate(mutants(text, rng)):
            path = original.with_name(f"mutant{k}.xml")
            path.write_text(mutant)
            try:
                load_robot(path)
            except InputError as err:
                messages += 1
                assert "\n" not in str(err) and str(err).startswith(f"{path}: "), str(err)
    assert messages > 20  # most mutants are bad input


def test_missing_mesh_and_no_joints_say_what_they_found(copies: list[Path]) -> None:
    op3 = copies[0]
    meshes = sorted((op3.parent / "assets").glob("*.stl"))
    meshes[0].rename(meshes[0].with_suffix(".gone"))
    try:
        with pytest.raises(InputError, match=re.escape(meshes[0].name)) as err:
            load_robot(op3)
        assert str(err.value).startswith(f"{op3}: MuJoCo cannot load it")
    finally:
        meshes[0].with_suffix(".gone").rename(meshes[0])
    still = copies[2].with_name("still.xml")
    text = re.sub(r"<joint [^>]*/>", "", copies[2].read_text())
    text = re.sub(r"<keyframe>.*?</keyframe>", "", text, flags=re.S)
    text = re.sub(r"<(actuator|tendon)>.*?</\1>", "", text, flags=re.S)
    still.write_text(text)
    with pytest.raises(InputError, match="no movable joint .* found 13 bodies, no joints"):
        load_robot(still)
    with pytest.raises(InputError, match="no such file"):
        load_robot(still.with_name("absent.xml"))


def test_kinrig_inspect_prints_the_summary_and_handles(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(GYM)]) == 0
    out = capsys.readouterr().out
    assert "root: free joint 'root' on 'torso'" in out
    assert "movable joints (17: 17 hinge; 17 with a range):" in out
    assert "left_hand: left_lower_arm  [name]" in out
    assert "head: not found" in out
    assert main(["inspect", str(OP3)]) == 0
    out = capsys.readouterr().out
    assert "posture: qpos0 (no keyframe)" in out and "no range" in out
    assert "left_foot: l_ank_roll_link  [name]" in out
    assert main(["inspect"]) == 0  # the bundled critter: its handles from skin.config
    assert "[skin.config] IKJointIDs entry 0" in capsys.readouterr().out


def test_kinrig_inspect_bad_file_is_exit_2_and_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='hinge' foo='1'/></body></worldbody></mujoco>")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"kinrig: error: {bad}: ") and "foo" in err
