"""The command line as a user runs it: a real subprocess, exit codes, one-line errors, --help everywhere."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import pytest
from conftest import COURSE_BUNDLES, course_config, synthetic_rig

from kinrig.cli import build_parser
from kinrig.core.naming import RigIndex
from kinrig.io.bundle import write_bundle


def kinrig(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kinrig", *args], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize("name", COURSE_BUNDLES)
def test_convert_writes_a_model_mujoco_loads(name: str, tmp_path: Path) -> None:
    out = tmp_path / "elsewhere" / f"{name}.xml"
    result = kinrig("convert", str(course_config(name)), "-o", str(out))
    assert result.returncode == 0, result.stderr
    model = mujoco.MjModel.from_xml_path(str(out))
    index = RigIndex.from_model(model)
    assert index.names == [f"joint_{i}" for i in range(index.num_joints)]
    assert model.nmocap == len(index.handles) and model.nkey == 1
    assert model.vis.global_.offwidth >= 800 and model.vis.global_.offheight >= 600


def test_broken_bundle_gives_one_line_exit_2_and_no_output(tmp_path: Path) -> None:
    folder = tmp_path / "broken"
    write_bundle(synthetic_rig(), folder)
    (folder / "jointHierarchy.txt").write_text("-1 0 1\n2 1 4\n0 77\n")
    out = tmp_path / "model.xml"
    result = kinrig("convert", str(folder / "skin.config"), "-o", str(out))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0, result.stderr
    assert f"{folder / 'jointHierarchy.txt'}:3: joint 7: parent 77 is out of range" in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists() and list(tmp_path.glob(".model.xml*")) == []


def test_existing_output_survives_a_failed_convert(tmp_path: Path) -> None:
    out = tmp_path / "model.xml"
    out.write_text("previous")
    result = kinrig("convert", str(tmp_path / "nowhere" / "skin.config"), "-o", str(out))
    assert result.returncode == 2 and "skin.config not found" in result.stderr
    assert out.read_text() == "previous"


def subcommands() -> list[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    assert action.choices is not None
    return sorted(action.choices)


@pytest.mark.parametrize("command", subcommands())
def test_every_command_explains_itself(command: str) -> None:
    result = kinrig(command, "--help")
    assert result.returncode == 0, result.stderr
    assert f"usage: kinrig {command}" in result.stdout
    description = result.stdout.split("\n\n")[1]
    assert len(description.split()) >= 8, f"'kinrig {command} --help' needs a real description"


def test_top_level_help_lists_commands() -> None:
    result = kinrig("--help")
    assert result.returncode == 0
    for command in subcommands():
        assert command in result.stdout
