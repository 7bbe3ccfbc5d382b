"""The wheel installs anywhere: built from this checkout, installed into a fresh venv outside it, run from a
folder with no checkout and no course data in reach, it carries its character, its MJCF and its puppet configs.

The venv sees the dependencies of the interpreter running the tests (a ``.pth`` file naming its site-packages,
so nothing is downloaded), but kinrig itself only from the wheel: the test checks where it is imported from.
About 30 s: the wheel is built with pip (in an isolated build environment, as ``pip install .`` does).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import mujoco
import pytest
from conftest import ROOT

#: What the wheel must carry beside the code (paths inside the wheel).
PACKAGE_DATA = (
    "kinrig/_data/data/critter/skin.config",
    "kinrig/_data/data/critter/critter.obj",
    "kinrig/_data/data/critter/jointWeights.txt",
    "kinrig/_data/models/critter.xml",
    "kinrig/_data/hardware/critter.toml",
    "kinrig/_data/hardware/armadillo_arm.toml",
    "kinrig/_data/hardware/critter_wave.csv",
)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel, built from a copy of the checkout's sources (no stale build/ of the checkout gets in)."""
    source = tmp_path_factory.mktemp("source") / "kinrig"
    ignore = shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", "tests")
    shutil.copytree(ROOT, source, symlinks=True, ignore=ignore)
    out = tmp_path_factory.mktemp("dist")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(source)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    (built,) = out.glob("kinrig-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel installed; returns its bin/ folder."""
    home = tmp_path_factory.mktemp("venv")
    venv.create(home, with_pip=False)
    python = home / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    ours = {sysconfig.get_paths()[key] for key in ("purelib", "platlib")}
    Path(purelib, "test-dependencies.pth").write_text("".join(f"{path}\n" for path in sorted(ours)))
    result = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return home / "bin"


def clean_env(bin_dir: Path) -> dict[str, str]:
    """The environment minus anything that could lead kinrig to the checkout or the course's data."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "KINRIG_COURSE_DATA", "DISPLAY")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    return env


def kinrig(bin_dir: Path, cwd: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(bin_dir / "kinrig"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=clean_env(bin_dir),
    )


@pytest.fixture()
def elsewhere(tmp_path: Path) -> Path:
    """A working folder with no checkout and no ../shared beside it."""
    folder = tmp_path / "work"
    folder.mkdir()
    assert not (tmp_path / "shared").exists() and not (folder / "pyproject.toml").exists()
    return folder


def test_wheel_carries_the_character_model_and_puppet_configs(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(PACKAGE_DATA) <= names
    assert not any(name.startswith(("data/", "models/", "hardware/", "tests/")) for name in names)


def test_kinrig_comes_from_the_wheel(installed: Path, elsewhere: Path) -> None:
    result = subprocess.run(
        [
            str(installed / "python"),
            "-c",
            "import kinrig, kinrig.io.paths as p; print(kinrig.__file__, p.default_bundle())",
        ],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=clean_env(installed),
        check=True,
    )
    package, bundle = result.stdout.split()
    home = installed.parent
    assert Path(package).is_relative_to(home) and Path(bundle).is_relative_to(home) and Path(bundle).is_file()


def test_convert_and_headless_demo_run_from_the_wheel(installed: Path, elsewhere: Path) -> None:
    result = kinrig(installed, elsewhere, "convert", "-o", "critter.xml")
    assert result.returncode == 0, result.stderr
    model = mujoco.MjModel.from_xml_path(str(elsewhere / "critter.xml"))
    assert model.nmocap == 5 and model.nmesh == 1

    result = kinrig(installed, elsewhere, "demo", "--headless", "--seconds", "1", "--no-progress", "-o", "demo")
    assert result.returncode == 0, result.stderr
    summary = (elsewhere / "demo" / "summary.json").read_text()
    assert '"frames": 15' in summary and "critter" in summary
    assert len(list((elsewhere / "demo" / "frames").glob("*.jpg"))) == 15


def test_puppet_scan_by_name_against_servo_sim_from_the_wheel(installed: Path, elsewhere: Path) -> None:
    sim = subprocess.Popen(
        [str(installed / "kinrig"), "servo-sim", "--config", "critter"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=elsewhere,
        env=clean_env(installed),
    )
    try:
        assert sim.stdout is not None
        port = sim.stdout.readline().strip()
        assert port.startswith("/dev/"), sim.stderr.read() if sim.stderr else port
        result = kinrig(installed, elsewhere, "puppet", "scan", "--port", port, timeout=120)
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"12 servo(s) on {port}")
    assert sum(line.strip().startswith("id ") for line in result.stdout.splitlines()) == 12


def test_course_data_is_asked_for_in_one_line(installed: Path, elsewhere: Path) -> None:
    result = kinrig(installed, elsewhere, "puppet", "armadillo_arm", "--port", "/dev/null")
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert "armadillo_arm.toml" in result.stderr and "KINRIG_COURSE_DATA" in result.stderr
