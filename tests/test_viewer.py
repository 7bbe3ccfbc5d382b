"""``kinrig view`` used as a person would: under Xvfb, xdotool double-clicks a target and Ctrl+right-drags it.

The tests start their own Xvfb and install nothing; they skip (with the reason) only when Xvfb, xdotool or
ImageMagick's ``import`` are missing (Debian: xvfb xdotool imagemagick, see .ci/run).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import course_config
from xvfb import start_xvfb

TOOLS = ("Xvfb", "xdotool", "import")
WINDOW_TIMEOUT = 60.0


def _missing_tools() -> list[str]:
    return [tool for tool in TOOLS if shutil.which(tool) is None]


@contextlib.contextmanager
def virtual_display(size: str = "1280x900x24") -> Iterator[str]:
    """An Xvfb screen of ``size`` (its display name) for the viewer; skips when the tools are missing."""
    missing = _missing_tools()
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (Debian: xvfb xdotool imagemagick)")
    server, name = start_xvfb(size)
    env = dict(os.environ, DISPLAY=name)
    try:
        for _ in range(100):  # until a client can connect
            if subprocess.run(["xdotool", "getmouselocation"], env=env, capture_output=True).returncode == 0:
                break
            time.sleep(0.1)
        yield name
    finally:
        server.terminate()
        server.wait(timeout=10)


@pytest.fixture(scope="module")
def display() -> Iterator[str]:
    with virtual_display() as name:
        yield name


class App:
    """A running ``kinrig view`` and the xdotool gestures a user would make on its window."""

    def __init__(self, display: str, args: list[str], tmp: Path) -> None:
        self.env = dict(os.environ, DISPLAY=display, KINRIG_CACHE_DIR=str(tmp / "cache"))
        self.env.pop("MUJOCO_GL", None)
        self.state_file = tmp / "state.json"
        self.output = tmp / "out"
        self.output.mkdir(parents=True)
        command = [sys.executable, "-m", "kinrig", "view", *args, "--state-file", str(self.state_file)]
        command += ["--output-dir", str(self.output)]
        self.process = subprocess.Popen(
            command, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.window = self._find_window()

    def xdo(self, *args: object) -> str:
        result = subprocess.run(["xdotool", *map(str, args)], env=self.env, capture_output=True, text=True)
        return result.stdout

    def _find_window(self) -> str:
        deadline = time.monotonic() + WINDOW_TIMEOUT
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                out, err = self.process.communicate()
                pytest.fail(f"kinrig view exited with {self.process.returncode}: {err}")
            found = self.xdo("search", "--pid", self.process.pid).split()
            if found:
                return found[-1]
            time.sleep(0.2)
        pytest.fail("no viewer window appeared")

    def state_when(self, check: Callable[[dict], object], tries: int = 60) -> dict:
        """The state once ``check`` holds for it (asked every 0.2 s, ``tries`` times); the last state if never."""
        for _ in range(tries):
            state = self.state()
            if check(state):
                return state
            time.sleep(0.2)
        return state

    def state(self, via_signal: bool = False, timeout: float = 30.0) -> dict:
        """Ask for the state file (Insert, or SIGUSR1) and read it; retried until the app answers."""
        self.state_file.unlink(missing_ok=True)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if via_signal:
                self.process.send_signal(signal.SIGUSR1)
            else:
                self.xdo("key", "--window", self.window, "Insert")
            for _ in range(20):
                if self.state_file.exists():
                    return json.loads(self.state_file.read_text())
                time.sleep(0.05)
        pytest.fail("the viewer wrote no state file")

    def wait_ready(self) -> dict:
        """The state once the first pose has been shown (the worker solved and skinned the rest targets)."""
        for _ in range(100):
            state = self.state()
            if state["frames_shown"] > 0:
                return state
            time.sleep(0.2)
        pytest.fail("the viewer never showed a pose")

    def screenshot(self, path: Path, until=None, timeout: float = 20.0) -> np.ndarray:
        """The window's pixels (ImageMagick ``import``); with ``until``, retried until they satisfy it
        (under load the viewer can take a while to present its next frame)."""
        from PIL import Image

        deadline = time.monotonic() + timeout
        while True:
            subprocess.run(["import", "-window", self.window, str(path)], env=self.env, check=True)
            pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)
            if until is None or until(pixels) or time.monotonic() > deadline:
                return pixels
            time.sleep(0.3)

    def quit(self) -> tuple[int, str, str]:
        self.xdo("key", "--window", self.window, "ctrl+q")  # MuJoCo's File → Quit
        return self.finish()

    def finish(self, timeout: float = 30.0) -> tuple[int, str, str]:
        try:
            out, err = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            out, err = self.process.communicate()
            pytest.fail(f"kinrig view did not exit: {err}")
        return self.process.returncode, out, err


def project(point: list[float], camera: dict, viewport: list[int]) -> tuple[int, int]:
    """Window pixel of a world point seen by MuJoCo's free camera (mjv_updateCamera's conventions)."""
    az, el = math.radians(camera["azimuth"]), math.radians(camera["elevation"])
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    right = np.cross(forward, up)
    relative = np.asarray(point) - (np.asarray(camera["lookat"]) - camera["distance"] * forward)
    depth = relative @ forward
    half = math.tan(math.radians(camera["fovy"]) / 2.0)
    width, height = viewport
    x = width / 2 * (1 + (relative @ right) / depth / (half * width / height))
    y = height / 2 * (1 - (relative @ up) / depth / half)
    return int(round(x)), int(round(y))


def drag_target(
    app: App,
    start: dict,
    k: int,
    step: tuple[int, int],
    point: list[float] | None = None,
    during: Callable[[int], None] | None = None,
) -> tuple[dict, dict]:
    """Double-click target ``k`` (or ``point``) where the camera draws it, Ctrl+right-drag it by 15 ``step``s
    (pixels), as a hand would, calling ``during(n)`` after move n; (state once selected, state once IK and
    skinning settled)."""
    x, y = project(point or start["targets"][k], start["camera"], start["viewport"])
    app.xdo("mousemove", "--window", app.window, x, y)
    time.sleep(0.3)
    app.xdo("click", "--repeat", 2, "--delay", 80, 1)
    time.sleep(0.5)
    picked = app.state()
    app.xdo("keydown", "ctrl")
    app.xdo("mousedown", 3)
    for n in range(1, 16):
        app.xdo("mousemove", "--window", app.window, x + step[0] * n, y + step[1] * n)
        if during is not None:
            during(n)
        else:
            time.sleep(0.04)
    app.xdo("mouseup", 3)
    app.xdo("keyup", "ctrl")
    time.sleep(0.3)
    for _ in range(50):
        moved = app.state(via_signal=True)
        if moved["frames_shown"] > picked["frames_shown"] and max(moved["errors"]) < 1e-3:
            break
        time.sleep(0.2)
    return picked, moved


def skin_pixels(image: np.ndarray) -> np.ndarray:
    """Mask of the mesh's warm tan pixels (the backdrop is blue-grey, the targets saturated red)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (r - b > 15) & (g - b > 5) & (r - g < 60)


def test_no_display_is_one_line_pointing_to_render() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run(
        [sys.executable, "-m", "kinrig", "view", str(course_config("armadillo"))],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "kinrig render" in lines[0] and "Traceback" not in result.stderr


def test_help_lists_the_keys() -> None:
    result = subprocess.run([sys.executable, "-m", "kinrig", "view", "--help"], capture_output=True, text=True)
    keys = ("F8", "F9", "F10", "F11", "F12", "Home", "End", "Insert", "Page Down", "Ctrl+right-drag", "double-click")
    more = ("Pause", "Keypad 0", "Keypad -", "Keypad +", "Keypad /", "Keypad *", "Ctrl+left-drag", "--clip", "--record")
    for key in keys + more:
        assert key in result.stdout


def test_drag_a_target_and_the_mesh_follows(display: str, tmp_path: Path) -> None:
    config = course_config("armadillo")
    app = App(display, [str(config)], tmp_path)
    start = app.wait_ready()
    assert start["handles"] == [15, 19, 4, 8]
    assert max(start["errors"]) < 1e-6 and start["mesh"]["max_displacement"] < 1e-5
    before = app.screenshot(tmp_path / "before.png", until=lambda p: skin_pixels(p).sum() > 5000)
    assert skin_pixels(before).sum() > 5000, "the mesh is not on screen"

    # double-click the bone from joint 13 to 14 (the upper arm): 13 and its descendants light up
    bone = 0.5 * (np.array(start["joint_positions"][13]) + start["joint_positions"][14])
    app.xdo("mousemove", "--window", app.window, *project(list(bone), start["camera"], start["viewport"]))
    time.sleep(0.3)
    app.xdo("click", "--repeat", 2, "--delay", 80, 1)
    time.sleep(0.5)
    bone_pick = app.state()
    assert bone_pick["selected_joint"] == 13 and bone_pick["highlighted"] == [13, 14, 15]

    # the surface moves with the target: every shot taken during the drag shows a new mesh (a loaded machine
    # may present a frame late, so a shot waits a little for the window to show the drag's newest step)
    shots: list[np.ndarray] = []

    def shoot(n: int) -> None:
        if n % 3 == 0:
            last = shots[-1] if shots else None

            def moved_on(pixels: np.ndarray) -> bool:
                return last is None or bool((skin_pixels(pixels) != last).sum() > 200)

            shots.append(skin_pixels(app.screenshot(tmp_path / f"drag{n}.png", until=moved_on, timeout=5.0)))

    picked, moved = drag_target(app, start, 0, (5, 3), during=shoot)
    assert picked["selected_joint"] == 15 and 15 in picked["highlighted"]
    assert len(shots) == 5
    for earlier, later in zip(shots, shots[1:], strict=False):
        assert (earlier != later).sum() > 200, "the mesh did not change between two shots of the drag"
    target = np.array(moved["targets"][0])
    shift = target - np.array(start["targets"][0])
    assert shift[0] > 0.05 and shift[2] < 0.0, f"the target did not follow the drag right and down: {shift}"
    assert np.linalg.norm(np.array(moved["handle_positions"][0]) - target) < 1e-3, "joint 15 did not follow"
    assert moved["mesh"]["max_displacement"] > 0.05, "the mesh did not change"
    untouched = np.array(moved["targets"][1:]) - np.array(start["targets"][1:])
    assert np.abs(untouched).max() < 1e-9
    after = app.screenshot(tmp_path / "after.png", until=lambda p: (np.abs(p - before).sum(axis=2) > 40).sum() > 2000)
    changed = np.abs(after - before).sum(axis=2) > 40
    assert changed.sum() > 2000, "the window does not show the new pose"
    assert skin_pixels(after).sum() > 5000

    # keys: F8 switches the skinning, F9 the IK method, F12 saves a screenshot
    app.xdo("key", "--window", app.window, "F8")
    app.xdo("key", "--window", app.window, "F9")
    app.xdo("key", "--window", app.window, "F12")
    for _ in range(50):
        keyed = app.state()
        if keyed["skinning"] == "dqs" and keyed["ik_method"] == "pinv" and list(app.output.glob("*.png")):
            break
        time.sleep(0.2)
    assert (keyed["skinning"], keyed["ik_method"]) == ("dqs", "pinv")
    from PIL import Image

    shot = Image.open(next(app.output.glob("*.png")))
    assert shot.size == (800, 600)
    time.sleep(1.5)  # past the screenshot (made on the display loop) by more than the rates' window
    assert app.state()["display_hz"] > 0  # the display loop runs while idle
    # each change seen between two shots of the drag was a new pose handed to the viewer
    assert moved["poses_shown"] - picked["poses_shown"] >= len(shots) - 1

    # End records JPEG frames until End again; Home puts everything back at rest
    app.xdo("key", "--window", app.window, "End")
    time.sleep(1.5)
    app.xdo("key", "--window", app.window, "End")
    app.xdo("key", "--window", app.window, "Home")
    for _ in range(50):
        rest = app.state()
        if rest["recording"] is None and rest["mesh"]["max_displacement"] < 1e-4:
            break
        time.sleep(0.2)
    assert np.allclose(rest["targets"], start["targets"]) and rest["mesh"]["max_displacement"] < 1e-4
    recorded = sorted(next(app.output.glob("kinrig-recording-*")).glob("*.jpg"))
    assert len(recorded) >= 3 and recorded[0].name == "000.jpg"
    assert Image.open(recorded[0]).size == (800, 600)

    code, out, err = app.quit()
    assert code == 0, err
    assert "Traceback" not in err and "picked target of handle joint 15" in out
    assert "picked joint 13 (joint_13); with its descendants [13, 14, 15]" in out


@pytest.mark.parametrize(
    ("bundle", "handles", "stop", "expected"),
    [("dragon", "3,7,9", signal.SIGTERM, 0), ("hand", None, signal.SIGINT, 130)],
)
def test_other_bundles_open_and_exit_cleanly(
    display: str, tmp_path: Path, bundle: str, handles: str | None, stop: int, expected: int
) -> None:
    args = [str(course_config(bundle))] + (["--handles", handles] if handles else [])
    app = App(display, args, tmp_path)
    state = app.wait_ready()
    if handles:
        assert state["handles"] == [3, 7, 9] and len(state["targets"]) == 3
    assert max(state["errors"]) < 1e-6
    shot = app.screenshot(tmp_path / "shot.png", until=lambda p: skin_pixels(p).sum() > 5000)
    assert skin_pixels(shot).sum() > 5000
    app.process.send_signal(stop)
    code, _, err = app.finish()
    assert code == expected and "Traceback" not in err


def test_puppet_mirrors_the_drag_and_drives_the_character(display: str, tmp_path: Path) -> None:
    from kinrig.io.paths import puppet_config
    from kinrig.servo import load_puppet_config
    from kinrig.servo.emulator import EmulatedBus

    course_config("armadillo")  # the puppet's character
    config_path = puppet_config("armadillo_arm")
    config = load_puppet_config(config_path)
    with EmulatedBus.for_config(config) as bus:  # the servos, emulated on a pty
        app = App(display, ["--puppet", str(config_path), "--port", bus.port], tmp_path / "mirror")
        start = app.wait_ready()
        _, moved = drag_target(app, start, 0, (-4, -4))  # joint 15 is the hand of the puppet's arm
        assert np.linalg.norm(np.array(moved["targets"][0]) - start["targets"][0]) > 0.05
        time.sleep(0.5)
        offsets = {s.id: bus.emulator.present(s.id) - s.zero_offset for s in config.servos}
        assert max(abs(v) for v in offsets.values()) > 20, f"the servos did not follow: {offsets}"
        code, out, err = app.quit()
        assert code == 0 and "Traceback" not in err and "puppet:" in out
        assert not any(bus.emulator.torque(s.id) for s in config.servos)  # torque off on exit

    elbow = next(s for s in config.servos if s.dof == "joint_14_x")
    with EmulatedBus.for_config(config) as bus:
        bus.emulator.set_position(elbow.id, elbow.zero_offset + 300)  # someone bends the puppet's elbow
        app = App(display, ["--from-puppet", str(config_path), "--port", bus.port], tmp_path / "reader")
        state = app.wait_ready()
        from kinrig.scene.character import load_character

        rest = load_character(course_config("armadillo"), verbose=False).model.key_qpos[0]
        bent = np.array(state["qpos"]) - rest
        assert np.isclose(np.abs(bent).max(), 300 / abs(elbow.ticks_per_rad), rtol=0.02)
        assert state["mesh"]["max_displacement"] > 0.01
        assert np.allclose(state["targets"], state["handle_positions"], atol=1e-9)  # targets sit on the handles
        app.process.send_signal(signal.SIGTERM)
        code, _, err = app.finish()
        assert code == 0 and "Traceback" not in err


def test_demo_with_a_display_opens_the_viewer_mirrored_to_an_emulated_puppet(display: str, tmp_path: Path) -> None:
    env = dict(os.environ, DISPLAY=display, KINRIG_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("MUJOCO_GL", None)
    process = subprocess.Popen(
        [sys.executable, "-m", "kinrig", "demo", "-o", str(tmp_path / "demo")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + WINDOW_TIMEOUT
        window = ""
        while not window and time.monotonic() < deadline and process.poll() is None:
            found = subprocess.run(
                ["xdotool", "search", "--pid", str(process.pid)], env=env, capture_output=True, text=True
            ).stdout.split()
            window = found[-1] if found else ""
            time.sleep(0.2)
        failed = process.stderr.read() if process.poll() is not None and process.stderr is not None else ""
        assert window, f"no viewer window (exit {process.poll()}): {failed}"
        time.sleep(2.0)  # a few frames with the puppet mirroring
        subprocess.run(["xdotool", "key", "--window", window, "ctrl+q"], env=env, check=True)
        out, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, err
    assert "mirrored to an emulated puppet on /" in out
    assert not (tmp_path / "demo" / "frames").exists()  # the viewer path renders no animation


def test_vertex_handles_from_the_command_line_and_by_double_click(display: str, tmp_path: Path) -> None:
    import mujoco

    from kinrig.scene.character import load_character

    config = course_config("armadillo")
    character = load_character(config, verbose=False)
    hand = character.index.body[15]
    data = mujoco.MjData(character.model)
    mujoco.mj_resetDataKeyframe(character.model, data, 0)
    mujoco.mj_kinematics(character.model, data)
    vertex = int(np.argmin(np.linalg.norm(character.vertices - data.xpos[hand], axis=1)))  # on joint 15's hand
    app = App(display, [str(config), "--handles", f"4,v{vertex}"], tmp_path)
    start = app.wait_ready()
    assert start["handles"] == [4] and start["vertex_handles"][0] == vertex
    target, shown = np.array(start["vertex_targets"][0]), np.array(start["mesh"]["slot_vertices"]["0"])
    assert np.linalg.norm(target - shown) < 1e-5, "the vertex handle's target starts on the skinned surface"

    # drag the orange target: the vertex follows it through its skin weights
    size = character.size()
    _, moved = drag_target(app, start, 0, (-4, -3), point=list(target))
    for _ in range(50):
        if np.linalg.norm(np.array(moved["vertex_targets"][0]) - moved["mesh"]["slot_vertices"]["0"]) < 0.01 * size:
            break
        time.sleep(0.2)
        moved = app.state(via_signal=True)
    dragged = np.array(moved["vertex_targets"][0])
    assert np.linalg.norm(dragged - target) > 0.05 * size, "the target did not follow the drag"
    assert np.linalg.norm(dragged - moved["mesh"]["slot_vertices"]["0"]) < 0.01 * size, "the vertex lags its target"

    # with the skeleton hidden, a double-click on the mesh adds a vertex handle there; Delete removes it
    app.xdo("key", "--window", app.window, "F10")
    belly = np.array(start["joint_positions"][1])
    camera, viewport = start["camera"], start["viewport"]
    app.xdo("mousemove", "--window", app.window, *project(list(belly), camera, viewport))
    time.sleep(0.3)
    app.xdo("click", "--repeat", 2, "--delay", 80, 1)
    for _ in range(50):
        added = app.state()
        if added["vertex_handles"][1] is not None:
            break
        time.sleep(0.2)
    new = added["vertex_handles"][1]
    assert new is not None and new != vertex
    assert np.linalg.norm(np.array(added["vertex_targets"][1]) - added["mesh"]["slot_vertices"]["1"]) < 1e-3 * size
    app.xdo("key", "--window", app.window, "Delete")  # the new handle is selected: Delete removes it
    for _ in range(50):
        removed = app.state()
        if removed["vertex_handles"][1] is None:
            break
        time.sleep(0.2)
    assert removed["vertex_handles"][:2] == [vertex, None]
    code, out, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert f"vertex handle {new} (slot 1)" in out and f"removed vertex handle {new}" in out


def test_rates_are_over_the_last_second_not_since_start() -> None:
    from kinrig.viewer.rates import RateMeter

    meter = RateMeter(span=1.0)
    for k in range(11):  # 10 Hz for a second
        meter.tick(now=100.0 + 0.1 * k)
    assert meter.rate_at(101.0) == pytest.approx(10.0)
    for k in range(1, 51):  # then 50 Hz (a drag) for a second: the window shows 50, not an average
        meter.tick(now=101.0 + 0.02 * k)
    assert meter.rate_at(102.0) == pytest.approx(50.0)
    assert meter.rate_at(103.5) == 0.0  # idle for longer than the window: nothing happens now
    assert meter.count == 61
