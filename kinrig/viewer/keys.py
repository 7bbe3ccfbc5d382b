"""The keys of ``kinrig view``: ones MuJoCo's viewer leaves free (every letter, digit, Space, Tab, Backspace,
arrows, Page Up, Esc and F1–F7 are the viewer's own; so ours are F8–F12, the edit block, Pause and the keypad's
operators). One table, formatted for ``--help`` and the banner printed at start (:func:`keys_help`: each key's
label and its details) and for the on-screen help (:func:`screen_help`: the labels alone).
"""

from __future__ import annotations

import queue
import signal
from types import FrameType

#: GLFW key code → (key name, action).
KEYS: dict[int, tuple[str, str]] = {
    297: ("F8", "skinning"),
    298: ("F9", "ik"),
    299: ("F10", "skeleton"),
    300: ("F11", "mesh"),
    268: ("Home", "reset"),
    301: ("F12", "screenshot"),
    269: ("End", "record"),
    260: ("Insert", "state"),
    261: ("Delete", "vertex"),
    320: ("Keypad 0", "clip"),
    284: ("Pause", "play"),
    333: ("Keypad -", "previous"),
    334: ("Keypad +", "next"),
    331: ("Keypad /", "orient"),
    332: ("Keypad *", "pin"),
    267: ("Page Down", "help"),
}
#: action → (label, details): the label is what the window shows beside the key (short: :func:`screen_help`),
#: the details follow it (after "; ") in ``--help`` and the banner.
KEY_HELP: dict[str, tuple[str, str]] = {
    "skinning": ("switch skinning LBS / DQS", ""),
    "ik": ("switch IK dls / pinv / transpose", ""),
    "skeleton": ("skeleton on / off", ""),
    "mesh": ("mesh solid / wireframe / hidden", ""),
    "reset": ("reset to the rest pose", ""),
    "screenshot": ("save a screenshot (PNG)", ""),
    "record": ("record JPEG frames: start / stop", "15 fps, at most 600, with their clip (clip.csv)"),
    "state": ("write the state file (JSON)", "SIGUSR1 does too"),
    "vertex": ("remove the selected vertex handle", "double-click the mesh adds one"),
    "clip": ("record a clip: start / stop", "the poses shown, CSV, 15 fps"),
    "play": ("clip: pause / resume", "with --clip"),
    "previous": ("clip: previous frame", "with --clip, pauses"),
    "next": ("clip: next frame", "with --clip, pauses"),
    "orient": ("picked handle: orientation on / off", "Ctrl+left-drag turns its target"),
    "pin": ("picked joint: pin / unpin", "IK does not move it"),
    "help": ("hide / show this help", "the key list in the window"),
}
#: The on-screen help is cut in this many blocks of rows, shown side by side (:func:`screen_help`).
HELP_BLOCKS = 2
#: MuJoCo's gestures, as the user makes them.
GESTURES = (
    "double-click a red target (or a bone), then Ctrl+right-drag it (Ctrl+Shift: horizontal plane); "
    "Ctrl+left-drag turns a target with orientation; double-click the mesh: a vertex handle there"
)


def key_rows(details: bool = True) -> list[tuple[str, str]]:
    """(key name, what it does), in table order: the label, followed by its details if ``details``."""
    rows = []
    for name, action in KEYS.values():
        label, more = KEY_HELP[action]
        rows.append((name, f"{label}; {more}" if details and more else label))
    return rows


def keys_help(indent: str = "  ") -> str:
    """The key list, one key a line, with details."""
    rows = key_rows()
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{indent}{name:<{width}} {text}" for name, text in rows)


def screen_help() -> list[tuple[str, str]]:
    """The on-screen help: :data:`HELP_BLOCKS` blocks of consecutive table rows, each (key names, labels), one
    row a line; the blocks' row counts differ by at most one."""
    rows = key_rows(details=False)
    size = -(-len(rows) // HELP_BLOCKS)
    blocks = [rows[start : start + size] for start in range(0, len(rows), size)]
    return [("\n".join(name for name, _ in block), "\n".join(text for _, text in block)) for block in blocks]


def help_key() -> str:
    """The name of the key that hides and shows the on-screen help."""
    return next(name for name, action in KEYS.values() if action == "help")


class Inbox:
    """What MuJoCo's viewer thread (keys) and the signal handlers hand to a viewer's display loop: each key of
    :data:`KEYS` queued as its action, SIGUSR1 as ``"state"``; any other signal asks the loop to stop
    (``interrupted`` when it was Ctrl-C). Both callbacks only queue work: the loop does it."""

    def __init__(self) -> None:
        self.keys: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.stop_requested = False
        self.interrupted = False

    def on_key(self, keycode: int) -> None:
        if keycode in KEYS:
            self.keys.put(KEYS[keycode][1])

    def on_signal(self, signum: int, _frame: FrameType | None) -> None:
        if signum == getattr(signal, "SIGUSR1", None):
            self.keys.put("state")
        else:
            self.stop_requested = True
            self.interrupted = self.interrupted or signum == signal.SIGINT
