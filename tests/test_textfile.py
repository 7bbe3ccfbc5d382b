"""Text input as other systems write it: a UTF-8 byte-order mark and CRLF line ends read like plain UTF-8;
bytes that are not UTF-8 are a one-line ``file:line`` error, whichever reader meets them."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from kinrig.core.errors import BundleError, InputError
from kinrig.core.mjcf import build_model
from kinrig.io.bundle import load_bundle
from kinrig.io.clip import read_clip
from kinrig.io.paths import default_bundle, puppet_config
from kinrig.io.textfile import read_text
from kinrig.scene.script import load_script
from kinrig.servo import load_puppet_config

BOM = b"\xef\xbb\xbf"
CRITTER = default_bundle().parent
TEXT_FILES = ("skin.config", "jointHierarchy.txt", "jointRestTransforms.txt", "jointWeights.txt", "jointInfo.txt")


def windows(path: Path) -> None:
    """Rewrite ``path`` as a Windows editor saves it: BOM first, CRLF line ends."""
    data = path.read_bytes()
    path.write_bytes(BOM + data.replace(b"\n", b"\r\n"))


@pytest.fixture()
def critter_copy(tmp_path: Path) -> Path:
    folder = tmp_path / "critter"
    shutil.copytree(CRITTER, folder)
    return folder


def test_bom_and_crlf_bundle_loads_as_the_original(critter_copy: Path) -> None:
    for name in (*TEXT_FILES, "critter.obj"):
        windows(critter_copy / name)
        assert (critter_copy / name).read_bytes().startswith(BOM)
    assert load_bundle(critter_copy / "skin.config") == load_bundle(CRITTER / "skin.config")


@pytest.mark.parametrize("name", TEXT_FILES)
def test_bom_alone_is_accepted_in_each_bundle_file(critter_copy: Path, name: str) -> None:
    path = critter_copy / name
    path.write_bytes(BOM + path.read_bytes())
    assert load_bundle(critter_copy / "skin.config") == load_bundle(CRITTER / "skin.config")


@pytest.mark.parametrize("name", ("jointHierarchy.txt", "jointWeights.txt", "critter.obj"))
def test_non_utf8_byte_is_a_bundle_error_naming_its_line(critter_copy: Path, name: str) -> None:
    path = critter_copy / name
    lines = path.read_bytes().split(b"\n")
    row = min(2, len(lines) - 1)  # the third line, or the last of a one-line file
    lines[row] = lines[row] + b" \xff\xfe"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(BundleError) as caught:
        load_bundle(critter_copy / "skin.config")
    err = caught.value
    assert err.path == path and err.line == row + 1
    assert str(err) == f"{path}:{row + 1}: {err.message}" and "not UTF-8" in err.message and "\n" not in str(err)


def test_read_text_normalises_line_ends_and_keeps_the_rest(tmp_path: Path) -> None:
    path = tmp_path / "mixed.txt"
    path.write_bytes(BOM + "a é\r\nb\rc\n\r\nd ∞".encode())
    assert read_text(path, "test file") == "a é\nb\nc\n\nd ∞"
    path.write_bytes(b"ok\r\nok\r\n\x80")
    with pytest.raises(InputError, match=r"mixed\.txt:3: test file is not UTF-8 text \(byte 0x80\)"):
        read_text(path, "test file")


def test_puppet_config_pose_csv_and_script_accept_bom_and_crlf(tmp_path: Path) -> None:
    config_path = tmp_path / "critter.toml"
    shutil.copy(puppet_config("critter"), config_path)
    text = config_path.read_text()
    config_path.write_text(text.replace('"../data/critter/skin.config"', f'"{default_bundle()}"'))
    original = load_puppet_config(config_path)
    windows(config_path)
    config = load_puppet_config(config_path)
    assert config.servos == original.servos and config.character == original.character

    model = build_model(load_bundle(default_bundle()), mesh=False)
    wave = tmp_path / "wave.csv"
    shutil.copy(puppet_config("critter").parent / "critter_wave.csv", wave)
    plain = read_clip(wave, model)
    windows(wave)
    sequence = read_clip(wave, model)
    assert (sequence.qpos == plain.qpos).all() and (sequence.times == plain.times).all()

    script = tmp_path / "pose.toml"
    shutil.copy(Path(__file__).resolve().parent.parent / "docs" / "readme_pose.toml", script)
    handles = load_bundle(default_bundle()).handles
    before = load_script(script, handles)
    windows(script)
    assert load_script(script, handles) == before


def test_cli_reports_a_non_utf8_targets_file_in_one_line(tmp_path: Path) -> None:
    targets = tmp_path / "targets.txt"
    targets.write_bytes(b"0 0 0\n0 0 \xff\n")
    result = subprocess.run(
        [sys.executable, "-m", "kinrig", "solve", "--targets", str(targets), "-o", str(tmp_path / "out.txt")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr == f"kinrig: error: {targets}:2: targets file is not UTF-8 text (byte 0xff)\n"
    assert not (tmp_path / "out.txt").exists()


def test_bvh_accepts_bom_and_crlf_and_names_a_non_utf8_line(tmp_path: Path) -> None:
    from conftest import ROOT

    from kinrig.io.bvh import read_bvh

    source = ROOT.parent / "shared" / "data" / "motion" / "pybvh_example.bvh"
    if not source.exists():
        pytest.skip("shared motion data not found")
    capture = tmp_path / "capture.bvh"
    shutil.copy(source, capture)
    plain = read_bvh(capture)
    windows(capture)
    again = read_bvh(capture)
    assert again.names == plain.names and (again.values == plain.values).all()
    lines = capture.read_bytes().split(b"\r\n")
    lines[3] += b" \xff"
    capture.write_bytes(b"\r\n".join(lines))
    with pytest.raises(InputError, match="not UTF-8") as info:
        read_bvh(capture)
    assert info.value.line == 4
