"""``kinrig view``: MuJoCo's passive viewer with draggable IK targets and a live skinned mesh.

Gestures are MuJoCo's own: double-click a red target (or a bone) to select it, Ctrl+right-drag to move it in
the screen plane (Ctrl+Shift+right-drag: in the horizontal plane). Our keys are ones the viewer leaves free
(:data:`KEYS`; every letter, digit, Space, Tab, Backspace, arrows, Page Up, Esc, F1–F7 are the viewer's).

Threads. ``viewer.update_mesh`` and ``viewer.set_texts`` both wait for the viewer to draw a frame (measured
here: ~0.03–0.2 s each under llvmpipe on a busy machine), so neither the IK nor the reading of drags may wait
for them. Three threads:

    display loop (main):  sync → read the mocap targets (under lock) → worker.submit, keys, picking
    PoseWorker:           wait for new targets → IK (warm start, sub-steps) → publish a Frame (the pose)
    Presenter:            newest pose → skinning → write qpos and mesh (under lock) → update_mesh (outside
                          the lock: inside it deadlocks) → overlay text (a few times a second)

IK runs at the rate the targets change, whatever the display does; skinning runs once per mesh the display
can show (at most one a drawn frame): a mesh skinned in between would never be seen, and on a CPU renderer
(llvmpipe) the cycles it takes come out of the drawing (measured: ``tools/bench.py view``).

Servo puppet (:mod:`kinrig.servo`). ``--puppet``: every solved pose is also handed to a
:class:`~kinrig.servo.Mirror` (its own bus thread; latest pose wins). ``--from-puppet``: a
:class:`~kinrig.servo.PuppetReader` is the input instead of the targets: the worker poses the character from
the newest reading (no IK) and skins it, and the targets are drawn where the handles are.

Exit: closing the window, Ctrl-C or SIGTERM end the loop; we stop the worker, close the viewer and wait half
a second (exiting at once crashed GLX in 2 of 3 runs; docs/notes.md).
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from kinrig.atomic import write_text_atomic
from kinrig.errors import KinrigError
from kinrig.viewer.character import Character
from kinrig.viewer.scene import MeshWriter, SkeletonStyle, copy_camera, default_camera
from kinrig.viewer.session import Frame, Session

#: GLFW key code → (key name, action). Keys MuJoCo's viewer does not use.
KEYS: dict[int, tuple[str, str]] = {
    297: ("F8", "skinning"),
    298: ("F9", "ik"),
    299: ("F10", "skeleton"),
    300: ("F11", "mesh"),
    268: ("Home", "reset"),
    301: ("F12", "screenshot"),
    269: ("End", "record"),
    260: ("Insert", "state"),
}
KEY_HELP = {
    "skinning": "switch skinning LBS / DQS",
    "ik": "switch IK method dls / pinv / transpose",
    "skeleton": "show / hide the skeleton",
    "mesh": "mesh: solid / wireframe / hidden",
    "reset": "reset to the rest pose",
    "screenshot": "save a screenshot (PNG)",
    "record": "start / stop recording JPEG frames (15 fps, at most 600)",
    "state": "write the state file (JSON)",
}
MESH_MODES = ("solid", "wireframe", "hidden")
RECORD_FPS = 15
RECORD_LIMIT = 600
#: Without a new pose the display loop still runs this often (to pick up drags and keys).
IDLE_PERIOD = 1.0 / 60.0
#: An unconverged solve is continued (warm-started) this many times before the worker waits for new targets.
REFINE_ROUNDS = 2


def keys_help() -> str:
    """The key list for ``--help`` and the README."""
    return "\n".join(f"  {name:<7} {KEY_HELP[action]}" for name, action in KEYS.values())


class RateMeter:
    """Events per second over a sliding window of the last ``span`` seconds."""

    def __init__(self, span: float = 1.0) -> None:
        self.span = span
        self.times: list[float] = []

    def tick(self) -> None:
        now = time.perf_counter()
        self.times.append(now)
        while self.times and now - self.times[0] > self.span:
            self.times.pop(0)

    @property
    def rate(self) -> float:
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(self.times[-1] - self.times[0], 1e-9)


class PoseWorker(threading.Thread):
    """Solves and skins on its own thread and data; :meth:`latest` gives the newest :class:`Frame`."""

    #: How often the worker polls a puppet reader for a new pose (``--from-puppet``).
    PUPPET_PERIOD = 1.0 / 50.0

    def __init__(self, session: Session, mirror: Any = None, reader: Any = None) -> None:
        super().__init__(name="kinrig-pose", daemon=True)
        self.session = session
        self.mirror = mirror  # kinrig.servo.Mirror: gets every solved qpos
        self.reader = reader  # kinrig.servo.PuppetReader: replaces the targets as input
        self.data = session.new_data()
        self.rate = RateMeter()
        self._cond = threading.Condition()
        self._targets: np.ndarray | None = None
        self._rounds_left = 0
        self._actions: list[str] = []
        self._stopping = False
        self._latest: Frame | None = None
        self._serial = 0
        self.published = threading.Event()
        self.error: BaseException | None = None

    def submit(self, targets: np.ndarray) -> None:
        with self._cond:
            if self._targets is None or not np.array_equal(targets, self._targets):
                self._targets = targets.copy()
                self._rounds_left = REFINE_ROUNDS
                self._cond.notify()

    def reset(self, targets: np.ndarray) -> None:
        """Back to the rest pose with ``targets`` (the rest targets) at once: IK warm-started anywhere else
        could reach them in another pose (the chains are redundant)."""
        with self._cond:
            self._targets = targets.copy()
            self._actions.append("reset")
            self._rounds_left = max(self._rounds_left, 1)
            self._cond.notify()

    def request(self, action: str) -> None:
        """``"ik"``: the next IK method, applied before the next solve."""
        with self._cond:
            self._actions.append(action)
            self._rounds_left = max(self._rounds_left, 1)
            self._cond.notify()

    def latest(self) -> tuple[int, Frame | None]:
        with self._cond:
            return self._serial, self._latest

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify()
        if self.ident is not None:  # started
            self.join(timeout=5.0)

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # reported by the display loop, which then exits
            self.error = err

    def _loop(self) -> None:
        if self.reader is not None:
            return self._follow_puppet()
        while True:
            with self._cond:
                while not self._stopping and (self._targets is None or self._rounds_left <= 0):
                    self._cond.wait()
                if self._stopping or self._targets is None:
                    return
                targets = self._targets.copy()
                actions, self._actions = self._actions, []
                self._rounds_left -= 1
            for action in actions:
                if action == "ik":
                    self.session.next_ik_method()
                elif action == "reset":
                    self.data = self.session.new_data()
            frame = self.session.step(self.data, targets, skin=False)
            if self.mirror is not None:
                self.mirror.submit(frame.qpos)
            self.rate.tick()
            with self._cond:
                self._latest, self._serial = frame, self._serial + 1
                if frame.converged and not self._actions:
                    self._rounds_left = 0
            self.published.set()

    def _follow_puppet(self) -> None:
        last: np.ndarray | None = None
        while True:
            with self._cond:
                if self._stopping:
                    return
                self._actions.clear()
            self.reader.apply(self.data.qpos)
            if last is None or not np.array_equal(self.data.qpos, last):
                last = self.data.qpos.copy()
                frame = self.session.pose_frame(self.data)
                self.rate.tick()
                with self._cond:
                    self._latest, self._serial = frame, self._serial + 1
                self.published.set()
            with self._cond:
                self._cond.wait(timeout=self.PUPPET_PERIOD)


class Presenter(threading.Thread):
    """Shows the worker's newest pose in the viewer: the blocking viewer calls live here (module docstring)."""

    TEXT_PERIOD = 0.25

    def __init__(self, app: InteractiveViewer, viewer: Any) -> None:
        super().__init__(name="kinrig-present", daemon=True)
        self.app, self.viewer = app, viewer
        self.rate = RateMeter()
        self.stopping = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as err:
            self.error = err

    def _loop(self) -> None:
        app, viewer, worker, session = self.app, self.viewer, self.app.worker, self.app.session
        data = mujoco.MjData(app.model)  # the presenter's own: the worker keeps solving in its data
        shown, shown_skinning, last_text, text = 0, "", 0.0, None
        while not self.stopping.is_set() and viewer.is_running():
            worker.published.wait(timeout=self.TEXT_PERIOD)
            worker.published.clear()
            serial, frame = worker.latest()
            skinning = session.skinning
            if frame is not None and (serial != shown or skinning != shown_skinning):
                shown, shown_skinning = serial, skinning
                data.qpos[:] = frame.qpos
                mujoco.mj_kinematics(app.model, data)
                start = time.perf_counter()
                positions, normals = session.skin(data, skinning)
                frame = dataclasses.replace(
                    frame,
                    positions=positions,
                    normals=normals,
                    skinning=skinning,
                    skin_seconds=time.perf_counter() - start,
                )
                prepared = app.mesh.prepare(positions, normals)  # the arithmetic outside the viewer's lock
                with viewer.lock():
                    app.show(frame, prepared)
                viewer.update_mesh(app.mesh.mesh_id)  # outside the lock; waits for a drawn frame
                self.rate.tick()
            now = time.monotonic()
            if now - last_text >= self.TEXT_PERIOD:
                overlay = app.overlay()
                if overlay != text:
                    viewer.set_texts(overlay)
                    text = overlay
                last_text = now

    def stop(self) -> None:
        self.stopping.set()
        self.app.worker.published.set()
        if self.ident is not None:
            self.join(timeout=5.0)


@dataclass
class ViewerOptions:
    puppet: Path | None = None  # mirror poses onto this puppet config's servos
    from_puppet: Path | None = None  # read poses from this puppet config's servos
    port: str | None = None  # serial port of the puppet (default: the config's [bus] port)
    state_file: Path | None = None
    output_dir: Path = field(default_factory=Path.cwd)
    ik_method: str = "dls"
    skinning: str = "lbs"
    quit_after: float | None = None  # seconds; for scripted runs
    show_ui: bool = False


def require_display() -> None:
    """Raise a one-line KinrigError when no window can be opened (pointing to ``kinrig render``)."""
    hint = "the interactive viewer needs a display; render offscreen instead: kinrig render --demo -o frames/"
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise KinrigError(f"no display (DISPLAY is not set): {hint}")
    import glfw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw reports its error as a warning too
        if not glfw.init():
            raise KinrigError(f"cannot open the display {os.environ.get('DISPLAY', '')!r}: {hint}")


class InteractiveViewer:
    """The display loop of ``kinrig view`` (module docstring)."""

    def __init__(self, character: Character, options: ViewerOptions) -> None:
        self.character = character
        self.options = options
        self.model = character.model
        self.index = character.index
        self.session = Session(character, ik_method=options.ik_method, skinning=options.skinning)
        self.data = self.session.new_data()
        self.mesh = MeshWriter.of_skin(self.model)
        self.rest_vertices = character.vertices
        self.style = SkeletonStyle(self.model, self.index, character.rig.parents)
        self.skeleton = True
        self.mesh_mode = "solid"
        self.style.set_skin(visible=True, translucent=True)
        self.mirror, self.reader = self._servo(options)
        self.worker = PoseWorker(self.session, self.mirror, self.reader)
        self.keys: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.display_rate = RateMeter()
        self.frame: Frame | None = None
        self.selected_body = 0
        self.selected_joint: int | None = None
        self.recording: Path | None = None
        self.recorded = 0
        self.last_record = 0.0
        self.snapshots: Any = None  # offscreen renderer for screenshots and recording, made on first use
        self.stop_requested = False
        self.interrupted = False
        self.frames_shown = 0
        self.presenter: Presenter | None = None

    def _servo(self, options: ViewerOptions) -> tuple[Any, Any]:
        """The puppet's Mirror (``--puppet``) or PuppetReader (``--from-puppet``), bound, not started."""
        if options.puppet is None and options.from_puppet is None:
            return None, None
        if options.puppet is not None and options.from_puppet is not None:
            raise KinrigError("--puppet and --from-puppet exclude each other (one bus owner)")
        from kinrig.servo import Mirror, PuppetReader

        if options.puppet is not None:
            mirror = Mirror(options.puppet, options.port, handle_signals=False)
            return mirror.bind(self.model), None
        assert options.from_puppet is not None
        reader = PuppetReader(options.from_puppet, options.port, handle_signals=False)
        return None, reader.bind(self.model)

    # --- keys and signals (called on the viewer's thread / signal handler: only queue work) ---
    def on_key(self, keycode: int) -> None:
        if keycode in KEYS:
            self.keys.put(KEYS[keycode][1])

    def on_signal(self, signum: int, _frame: Any) -> None:
        if signum == getattr(signal, "SIGUSR1", None):
            self.keys.put("state")
        else:
            self.stop_requested = True
            self.interrupted = self.interrupted or signum == signal.SIGINT

    # --- the loop ---
    def run(self) -> int:
        import mujoco.viewer

        require_display()
        handlers = {}
        for name in ("SIGTERM", "SIGUSR1", "SIGINT"):
            if name == "SIGINT" and signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
                continue  # ignored (a background job) or taken by someone else: leave it
            if hasattr(signal, name):
                # the loop checks stop_requested between frames: no KeyboardInterrupt inside a viewer call
                handlers[name] = signal.signal(getattr(signal, name), self.on_signal)
        viewer = mujoco.viewer.launch_passive(
            self.model,
            self.data,
            key_callback=self.on_key,
            show_left_ui=self.options.show_ui,
            show_right_ui=self.options.show_ui,
        )
        presenter = self.presenter = Presenter(self, viewer)
        status = 0
        started = time.monotonic()
        try:
            with viewer.lock():
                copy_camera(self.camera_for(viewer), viewer.cam)
                SkeletonStyle.show_skeleton(viewer.opt, True)
                # user_scn's flags override the viewer's: no shadows (an extra pass per light, and acne on
                # the skin under llvmpipe); the S key turns them back on
                viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            for bus in (self.mirror, self.reader):
                if bus is not None:
                    bus.start()  # raises (ServoError, a KinrigError) when the puppet does not answer
                    print(f"puppet: {bus.driver.port_name}, {len(bus.servos)} servos", flush=True)
            self.worker.start()
            presenter.start()
            print(self.banner(), flush=True)
            while viewer.is_running() and not self.stop_requested:
                for thread in (self.worker, presenter):
                    if thread.error is not None:
                        raise thread.error
                self.tick(viewer)
                if self.options.quit_after is not None and time.monotonic() - started > self.options.quit_after:
                    break
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.worker.stop()
            presenter.stop()
            for bus in (self.mirror, self.reader):
                if bus is not None:
                    bus.stop()  # the mirror turns torque off
            if self.recording is not None:
                self.toggle_recording()
            if self.snapshots is not None:
                self.snapshots.close()
            viewer.close()
            time.sleep(0.5)  # let the viewer's thread let go of GLX before the process exits
            for name, handler in handlers.items():
                signal.signal(getattr(signal, name), handler)
        if self.interrupted:
            print("kinrig: interrupted", file=sys.stderr)
            status = 130
        return status

    def camera_for(self, viewer: Any) -> mujoco.MjvCamera:
        viewport = viewer.viewport
        aspect = viewport.width / viewport.height if viewport is not None and viewport.height > 0 else 4.0 / 3.0
        return default_camera(self.model, self.rest_vertices, aspect)

    def tick(self, viewer: Any) -> None:
        viewer.sync()  # a drag lands here (mjv_applyPerturbPose on the mocap bodies)
        with viewer.lock():  # one short hold a tick: the viewer's thread needs the lock to draw
            mujoco.mj_kinematics(self.model, self.data)  # the dragged targets' frames, for drawing
            targets = self.data.mocap_pos[self.index.mocap].copy()
            selected = int(viewer.perturb.select)
            scene = viewer.user_scn
            scene.ngeom = 0
            self.style.add_skin(self.data, scene)
            scene.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(self.mesh_mode == "wireframe")
        self.worker.submit(targets)
        while not self.keys.empty():
            self.act(self.keys.get(), viewer)
        if selected != self.selected_body:
            self.select(selected, viewer)
        self.display_rate.tick()
        time.sleep(IDLE_PERIOD)
        if self.recording is not None and time.monotonic() - self.last_record >= 1.0 / RECORD_FPS:
            self.record_frame(viewer)

    # --- actions ---
    def act(self, action: str, viewer: Any) -> None:
        if action == "ik":
            self.worker.request(action)
        elif action == "skinning":
            self.session.next_skinning()  # read by the presenter, which skins again
            self.worker.published.set()
        elif action == "reset":
            rest = self.session.new_data()
            with viewer.lock():
                self.data.mocap_pos[:] = rest.mocap_pos
                viewer.perturb.active = 0
            self.worker.reset(rest.mocap_pos[self.index.mocap])
        elif action == "skeleton":
            self.skeleton = not self.skeleton
            with viewer.lock():
                SkeletonStyle.show_skeleton(viewer.opt, self.skeleton)
                self.apply_mesh_mode()
        elif action == "mesh":
            self.mesh_mode = MESH_MODES[(MESH_MODES.index(self.mesh_mode) + 1) % len(MESH_MODES)]
            with viewer.lock():
                self.apply_mesh_mode()
        elif action == "screenshot":
            path = self.options.output_dir / time.strftime("kinrig-%Y%m%d-%H%M%S.png")
            if self.snapshot(viewer, path):
                print(f"screenshot: {path}", flush=True)
        elif action == "record":
            self.toggle_recording()
        elif action == "state":
            self.write_state(viewer)

    def show(self, frame: Frame, prepared: tuple[np.ndarray, np.ndarray]) -> None:
        """Put ``frame``'s pose and its mesh (``MeshWriter.prepare``d) into the viewer's data and model
        (the caller holds the lock)."""
        self.frame = frame
        self.data.qpos[:] = frame.qpos
        if self.reader is not None:  # the puppet poses the character: targets sit on the handles
            self.data.mocap_pos[self.index.mocap] = frame.targets
        mujoco.mj_kinematics(self.model, self.data)
        self.mesh.store(prepared)
        self.frames_shown += 1

    def apply_mesh_mode(self) -> None:
        self.style.set_skin(visible=self.mesh_mode != "hidden", translucent=self.skeleton)

    def select(self, body: int, viewer: Any) -> None:
        self.selected_body = body
        joint = self.style.joint_of_body(body) if body > 0 else None
        self.selected_joint = joint
        chosen = self.style.descendants(joint) if joint is not None else []
        with viewer.lock():
            self.style.highlight(chosen)
        if joint is not None:
            name = self.character.rig.joint_name(joint)
            what = f"target of handle joint {joint}" if body not in self.index.body else f"joint {joint}"
            print(f"picked {what} ({name}); with its descendants {chosen}", flush=True)

    def snapshot(self, viewer: Any, path: Path) -> bool:
        """Render the current view offscreen (same camera, pose, mesh and style) and save it."""
        from kinrig.viewer.render import FrameRenderer, save_image

        try:
            if self.snapshots is None:
                self.snapshots = FrameRenderer(self.character, skeleton=self.skeleton, style=self.style)
            renderer = self.snapshots
            SkeletonStyle.show_skeleton(renderer.offscreen.option, self.skeleton)
            with viewer.lock():
                copy_camera(viewer.cam, renderer.camera)
                data = mujoco.MjData(self.model)
                data.qpos[:], data.mocap_pos[:] = self.data.qpos, self.data.mocap_pos
                mujoco.mj_kinematics(self.model, data)
                renderer.offscreen.scene.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(self.mesh_mode == "wireframe")
            frame = self.frame
            if frame is not None and frame.positions is not None and frame.normals is not None:
                positions, normals = frame.positions, frame.normals
            else:
                from kinrig.skinning.normals import vertex_normals

                positions = self.rest_vertices
                normals = vertex_normals(positions, self.mesh.faces)
            save_image(renderer.frame(data, [(positions, normals)], [""]), path)
            return True
        except KinrigError as err:
            print(f"kinrig: warning: no screenshot: {err}", file=sys.stderr)
            return False

    def toggle_recording(self) -> None:
        if self.recording is None:
            self.recording = self.options.output_dir / time.strftime("kinrig-recording-%Y%m%d-%H%M%S")
            self.recording.mkdir(parents=True, exist_ok=True)
            self.recorded = 0
            print(f"recording to {self.recording}/ (End stops)", flush=True)
        else:
            print(f"recorded {self.recorded} frames in {self.recording}/", flush=True)
            self.recording = None

    def record_frame(self, viewer: Any) -> None:
        assert self.recording is not None
        self.last_record = time.monotonic()
        if not self.snapshot(viewer, self.recording / f"{self.recorded:03d}.jpg"):
            self.toggle_recording()
            return
        self.recorded += 1
        if self.recorded >= RECORD_LIMIT:
            self.toggle_recording()

    # --- text ---
    def banner(self) -> str:
        handles = ", ".join(str(h) for h in self.character.handles)
        keys = "  ".join(f"{name} {KEY_HELP[action].split(' (')[0]}" for name, action in KEYS.values())
        return (
            f"kinrig view: {self.character.source} — handles {handles}\n"
            "double-click a red target (or a bone), then Ctrl+right-drag it (Ctrl+Shift: horizontal plane)\n"
            f"keys: {keys}"
        )

    def overlay(self) -> list[tuple[Any, Any, str, str]]:
        frame = self.frame
        error = f"{frame.errors.max(initial=0.0):.2e}" if frame is not None else "-"
        worker_rate = self.worker.rate.rate
        ik_ms = f"{1e3 * frame.ik_seconds:.2f} ms" if frame else "-"
        skin_ms = f"{1e3 * frame.skin_seconds:.2f} ms" if frame else "-"
        titles = "IK\nskinning\nhandle error\nloop rate\npicked joint"
        picked = str(self.selected_joint) if self.selected_joint is not None else "-"
        mesh_rate = self.presenter.rate.rate if self.presenter is not None else 0.0
        values = (
            f"{self.session.ik_method} ({ik_ms})\n{self.session.skinning.upper()} ({skin_ms})\n{error}\n"
            f"display {self.display_rate.rate:.0f} Hz, IK+skin {worker_rate:.0f} Hz, mesh {mesh_rate:.0f} Hz\n"
            f"{picked}"
        )
        if self.recording is not None:
            titles += "\nrecording"
            values += f"\n{self.recorded} frames"
        help_text = "double-click a target, Ctrl+right-drag it\n" + "  ".join(
            f"{name}: {action}" for name, action in KEYS.values()
        )
        font = mujoco.mjtFontScale.mjFONTSCALE_150
        return [
            (font, mujoco.mjtGridPos.mjGRID_TOPLEFT, titles, values),
            (font, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, help_text, ""),
        ]

    def state(self, viewer: Any) -> dict[str, Any]:
        """What the app shows now, for tests and scripts (written by Insert or SIGUSR1)."""
        with viewer.lock():
            vertices = self.mesh.world_vertices()
            handle_sites = self.index.site[np.asarray(self.character.handles)]
            cam = viewer.cam
            viewport = viewer.viewport
            state = {
                "source": str(self.character.source),
                "handles": self.character.handles,
                "targets": self.data.mocap_pos[self.index.mocap].tolist(),
                "handle_positions": self.data.site_xpos[handle_sites].tolist(),
                "joint_positions": self.data.xpos[self.index.body].tolist(),
                "qpos": self.data.qpos.tolist(),
                "camera": {
                    "lookat": list(cam.lookat),
                    "distance": float(cam.distance),
                    "azimuth": float(cam.azimuth),
                    "elevation": float(cam.elevation),
                    "fovy": float(self.model.vis.global_.fovy),
                },
                "viewport": [int(viewport.width), int(viewport.height)] if viewport is not None else None,
                "selected_body": int(viewer.perturb.select),
            }
        frame = self.frame
        displacement = np.linalg.norm(vertices - self.rest_vertices, axis=1)
        state.update(
            {
                "ik_method": self.session.ik_method,
                "skinning": self.session.skinning,
                "errors": frame.errors.tolist() if frame else None,
                "selected_joint": self.selected_joint,
                "highlighted": self.style.highlighted,
                "skeleton": self.skeleton,
                "mesh_mode": self.mesh_mode,
                "mesh": {
                    "centroid": vertices.mean(axis=0).tolist(),
                    "max_displacement": float(displacement.max()),
                    "mean_displacement": float(displacement.mean()),
                },
                "display_hz": self.display_rate.rate,
                "pose_hz": self.worker.rate.rate,
                "mesh_hz": self.presenter.rate.rate if self.presenter is not None else 0.0,
                "ik_ms": 1e3 * frame.ik_seconds if frame else None,
                "skin_ms": 1e3 * frame.skin_seconds if frame else None,
                "frames_shown": self.frames_shown,
                "recording": str(self.recording) if self.recording else None,
            }
        )
        return state

    def write_state(self, viewer: Any) -> None:
        path = self.options.state_file or self.options.output_dir / "kinrig-view-state.json"
        write_text_atomic(path, json.dumps(self.state(viewer), indent=1) + "\n")
        print(f"state: {path}", flush=True)
