"""``kinrig view`` with clips, under Xvfb driven by xdotool (as tests/test_viewer.py): playing a clip with root
travel (pause, step), recording the poses shown (Keypad 0, End's frames), and the puppet as a motion-capture
device (``--from-puppet --record``) and as the performer of a played clip (``--clip --puppet``) against the servo
emulator."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import mujoco
import numpy as np
from conftest import course_config
from test_bvh import WALK, needs_motion
from test_viewer import App, display  # noqa: F401  (the Xvfb fixture)
from waiting import until

from kinrig.cli import main
from kinrig.io.clip import Clip, clip_from_poses, read_clip, root_body
from kinrig.io.paths import default_bundle
from kinrig.scene.character import Character, load_character
from kinrig.scene.playback import ClipPlayer
from kinrig.scene.stage import upright_turn


def _key(app: App, key: str) -> None:
    app.xdo("key", "--window", app.window, key)


def _walk_clip(path: Path) -> tuple[Character, Clip, np.ndarray]:
    """A 2 s clip on the armadillo at 15 fps: the elbow (joint 14 x) bends 0 → 40° while the root travels
    0.2 sizes along the bundle's x. (character, clip, up)."""
    character = load_character(course_config("armadillo"), verbose=False)
    model = character.model
    up = upright_turn(character.rig.vertices)[0]
    rest = model.key_qpos[0].copy()
    times = np.arange(30) / 15.0
    qpos = np.tile(rest, (30, 1))
    qpos[:, character.index.qpos[14, 0]] += np.radians(np.linspace(0.0, 40.0, 30))
    start = up.T @ model.body_pos[root_body(model)]
    root = start + np.outer(np.linspace(0.0, 0.2 * character.size(), 30), [1.0, 0.0, 0.0])
    clip = clip_from_poses(model, times, qpos, root=root, character=character.source, fps=15.0)
    clip.write(path)
    return character, read_clip(path, model), up


def test_play_a_clip_pause_step_and_record_it(display: str, tmp_path: Path) -> None:  # noqa: F811
    character, clip, up = _walk_clip(tmp_path / "walk.csv")
    app = App(display, [str(course_config("armadillo")), "--clip", str(tmp_path / "walk.csv")], tmp_path / "app")
    start = app.wait_ready()
    assert start["clip"]["frames"] == 30
    playing = app.state_when(lambda s: s["clip"]["frame"] != start["clip"]["frame"])
    assert playing["clip"]["playing"] and playing["clip"]["frame"] != start["clip"]["frame"], "the clip does not play"

    _key(app, "Pause")
    paused = app.state_when(lambda s: not s["clip"]["playing"])
    assert not paused["clip"]["playing"]
    frame = paused["clip"]["frame"]
    for key in ("KP_Add", "KP_Add", "KP_Subtract"):  # on two frames, back one
        _key(app, key)
    expected = (frame + 1) % 30  # paused on frame f or between f and f + 1: on to f + 2, back to f + 1
    stepped = app.state_when(lambda s: s["clip"]["frame"] == expected and np.allclose(s["qpos"], clip.qpos[expected]))
    assert stepped["clip"]["frame"] == expected and not stepped["clip"]["playing"]
    assert np.allclose(stepped["qpos"], clip.qpos[expected], atol=1e-9), "the pose is not the clip's frame"
    assert clip.root is not None
    root = up @ clip.root[expected]  # the root body travels with the clip, turned upright as the character is
    assert np.allclose(stepped["joint_positions"][0], root, atol=1e-9)
    assert np.allclose(stepped["targets"], stepped["handle_positions"], atol=1e-9)  # targets follow the handles

    # Keypad 0 records a clip of the poses shown while the clip plays again
    _key(app, "KP_0")
    app.state_when(lambda s: s["recording_clip"] is not None)
    _key(app, "Pause")
    time.sleep(2.5)
    _key(app, "KP_0")
    recorded = app.state_when(lambda s: s["recording_clip"] is None and list(app.output.glob("kinrig-clip-*.csv")))
    assert recorded["recording_clip"] is None
    written = read_clip(next(app.output.glob("kinrig-clip-*.csv")), character.model)
    assert written.fps == 15 and written.num_frames >= 15 and written.root is not None
    elbow = np.degrees(written.qpos[:, character.index.qpos[14, 0]] - clip.qpos[0, character.index.qpos[14, 0]])
    assert elbow.max() - elbow.min() > 10.0, "the recorded clip does not move"
    assert elbow.min() > -1e-6 and elbow.max() < 40.0 + 1e-6
    assert written.character == str(character.source.resolve())

    # End's JPEG recording writes the clip of its frames beside them
    _key(app, "End")
    app.state_when(lambda s: len(list(app.output.glob("kinrig-recording-*/*.jpg"))) >= 3)  # the first makes a renderer
    _key(app, "End")
    app.state_when(lambda s: s["recording"] is None and list(app.output.glob("kinrig-recording-*/clip.csv")))
    folder = next(app.output.glob("kinrig-recording-*"))
    frames = sorted(folder.glob("*.jpg"))
    beside = read_clip(folder / "clip.csv", character.model)
    assert len(frames) >= 3 and beside.num_frames == len(frames) and beside.fps == 15
    assert np.allclose(beside.times, np.arange(len(frames)) / 15.0, atol=1e-6)
    code, out, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert "clip: " in out and "clip of the frames: " in out


def test_from_puppet_records_the_hand_posed_puppet(display: str, tmp_path: Path) -> None:  # noqa: F811
    from kinrig.io.paths import puppet_config
    from kinrig.servo import load_puppet_config
    from kinrig.servo.emulator import EmulatedBus

    character = load_character(course_config("armadillo"), verbose=False)
    config_path = puppet_config("armadillo_arm")
    config = load_puppet_config(config_path)
    elbow = next(s for s in config.servos if s.dof == "joint_14_x")
    out = tmp_path / "mocap.csv"
    with EmulatedBus.for_config(config) as bus:
        args = ["--from-puppet", str(config_path), "--port", bus.port, "--record", str(out)]
        app = App(display, args, tmp_path / "app")
        app.wait_ready()
        time.sleep(0.5)  # some poses at rest
        bus.emulator.set_position(elbow.id, elbow.zero_offset + 300)  # someone bends the puppet's elbow
        address = character.index.qpos[14, 0]
        rest = character.model.key_qpos[0][address]
        bent = app.state_when(lambda s: abs(s["qpos"][address] - rest) > 0.1)
        assert abs(bent["qpos"][address] - rest) > 0.1
        time.sleep(0.5)
        app.process.send_signal(signal.SIGTERM)
        code, stdout, err = app.finish()
    assert code == 0 and "Traceback" not in err and f"clip: {out}" in stdout
    clip = read_clip(out, character.model)
    angle = clip.qpos[:, address] - rest
    assert clip.fps == 15 and clip.num_frames >= 10
    assert abs(angle[0]) < 1e-7, "the recording starts with the puppet at rest (within the 1e-6° of a written clip)"
    assert np.isclose(abs(angle[-1]), 300 / abs(elbow.ticks_per_rad), rtol=0.02), "it ends bent as the puppet"


def test_a_clip_played_in_the_viewer_is_performed_by_the_puppet(display: str, tmp_path: Path) -> None:  # noqa: F811
    """``kinrig view --clip --puppet``: the servos follow the clip's frames as the viewer shows them, never past
    the clip's own range of angles."""
    from kinrig.io.paths import puppet_config
    from kinrig.servo import load_puppet_config
    from kinrig.servo.emulator import EmulatedBus

    character, clip, _ = _walk_clip(tmp_path / "walk.csv")  # the elbow bends 0 → 40° over 2 s, then loops
    config_path = puppet_config("armadillo_arm")
    config = load_puppet_config(config_path)
    elbow = next(s for s in config.servos if s.dof == "joint_14_x")
    with EmulatedBus.for_config(config) as bus:
        args = [str(course_config("armadillo")), "--clip", str(tmp_path / "walk.csv")]
        app = App(display, [*args, "--puppet", str(config_path), "--port", bus.port], tmp_path / "app")
        app.wait_ready()
        seen: list[float] = []  # the elbow servo's angle from its zero (rest), radians

        def bent_and_back() -> bool:
            seen.append((bus.emulator.present(elbow.id) - elbow.zero_offset) / elbow.ticks_per_rad)
            return max(seen) > np.radians(25.0) and seen[-1] < np.radians(10.0)

        until(bent_and_back, "the elbow servo to bend with the clip and come back as it loops", timeout=30.0)
        others = {s.id: bus.emulator.present(s.id) - s.zero_offset for s in config.servos if s.id != elbow.id}
        code, out, err = app.quit()
        assert not any(bus.emulator.torque(s.id) for s in config.servos)  # torque off on exit
    assert code == 0 and "Traceback" not in err and "puppet:" in out
    ticks = 1.0 / abs(elbow.ticks_per_rad)  # one tick of slack either side of the clip's range
    assert min(seen) > -ticks - 1e-9 and max(seen) < np.radians(40.0) + ticks, "the servo left the clip's range"
    assert max(abs(v) for v in others.values()) <= 1, f"servos the clip does not move moved: {others}"


def test_clip_player_loops_pauses_and_steps(tmp_path: Path) -> None:
    character, clip, up = _walk_clip(tmp_path / "walk.csv")
    now = [100.0]
    player = ClipPlayer(clip, character.model, up, clock=lambda: now[0])
    assert player.playing and player.frame() == 0
    now[0] += 0.5  # 7.5 frames at 15 fps
    assert player.frame() == 7 and np.isclose(player.time(), 0.5)
    now[0] += clip.duration  # one loop on: the same time again
    assert np.isclose(player.time(), 0.5)
    assert not player.toggle() and not player.playing
    now[0] += 10.0  # paused: time stands still
    assert np.isclose(player.time(), 0.5)
    assert player.step(1) == 8 and player.step(-1) == 7 and player.step(-1) == 6  # from between 7 and 8: to 8
    assert player.step(-7) == 29  # back past the start: the last frame
    assert player.step(1) == 0
    assert player.toggle() and np.isclose(player.time(), 0.0)  # resumes where it was
    data = mujoco.MjData(character.model)
    rest_root = character.model.body_pos[root_body(character.model)].copy()
    player.step(12)
    assert clip.root is not None
    assert np.allclose(player.apply(data), clip.root[12]) and np.allclose(data.qpos, clip.qpos[12])
    assert np.allclose(character.model.body_pos[root_body(character.model)], up @ clip.root[12])
    player.place_root(None)
    assert np.allclose(character.model.body_pos[root_body(character.model)], rest_root)


@needs_motion
def test_a_retargeted_walk_plays_on_its_character(display: str, tmp_path: Path) -> None:  # noqa: F811
    out = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), "-o", str(out), "--frames", ":240", "--fps", "30"]) == 0  # onto the critter
    character = load_character(default_bundle(), verbose=False)
    clip = read_clip(out, character.model)
    assert clip.root is not None and clip.character is not None
    up = upright_turn(character.rig.vertices)[0]
    app = App(display, ["--clip", str(out)], tmp_path / "app")  # no character: the clip names its own
    start = app.wait_ready()
    assert clip.character == "critter" and Path(start["source"]).resolve() == default_bundle().resolve()
    _key(app, "Pause")
    paused = app.state_when(lambda s: not s["clip"]["playing"])
    k = (paused["clip"]["frame"] + 20) % clip.num_frames
    for _ in range(20):
        _key(app, "KP_Add")
    stepped = app.state_when(lambda s: s["clip"]["frame"] == k and np.allclose(s["qpos"], clip.qpos[k], atol=1e-9))
    assert stepped["clip"]["frame"] == k
    assert np.allclose(stepped["qpos"], clip.qpos[k], atol=1e-9)
    assert np.allclose(stepped["joint_positions"][0], up @ clip.root[k], atol=1e-9), "the root does not travel"
    assert np.linalg.norm(clip.root[k] - clip.root[0]) > 0.01 * character.size()
    code, _, err = app.quit()
    assert code == 0 and "Traceback" not in err


@needs_motion
def test_the_camera_follows_a_walk_and_keeps_the_users_zoom(display: str, tmp_path: Path) -> None:  # noqa: F811
    """The retargeted walk comes a character size towards the camera: the camera's lookat follows the root
    (the gap between them stays) at the distance the user zoomed to; ``--camera fixed`` leaves it (issue #22)."""
    out = tmp_path / "walk.csv"
    assert main(["retarget", str(WALK), "-o", str(out), "--fps", "30", "--quiet"]) == 0
    size = load_character(default_bundle(), verbose=False).size()

    def play(app: App, seconds: float) -> list[dict]:
        states: list[dict] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            states.append(app.state())
            time.sleep(0.2)
        return states

    def horizontal(state: dict, key: str) -> np.ndarray:
        point = state["camera"]["lookat"] if key == "lookat" else state["joint_positions"][0]
        return np.array(point[:2])

    def span(states: list[dict]) -> float:
        """How far apart the root was, horizontally, in two of ``states``."""
        roots = np.array([horizontal(s, "root") for s in states])
        return float(np.linalg.norm(roots[:, None] - roots[None], axis=2).max())

    app = App(display, ["--clip", str(out)], tmp_path / "track")
    start = app.wait_ready()
    assert start["camera"]["track"]
    app.xdo("mousemove", "--window", app.window, 400, 300)
    app.xdo("click", 5)  # one turn of the wheel: MuJoCo's zoom
    zoomed = app.state_when(lambda s: abs(s["camera"]["distance"] - start["camera"]["distance"]) > 0.01 * size)
    distance = zoomed["camera"]["distance"]
    assert abs(distance - start["camera"]["distance"]) > 0.01 * size, "the wheel did not zoom"
    states = play(app, 6.0)  # longer than the clip (4.4 s): it loops
    code, _, err = app.quit()
    assert code == 0 and "Traceback" not in err
    gap = horizontal(zoomed, "lookat") - horizontal(zoomed, "root")
    assert span(states) > 0.5 * size, f"the root travelled {span(states) / size:.2f} sizes"
    for state in states:
        assert np.linalg.norm(horizontal(state, "lookat") - horizontal(state, "root") - gap) < 0.05 * size
        assert np.isclose(state["camera"]["distance"], distance), "the user's zoom was not kept"
        assert np.isclose(state["camera"]["lookat"][2], start["camera"]["lookat"][2]), "the height moved"

    app = App(display, ["--clip", str(out), "--camera", "fixed"], tmp_path / "fixed")
    start = app.wait_ready()
    states = play(app, 4.0)
    code, _, err = app.quit()
    assert code == 0 and "Traceback" not in err
    assert not start["camera"]["track"]
    assert span(states) > 0.3 * size, f"the root travelled {span(states) / size:.2f} sizes"
    assert all(np.allclose(s["camera"]["lookat"], start["camera"]["lookat"]) for s in states)
