"""``kinrig view`` orientation handles and pins, under Xvfb driven by xdotool (as tests/test_viewer.py):
Keypad / gives the picked handle an orientation, MuJoCo's Ctrl+left-drag turns its target and the hand turns
with it; Keypad * pins the picked joint and a drag leaves its angles alone."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from conftest import course_config
from PIL import Image
from test_viewer import App, display, drag_target, project  # noqa: F401  (display: the Xvfb fixture)
from waiting import until


def _angle(a: list[float], b: list[float]) -> float:
    """Angle (degrees) between two unit quaternions."""
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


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
    on = app.state_when(lambda s: s["oriented"] == [15])
    assert on["oriented"] == [15] and on["selected_joint"] == 15
    # the target starts at the hand's orientation: turning orientation on moves nothing
    assert _angle(on["target_quats"][0], on["handle_quats"][0]) < 1e-6
    assert np.allclose(on["qpos"], start["qpos"], atol=1e-6)
    framed = app.screenshot(tmp_path / "framed.png", until=lambda p: _blue_near(p, centre) > 20)
    assert _blue_near(framed, centre) > 20, "the target is not drawn with a frame"
    # F12's image (rendered offscreen from the same view) has the frame too
    app.xdo("key", "--window", app.window, "F12")
    saved = until(lambda: sorted(app.output.glob("*.png")), "the F12 screenshot")[0]
    shot = np.asarray(Image.open(saved).convert("RGB"), dtype=np.int16)
    shot_centre = (centre[0] * shot.shape[1] // framed.shape[1], centre[1] * shot.shape[0] // framed.shape[0])
    assert _blue_near(shot, shot_centre, radius=80) > 20, "the screenshot does not show the target's frame"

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

    turned = app.state_when(followed)
    assert _angle(turned["target_quats"][0], on["target_quats"][0]) > 10.0, "the drag did not turn the target"
    assert _angle(turned["handle_quats"][0], turned["target_quats"][0]) < 1.0, "the hand did not turn with it"
    assert np.allclose(turned["targets"][0], on["targets"][0], atol=1e-9)  # a turn, not a move
    assert max(turned["errors"]) < 1e-3  # the hand stays on its target's position

    app.xdo("key", "--window", app.window, "KP_Divide")  # off again: the target's orientation no longer counts
    off = app.state_when(lambda s: s["oriented"] == [])
    assert off["oriented"] == []
    code, out, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert "orientation on (Ctrl+left-drag turns its target) for handle joint 15" in out


def test_pin_key_freezes_the_picked_joint_during_a_drag(display: str, tmp_path: Path) -> None:  # noqa: F811
    from kinrig.scene.character import load_character

    index = load_character(course_config("armadillo"), verbose=False).index
    app = App(display, [str(course_config("armadillo"))], tmp_path)
    start = app.wait_ready()
    joints = start["joint_positions"]
    before = app.screenshot(tmp_path / "before.png", until=lambda p: p.mean() > 0)
    for joint, child in ((13, 14), (0, 9)):  # the upper arm of the dragged hand, and the root
        _pick(app, list(0.5 * (np.array(joints[joint]) + joints[child])), start)
        picked = app.state_when(lambda s: s["selected_joint"] == joint)  # noqa: B023 (used at once, in the loop)
        assert picked["selected_joint"] == joint
        app.xdo("key", "--window", app.window, "KP_Multiply")
        app.state_when(lambda s: joint in s["pinned"])  # noqa: B023
    pinned = app.state()
    assert pinned["pinned"] == [0, 13]
    x, y = project(joints[13], start["camera"], start["viewport"])

    def bluish(pixels: np.ndarray) -> int:
        """Pixels within 6 of joint 13's centre tinted blue (seen through the translucent tan skin)."""
        r, g, b = (pixels[y - 6 : y + 7, x - 6 : x + 7, c] for c in range(3))
        return int(((b - g > 18) & (b - r > 12) & (r > 115)).sum())

    shot = app.screenshot(tmp_path / "pinned.png", until=lambda p: bluish(p) > 60)
    assert bluish(shot) > 60, "the pinned joint is not drawn blue"
    assert bluish(before) < 10, "joint 13 was blue before it was pinned"

    _, moved = drag_target(app, pinned, 0, (5, 3))  # the hand of joint 15, below the pinned 13
    assert np.linalg.norm(np.array(moved["targets"][0]) - start["targets"][0]) > 0.05
    qpos, rest = np.array(moved["qpos"]), np.array(start["qpos"])
    for joint in (0, 13):
        assert np.abs(qpos[index.qpos[joint]] - rest[index.qpos[joint]]).max() == 0.0, f"pinned {joint} moved"
    assert np.abs(qpos[index.qpos[14]] - rest[index.qpos[14]]).max() > 0.05, "the free elbow did not bend"
    code, out, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert "pinned joint 13 (joint_13)" in out and "pinned joint 0 (joint_0)" in out


def test_session_keeps_orientations_and_pins_when_a_vertex_handle_rebuilds_the_solver() -> None:
    from kinrig.scene.character import load_character
    from kinrig.scene.session import Session

    session = Session(load_character(course_config("armadillo"), verbose=False))
    session.set_oriented(19, True)
    session.set_pinned(0, True)
    assert session.solver.orientation_weights.tolist() == [0.0, 1.0, 0.0, 0.0]
    session.add_vertex(100)  # a new solver with five handles
    assert session.solver.count == 5 and session.solver.pinned == {0}
    assert session.solver.orientation_weights.tolist() == [0.0, 1.0, 0.0, 0.0, 0.0]
    data = session.new_data()
    targets = session.rest_targets() + [0.05, 0.0, 0.0]
    before = data.qpos[session.index.qpos[0]].copy()
    session.step(data, targets)
    assert np.array_equal(data.qpos[session.index.qpos[0]], before)  # the pinned root did not turn
    session.set_oriented(19, False)
    session.set_pinned(0, False)
    assert not session.solver.orientation_weights.any() and session.solver.pinned == frozenset()
