"""The keys of ``kinrig view``: ones MuJoCo's viewer leaves free (every letter, digit, Space, Tab, Backspace,
arrows, Page Up, Esc and F1–F7 are the viewer's own; so ours are F8–F12, the edit block, Pause and the keypad's
operators). One table, formatted once (:func:`keys_help`) for
``--help``, the banner printed at start and the on-screen help.
"""

from __future__ import annotations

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
}
KEY_HELP = {
    "skinning": "switch skinning LBS / DQS",
    "ik": "switch IK method dls / pinv / transpose",
    "skeleton": "show / hide the skeleton",
    "mesh": "mesh: solid / wireframe / hidden",
    "reset": "reset to the rest pose",
    "screenshot": "save a screenshot (PNG)",
    "record": "start / stop recording JPEG frames (15 fps, at most 600) and their clip (clip.csv)",
    "state": "write the state file (JSON)",
    "vertex": "remove the selected vertex handle (double-click the mesh adds one)",
    "clip": "start / stop recording a clip of the poses shown (CSV, 15 fps)",
    "play": "--clip: pause / resume the clip",
    "previous": "--clip: previous frame (pauses)",
    "next": "--clip: next frame (pauses)",
    "orient": "orientation on / off for the picked handle (Ctrl+left-drag turns its target)",
    "pin": "pin / unpin the picked joint (IK does not move it)",
}
#: MuJoCo's gestures, as the user makes them.
GESTURES = (
    "double-click a red target (or a bone), then Ctrl+right-drag it (Ctrl+Shift: horizontal plane); "
    "Ctrl+left-drag turns a target with orientation; double-click the mesh: a vertex handle there"
)


def key_rows() -> list[tuple[str, str]]:
    """(key name, what it does), in table order."""
    return [(name, KEY_HELP[action]) for name, action in KEYS.values()]


def keys_help(indent: str = "  ") -> str:
    """The key list, one key a line."""
    return "\n".join(f"{indent}{name:<8} {text}" for name, text in key_rows())
