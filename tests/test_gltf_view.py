"""The shared glTF characters in the real viewer (under Xvfb, as tests/test_viewer.py runs it) and the offscreen
renderer (MUJOCO_GL=egl): each opens with the handles found on its own, its skin on screen."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_gltf_import import shared
from test_viewer import App, skin_pixels, virtual_display

from kinrig.io.gltf_import import load_gltf


@pytest.fixture(scope="module")
def display() -> Iterator[str]:
    with virtual_display() as name:
        yield name


@pytest.mark.parametrize("name", ["CesiumMan", "MPFB2Human"])
def test_a_gltf_character_opens_in_the_viewer(display: str, tmp_path: Path, name: str) -> None:
    path = shared(name)
    app = App(display, [str(path)], tmp_path)
    state = app.wait_ready()
    assert state["handles"] == load_gltf(path).handles and len(state["targets"]) == 5
    assert max(state["errors"]) < 1e-6
    shot = app.screenshot(tmp_path / "shot.png", until=lambda p: skin_pixels(p).sum() > 5000)
    assert skin_pixels(shot).sum() > 5000
    app.process.send_signal(signal.SIGTERM)
    code, _, err = app.finish()
    assert code == 0 and "Traceback" not in err


def test_a_gltf_character_renders_its_imported_clip(tmp_path: Path) -> None:
    path = shared("CesiumMan")
    clip, frames = tmp_path / "walk.csv", tmp_path / "frames"
    env = dict(os.environ, MUJOCO_GL="egl")
    for args in (
        ["import-clip", str(path), "-o", str(clip)],
        ["render", "--clip", str(clip), "-o", str(frames)],
    ):
        run = subprocess.run([sys.executable, "-m", "kinrig", *args], env=env, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
    shots = sorted(frames.glob("*.jpg"))
    assert len(shots) == 30  # 1.96 s at 15 fps, of the character the clip names
    first, middle = (np.asarray(Image.open(shots[k]).convert("RGB"), dtype=np.int32) for k in (0, 15))
    assert skin_pixels(first).sum() > 5000 and skin_pixels(middle).sum() > 5000
    assert (skin_pixels(first) != skin_pixels(middle)).sum() > 500  # the legs have moved
