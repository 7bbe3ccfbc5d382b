"""Puppet configs: the shipped ones fit their characters; bad ones fail naming file, line and parameter."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import ROOT, course_config
from servo_testing import config_text

from kinrig.core.errors import InputError
from kinrig.core.mjcf import build_model
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import find_course_data
from kinrig.servo import load_puppet_config, write_zero_offsets
from kinrig.servo.config import PuppetConfig, parse_puppet_config
from kinrig.servo.worker import dof_addresses

HARDWARE = ROOT / "hardware"
SHIPPED = sorted(HARDWARE.glob("*.toml"))


def _character(config: PuppetConfig) -> Path:
    assert config.character is not None, f"{config.path}: no character"
    return config.character


def test_the_two_configs_ship() -> None:
    assert {p.name for p in SHIPPED} >= {"armadillo_arm.toml", "critter.toml"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_config_binds_to_its_character(path: Path) -> None:
    course = re.search(r'^character\s*=\s*"course:(\w+)"', path.read_text(), re.MULTILINE)
    if course:
        course_config(course.group(1))  # skips without the course's bundles
    config = load_puppet_config(path)
    assert config.character is not None and config.character.exists(), f"{path}: character missing"
    model = build_model(load_bundle(_character(config)), mesh=False)
    addresses, rest = dof_addresses(model, [s.dof for s in config.servos])
    assert len(set(addresses.tolist())) == len(config.servos)  # one servo per DOF
    for servo, address in zip(config.servos, addresses, strict=True):
        joint = int(np.flatnonzero(model.jnt_qposadr == address)[0])
        if model.jnt_limited[joint]:  # the servo range stays inside the character's joint range
            low, high = np.degrees(model.jnt_range[joint] - rest[list(addresses).index(address)])
            assert low - 1e-6 <= servo.min_angle and servo.max_angle <= high + 1e-6, servo.label


def test_armadillo_config_is_an_arm_of_six_or_more_servos() -> None:
    course_config("armadillo")
    config = load_puppet_config(HARDWARE / "armadillo_arm.toml")
    assert len(config.servos) >= 6
    rig = load_bundle(_character(config))
    joints = {int(s.dof.split("_")[1]) for s in config.servos}
    # an arm: a chain that branches off the spine above the hips and ends in an IK handle
    positions = rig.rest_joint_positions()
    chain_end = max(joints)
    assert chain_end in rig.handles or any(h in rig.descendants(chain_end) for h in rig.handles)
    assert all(positions[j][1] > positions[rig.root][1] for j in joints)  # above the root: not a leg
    for j in joints:  # each joint is the parent of the next one up the chain
        assert j == min(joints) or rig.parents[j] in joints


def _servo(**overrides: object) -> dict:
    return {"id": 1, "dof": "joint_1_x", **overrides}


def _error(tmp_path: Path, text: str) -> InputError:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_puppet_config(path)
    return info.value


@pytest.mark.parametrize(
    ("servo", "key", "needle"),
    [
        (_servo(direction=2), "direction", "must be 1 or -1"),
        (_servo(model="XL999"), "model", "unknown servo model"),
        (_servo(gear_ratio=0.0), "gear_ratio", "must be > 0"),
        (_servo(max_angle=200.0), "max_angle", "outside the XL430-W250's 0…4095"),
        (_servo(min_angle=10.0, max_angle=5.0), "min_angle", "must be below max_angle"),
        (_servo(zero_offset=5000), "zero_offset", "must be 0…4095"),
        (_servo(dof="left elbow"), "dof", "must name a hinge"),
        (_servo(max_speed="fast"), "max_speed", "must be float"),
        (_servo(speed=3.0), "speed", "unknown key 'speed'"),
    ],
)
def test_bad_servo_is_located(tmp_path: Path, servo: dict, key: str, needle: str) -> None:
    text = config_text([{"id": 7, "dof": "joint_2_y"}, servo])
    err = _error(tmp_path, text)
    lines = text.splitlines()
    assert err.line is not None and lines[err.line - 1].split("=")[0].strip() == key
    assert needle in str(err) and str(err).startswith(f"{tmp_path / 'bad.toml'}:{err.line}: ")


def test_other_defects(tmp_path: Path) -> None:
    assert "used twice" in str(_error(tmp_path, config_text([_servo(), _servo(dof="joint_2_x")])))
    err = _error(tmp_path, config_text([_servo()], bus={"baudrate": 12345}))
    assert "baudrate" in str(err) and err.line == 5
    err = _error(tmp_path, "[bus]\nbaudrate = \n")
    assert "not valid TOML" in str(err) and err.line == 2
    assert "missing zero_offset" in str(
        _error(tmp_path, '[[servo]]\nid = 1\nmodel = "XL430-W250"\ndof = "joint_1_x"\n')
    )
    assert "no servos" in str(_error(tmp_path, "[bus]\n"))


def test_tick_mapping_honours_direction_offset_and_gear() -> None:
    text = config_text([_servo(zero_offset=1000, direction=-1, gear_ratio=2.5, min_angle=-40, max_angle=30)])
    (servo,) = parse_puppet_config(text, Path("x.toml")).servos
    # 10 degrees of joint = 25 degrees of servo, the other way round: 1000 − 25/360·4096
    assert math.isclose(servo.tick(math.radians(10)), 1000 - 25 / 360 * 4096)
    assert math.isclose(servo.angle(servo.tick(0.3)), 0.3)
    # limits in ticks, rounded inwards: +30° → 1000 − 853.3, −40° → 1000 + 1137.8
    assert servo.tick_limits == (math.ceil(1000 - 75 / 360 * 4096), math.floor(1000 + 100 / 360 * 4096))
    # 180°/s at 100 Hz: 1.8° of joint = 4.5° of servo = 51.2 ticks a cycle
    assert servo.step_ticks(0.01) == 51


def test_write_zero_offsets_keeps_comments_and_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "puppet.toml"
    text = "# my puppet\n" + config_text([_servo(), _servo(id=2, dof="joint_2_z")]).replace(
        "zero_offset = 2048", "zero_offset = 2048  # ticks at rest", 1
    )
    path.write_text(text)
    config = write_zero_offsets(path, {1: 1900, 2: 2200})
    assert [s.zero_offset for s in config.servos] == [1900, 2200]
    new = path.read_text()
    assert new.startswith("# my puppet\n") and "zero_offset = 1900  # ticks at rest" in new
    assert new.replace("1900", "2048").replace("2200", "2048") == text
    # an offset that would push the limits out of 0…4095 is refused and the file stays as it was
    before = path.read_bytes()
    with pytest.raises(InputError, match="zero_offset|min_angle|max_angle"):
        write_zero_offsets(path, {1: 10})
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["puppet.toml"]  # no temporary file left behind


def test_dof_names_resolve_by_index_or_hinge_name() -> None:
    config = load_puppet_config(HARDWARE / "critter.toml")
    model = build_model(load_bundle(_character(config)), mesh=False)
    addresses, _ = dof_addresses(model, ["joint_12_y", "upper_arm_L_y"])
    assert addresses[0] == addresses[1]
    name = mujoco.mj_id2name(
        model, mujoco.mjtObj.mjOBJ_JOINT, int(np.flatnonzero(model.jnt_qposadr == addresses[0])[0])
    )
    assert name == "upper_arm_L_y"
    with pytest.raises(Exception, match="joint_99_x"):
        dof_addresses(model, ["joint_99_x"])


def test_the_shipped_clip_is_within_the_critter_servos_speeds() -> None:
    from kinrig.io.clip import read_clip
    from kinrig.servo.play import fastest_servo

    config = load_puppet_config(HARDWARE / "critter.toml")
    model = build_model(load_bundle(_character(config)), mesh=False)
    clip = read_clip(HARDWARE / "critter_wave.csv", model)
    index, rest = dof_addresses(model, [s.dof for s in config.servos])
    fastest = fastest_servo(clip, config.servos, index, rest)
    assert clip.duration > 1.0 and fastest is not None and 0.2 < fastest.ratio <= 1.0, fastest


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ("bus_watchdog_ms = 3000", "[safety]: bus_watchdog_ms must be 0 (off) … 2540, got 3000"),
        ("stall_share = 1.5", "[safety]: stall_share must be in (0, 1]"),
        ("heat_margin_c = 2.0", "[safety]: heat_margin_c must be above heat_off_margin_c"),
        ("stall_time = 1.0", "[safety]: unknown key 'stall_time'"),
        ("poll_every = 0", "[safety]: poll_every must be ≥ 1"),
    ],
)
def test_bad_safety_table_is_located(tmp_path: Path, line: str, needle: str) -> None:
    text = config_text([_servo()]) + f"\n[safety]\nheat_off_margin_c = 3.0\n{line}\n"
    err = _error(tmp_path, text)
    assert needle in str(err) and err.line == len(text.splitlines())


def test_safety_defaults_and_the_shipped_tables() -> None:
    from kinrig.servo.config import SafetyConfig

    default = parse_puppet_config(config_text([_servo()]), Path("x.toml")).safety
    assert default == SafetyConfig() and default.bus_watchdog_ms == 100
    for path in SHIPPED:  # the shipped configs spell the defaults out
        if "course:" in path.read_text() and find_course_data() is None:
            continue  # its character is a course bundle, not here (test_shipped_config_binds… skips it too)
        assert load_puppet_config(path).safety == SafetyConfig(), path.name
