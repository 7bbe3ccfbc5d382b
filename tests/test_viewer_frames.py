"""``kinrig view`` orientation handles and pins, under Xvfb driven by xdotool (as tests/test_viewer.py):
Keypad / gives the picked handle an orientation, MuJoCo's Ctrl+left-drag turns its target and the hand turns
with it; Keypad * pins the picked joint and a drag leaves its angles alone."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from conftest import course_config
from test_viewer import App, display, drag_target, project  # noqa: F401  (display: the Xvfb fixture)


def _angle(a: list[float], b: list[float]) -> float:
    """Angle (degrees) between two unit quaternions."""
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def _until(app: App, check, tries: int = 60) -> dict:
    for _ in range(tries):
        state = app.state()
        if check(state):
            return state
        time.sleep(0.2)
    return state


def _blue_near(pixels: np.ndarray, centre: tuple[int, int], radius: int = 60) -> int:
    """Saturated blue pixels (a frame's z axis; nothing else on screen is that blue) within ``radius``."""
    x, y = centre
    patch = pixels[max(0, y - radius) : y + radius, max(0, x - radius) : x + radius]
    r, g, b = patch[..., 0], patch[..., 1], patch[..., 2]
    return int(((b > 120) & (b - r > 60) & (b - g > 40)).sum())


def _pick(app: App, point: list[float], state: dict) -> None:
    app.xdo("mousemove", "--window", app.window, *project(point, state["camera"], state["viewport"]))
    time.sleep(0.3)
    app.xdo("click", "--repeat", 2, "--delay", 80, 1)
    time.sleep(0.5)


def test_orientation_key_and_rotate_drag_turn_the_hand(display: str, tmp_path: Path) -> None:  # noqa: F811
    app = App(display, [str(course_config("armadillo"))], tmp_path)
    start = app.wait_ready()
    assert start["oriented"] == []
    centre = project(start["targets"][0], start["camera"], start["viewport"])
    assert _blue_near(app.screenshot(tmp_path / "before.png"), centre) < 5
    _pick(app, start["targets"][0], start)  # the target of handle joint 15 (a hand)
    app.xdo("key", "--window", app.window, "KP_Divide")
    on = _until(app, lambda s: s["oriented"] == [15])
    assert on["oriented"] == [15] and on["selected_joint"] == 15
    # the target starts at the hand's orientation: turning orientation on moves nothing
    assert _angle(on["target_quats"][0], on["handle_quats"][0]) < 1e-6
    assert np.allclose(on["qpos"], start["qpos"], atol=1e-6)
    framed = app.screenshot(tmp_path / "framed.png", until=lambda p: _blue_near(p, centre) > 20)
    assert _blue_near(framed, centre) > 20, "the target is not drawn with a frame"

    x, y = project(on["targets"][0], on["camera"], on["viewport"])
    app.xdo("mousemove", "--window", app.window, x, y)
    app.xdo("keydown", "ctrl")
    app.xdo("mousedown", 1)
    for n in range(1, 16):  # MuJoCo's rotate gesture on the selected target
        app.xdo("mousemove", "--window", app.window, x + 4 * n, y + 2 * n)
        time.sleep(0.04)
    app.xdo("mouseup", 1)
    app.xdo("keyup", "ctrl")

    def followed(s: dict) -> bool:
        turned = _angle(s["target_quats"][0], on["target_quats"][0]) > 10.0
        return turned and _angle(s["handle_quats"][0], s["target_quats"][0]) < 1.0

    turned = _until(app, followed)
    assert _angle(turned["target_quats"][0], on["target_quats"][0]) > 10.0, "the drag did not turn the target"
    assert _angle(turned["handle_quats"][0], turned["target_quats"][0]) < 1.0, "the hand did not turn with it"
    assert np.allclose(turned["targets"][0], on["targets"][0], atol=1e-9)  # a turn, not a move
    assert max(turned["errors"]) < 1e-3  # the hand stays on its target's position

    app.xdo("key", "--window", app.window, "KP_Divide")  # off again: the target's orientation no longer counts
    off = _until(app, lambda s: s["oriented"] == [])
    assert off["oriented"] == []
    code, out, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert "orientation on (Ctrl+left-drag turns its target) for handle joint 15" in out
