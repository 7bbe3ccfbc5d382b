"""kinrig's own files are found inside the package; puppet configs by name or path; course data only where set."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import mujoco
import pytest
from conftest import ROOT

from kinrig.core.errors import InputError
from kinrig.io.paths import (
    bundled_puppets,
    character_bundle,
    course_bundle,
    data_root,
    default_bundle,
    default_model,
    find_course_data,
    puppet_config,
)


def test_bundled_files_are_inside_the_package() -> None:
    package = Path(sys.modules["kinrig"].__file__ or "").parent
    assert data_root() == package / "_data"
    assert default_bundle() == package / "_data" / "data" / "critter" / "skin.config" and default_bundle().is_file()
    model = mujoco.MjModel.from_xml_path(str(default_model()))
    assert model.nmocap == 5  # the critter's five IK handles
    assert character_bundle("critter") == default_bundle()


def test_puppet_configs_by_name_and_by_path(tmp_path: Path) -> None:
    assert {"critter", "armadillo_arm"} <= set(bundled_puppets())
    by_name = puppet_config("critter")
    assert by_name == data_root() / "hardware" / "critter.toml" and by_name.read_bytes().startswith(b"# Servo")
    assert puppet_config("critter.toml") == by_name
    mine = tmp_path / "critter"  # a file named like a bundled config: the path wins
    mine.write_text("")
    assert puppet_config(str(mine)) == mine
    with pytest.raises(InputError, match=r"nonesuch: puppet config not found .*armadillo_arm, critter"):
        puppet_config("nonesuch")
    with pytest.raises(InputError, match="puppet config not found"):
        puppet_config(tmp_path / "missing.toml")


def test_course_data_follows_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("KINRIG_COURSE_DATA", str(tmp_path))
    assert find_course_data() == tmp_path
    assert course_bundle("armadillo") == tmp_path / "armadillo" / "skin.config"
    assert character_bundle("hand") == tmp_path / "hand" / "skin.config"


def run_kinrig(args: list[str], cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("KINRIG_COURSE_DATA", "PYTHONPATH")}
    env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run(
        [sys.executable, "-m", "kinrig", *args], capture_output=True, text=True, timeout=300, cwd=cwd, env=env
    )


@pytest.fixture(scope="module")
def installed_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The package copied out of the checkout (symlinks followed), as an installation lays it out."""
    site = tmp_path_factory.mktemp("site")
    shutil.copytree(ROOT / "kinrig", site / "kinrig", ignore=shutil.ignore_patterns("__pycache__"))
    assert not (site / "kinrig" / "_data" / "data").is_symlink()
    return site


def test_a_copy_outside_the_checkout_finds_its_data_and_no_course_data(installed_copy: Path, tmp_path: Path) -> None:
    out = tmp_path / "critter.xml"
    result = run_kinrig(["convert", "-o", str(out), "--no-mesh"], tmp_path, installed_copy)
    assert result.returncode == 0, result.stderr
    assert mujoco.MjModel.from_xml_path(str(out)).nmocap == 5

    result = run_kinrig(["puppet", "armadillo_arm", "--port", "/dev/null"], tmp_path, installed_copy)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    line = result.stderr.strip()
    assert "\n" not in line and "armadillo_arm.toml:" in line and "KINRIG_COURSE_DATA" in line, line


def test_unknown_puppet_name_is_one_line_exit_2(tmp_path: Path) -> None:
    result = run_kinrig(["puppet", "nonesuch", "--port", "/dev/null"], tmp_path, ROOT)
    assert result.returncode == 2
    assert (
        result.stderr.startswith("kinrig: error: nonesuch: puppet config not found") and result.stderr.count("\n") == 1
    )
    result = run_kinrig(["servo-sim", "--config", "nonesuch"], tmp_path, ROOT)
    assert result.returncode == 2 and "nonesuch: puppet config not found" in result.stderr


def test_a_zipped_kinrig_says_its_data_must_be_unzipped(installed_copy: Path, tmp_path: Path) -> None:
    archive = tmp_path / "kinrig.zip"
    with zipfile.ZipFile(archive, "w") as bundle:
        for path in sorted((installed_copy / "kinrig").rglob("*")):
            if path.is_file():
                bundle.write(path, str(path.relative_to(installed_copy)))
    result = run_kinrig(["convert", "-o", str(tmp_path / "x.xml")], tmp_path, archive)
    assert result.returncode == 2 and not (tmp_path / "x.xml").exists()
    assert result.stderr.startswith("kinrig: error: kinrig's data") and "install kinrig unzipped" in result.stderr
    assert result.stderr.count("\n") == 1
