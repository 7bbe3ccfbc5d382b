"""What the viewer says: the banner it prints at start, and the overlay in its window (the HUD).

The overlay is a few texts for ``viewer.set_texts`` (written by the overlay writer, :mod:`~kinrig.viewer.threads`),
each a left column and a right column of as many rows: the status top left (IK and skinning with their times,
the handle error, the loop rates, the picked joint; then what is recorded, the clip played and the pins, when
there are), and the key help (:func:`~kinrig.viewer.keys.screen_help`: short labels, in two blocks) bottom left
and bottom right; the help key hides the help and leaves a one-row reminder of itself.

Contract: no column reaches ``mjMAXOVERLAY`` characters, and both columns of a text have the same rows. MuJoCo's
``mjr_overlay`` cuts a longer column and sizes each column's box to the rows it drew, so a cut column's rows no
longer sit beside the other's (why, and the window sizes the texts fit: docs/viewer.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco

from kinrig.scene.character import Character
from kinrig.scene.session import Session
from kinrig.viewer.keys import GESTURES, help_key, keys_help, screen_help
from kinrig.viewer.passive import OverlayText

if TYPE_CHECKING:
    from kinrig.viewer.app import InteractiveViewer

#: The status lists at most this many pinned joints (then how many more).
PINS_SHOWN = 8


def banner(character: Character, session: Session) -> str:
    """The lines printed at start: the character, its handles, the gestures and the keys."""
    handles = ", ".join([str(h) for h in character.handles] + [f"v{v}" for v in session.vertices])
    return f"kinrig view: {character.source} — handles {handles}\n{GESTURES}\nkeys:\n{keys_help()}"


def status(app: InteractiveViewer) -> tuple[str, str]:
    """The status text: (titles, values), one row each."""
    frame, session = app.frame, app.session
    error = f"{frame.errors.max(initial=0.0):.2e}" if frame is not None else "-"
    ik_ms = f"{1e3 * frame.ik_seconds:.2f} ms" if frame else "-"
    skin_ms = f"{1e3 * frame.skin_seconds:.2f} ms" if frame else "-"
    picked = str(app.editor.selected_joint) if app.editor.selected_joint is not None else "-"
    rates = app.rates()
    rows = [
        ("IK", f"{session.ik_method} ({ik_ms})"),
        ("skinning", f"{session.skinning.upper()} ({skin_ms})"),
        ("handle error", error),
        (
            "loop rates (1 s)",
            f"display {rates['display_hz']:.0f} Hz, IK+skin {rates['pose_hz']:.0f} Hz, mesh {rates['mesh_hz']:.0f} Hz",
        ),
        ("picked joint", picked),
    ]
    recorder = app.recorder
    if recorder.frames_dir is not None:
        rows.append(("recording", f"{recorder.frames_taken} frames"))
    if recorder.clip is not None:
        rows.append(("recording clip", f"{len(recorder.clip)} poses"))
    if app.playback is not None:
        player = app.playback.player
        state = "playing" if player.playing else "paused"
        rows.append(("clip", f"frame {player.frame()} / {player.clip.num_frames} ({state})"))
    if app.editor.pinned:
        pinned = sorted(app.editor.pinned)
        more = f" and {len(pinned) - PINS_SHOWN} more" if len(pinned) > PINS_SHOWN else ""
        rows.append(("pinned", ", ".join(str(j) for j in pinned[:PINS_SHOWN]) + more))
    return "\n".join(title for title, _ in rows), "\n".join(value for _, value in rows)


def overlay(app: InteractiveViewer) -> list[OverlayText]:
    """The overlay's texts: (font, corner, left column, right column) each (module docstring)."""
    font = mujoco.mjtFontScale.mjFONTSCALE_100
    texts: list[OverlayText] = [(font, mujoco.mjtGridPos.mjGRID_TOPLEFT, *status(app))]
    if not app.show_help:
        return [*texts, (font, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, help_key(), "show the keys")]
    corners = (mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, mujoco.mjtGridPos.mjGRID_BOTTOMRIGHT)
    return texts + [(font, corner, *block) for corner, block in zip(corners, screen_help(), strict=True)]
