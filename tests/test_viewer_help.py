"""The key help ``kinrig view`` shows in its window, read back from the window's pixels (tests/overlay_text.py)
under Xvfb on a 1280x800 screen, where MuJoCo's viewer opens at 853x533: every key beside its own action, none
cut, clear of the status at its tallest; the help key hides and shows it."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import course_config
from overlay_text import FIELD, OverlayReader, text_pixels
from test_viewer import App, project, virtual_display

from kinrig.io.clip import ClipRecorder, clip_from_poses
from kinrig.scene.character import load_character
from kinrig.viewer.app import InteractiveViewer, ViewerOptions
from kinrig.viewer.hud import overlay
from kinrig.viewer.keys import help_key, key_rows

SCREEN = "1280x800x24"
WINDOW = [853, 533]  # two thirds of the screen: where MuJoCo's viewer opens


def test_every_overlay_column_is_drawn_whole_and_beside_the_other() -> None:
    """MuJoCo draws at most mjMAXOVERLAY characters of a column (kinrig.viewer.hud): each column of each HUD text
    stays under it and has as many rows as the column beside it, with everything on (clip, recordings, pins)."""
    config = course_config("armadillo")
    character = load_character(config, verbose=False)
    app = InteractiveViewer(character, ViewerOptions())
    app.recorder.frames_dir, app.recorder.clip = Path("frames"), ClipRecorder(character.model)
    app.editor.pinned = set(range(character.model.nbody))
    for show_help in (True, False):
        app.show_help = show_help
        texts = overlay(app)
        for _, _, left, right in texts:
            assert max(len(left), len(right)) < mujoco.mjMAXOVERLAY
            assert left.count("\n") == right.count("\n")
        assert len(texts) == (3 if show_help else 2)  # the status, the help's two blocks or its reminder
    assert "\npinned" in texts[0][2] and len(texts[0][3].splitlines()[-1]) < 80


def _read(app: App, reader: OverlayReader, path: Path, until: Callable[[list[str]], object]) -> list[str]:
    """The text lines in the window once ``until(lines)`` holds (or the last read, after 30 s)."""
    found: list[list[str]] = []

    def readable(pixels: np.ndarray) -> bool:
        found.append(_lines(reader, pixels))
        return bool(until(found[-1]))

    app.screenshot(path, until=readable, timeout=30.0)
    return found[-1]


def _lines(reader: OverlayReader, pixels: np.ndarray) -> list[str]:
    """The window's text lines, without any read from nothing but stray pixels of a text grey in the scene."""
    return [line for line in reader.lines(text_pixels(pixels)) if line.strip("?| ")]


@pytest.mark.skipif(
    int(mujoco.__version__.split(".")[0]) < 4,
    reason="the pixel reader (overlay_text) is calibrated on MuJoCo 4's overlay; on 3.3.1 it reads the keys "
    "beside their actions but cannot read the empty cells around them",
)
def test_the_window_shows_every_key_beside_its_own_action(tmp_path: Path) -> None:
    reader = OverlayReader()  # the font, drawn offscreen in this process
    config = course_config("armadillo")
    character = load_character(config, verbose=False)
    rest = character.model.key_qpos[0]
    clip = tmp_path / "still.csv"
    clip_from_poses(character.model, [0.0, 1.0], np.tile(rest, (2, 1)), character=config, fps=15.0).write(clip)
    rows = [reader.same_glyphs(f"{name}{FIELD}{label}") for name, label in key_rows(details=False)]
    hint = reader.same_glyphs(f"{help_key()}{FIELD}show the keys")
    status = ["IK", "skinning", "handle error", "loop rates (1 s)", "picked joint", "recording", "recording clip"]
    status += ["clip", "pinned"]
    status = [reader.same_glyphs(title + FIELD) for title in status]

    def shown(lines: list[str], row: str) -> bool:
        return any(f"{FIELD}{row}{FIELD}" in f"{FIELD}{line}{FIELD}" for line in lines)

    with virtual_display(SCREEN) as display:
        # the status at its tallest: a clip playing and recorded (--record), JPEG frames recorded, a pin
        app = App(display, [str(config), "--clip", str(clip), "--record", str(tmp_path / "out.csv")], tmp_path)
        start = app.wait_ready()
        assert start["viewport"] == WINDOW and start["help"]
        x, y = project(start["targets"][0], start["camera"], start["viewport"])
        app.xdo("mousemove", "--window", app.window, x, y)
        time.sleep(0.3)
        app.xdo("click", "--repeat", 2, "--delay", 80, 1)
        app.state_when(lambda s: s["selected_joint"] is not None)
        app.xdo("key", "--window", app.window, "KP_Multiply", "End")
        assert app.state_when(lambda s: s["pinned"] and s["recording"])["pinned"]

        def tallest(lines: list[str]) -> bool:
            return all(any(line.startswith(title) for line in lines) for title in status)

        lines = _read(app, reader, tmp_path / "help.png", until=tallest)
        seen = "\n".join(lines)
        assert "?" not in seen, f"unreadable (overlapping?) text in the window:\n{seen}"
        missing = [row for row in rows if not shown(lines, row)]
        assert not missing, f"not shown as key | action:\n{missing}\nthe window shows:\n{seen}"
        assert all(sum(line.startswith(title) for line in lines) == 1 for title in status), seen
        assert len(lines) == len(status) + 8, seen  # each status row and each row of the two help blocks
        app.xdo("key", "--window", app.window, "End")

        app.xdo("key", "--window", app.window, "Page_Down")  # the help key hides the help: a reminder stays
        hidden = _read(app, reader, tmp_path / "hidden.png", until=lambda lines: shown(lines, hint))
        assert shown(hidden, hint) and not any(shown(hidden, row) for row in rows), "\n".join(hidden)
        assert not app.state()["help"]
        app.xdo("key", "--window", app.window, "Page_Down")
        again = _read(app, reader, tmp_path / "again.png", until=lambda lines: all(shown(lines, r) for r in rows))
        assert all(shown(again, row) for row in rows) and not shown(again, hint), "\n".join(again)
        code, _, err = app.quit()
        assert code == 0, err
