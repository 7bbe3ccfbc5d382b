"""``kinrig view``: MuJoCo's passive viewer with draggable IK targets and a live skinned mesh.

Gestures are MuJoCo's own: double-click a red target (or a bone) to select it, Ctrl+right-drag to move it in
the screen plane (Ctrl+Shift+right-drag: in the horizontal plane), Ctrl+left-drag to turn a target with
orientation. What a pick means, vertex handles, orientation targets and pins: :mod:`~kinrig.viewer.editing`;
recordings and ``--clip`` playback: :mod:`~kinrig.viewer.recording`; the overlay: :mod:`~kinrig.viewer.hud`;
the state file: :mod:`~kinrig.viewer.state`; our keys: :mod:`~kinrig.viewer.keys`. This module is the display
loop and the wiring of those parts.

Threads (:mod:`~kinrig.viewer.threads`): this display loop only copies the worker's newest pose into the
viewer (joint angles into ``data.qpos``, vertices into the display skin, under the lock), syncs, and reads
the targets back; IK and skinning run on the pose worker, the HUD text on the overlay writer.

Rates (sliding one-second windows, :mod:`~kinrig.viewer.rates`): ``display`` counts syncs (each hands the
viewer a new scene), ``pose`` the worker's solved and skinned poses, ``mesh`` the syncs that carried a new
skinned pose — distinct poses that reached the screen.

Servo puppet (:mod:`kinrig.servo`). ``--puppet``: every solved pose is also handed to a
:class:`~kinrig.servo.Mirror` (its own bus thread; latest pose wins). ``--from-puppet``: a
:class:`~kinrig.servo.PuppetReader` is the input instead of the targets: the worker poses the character from
the newest reading (no IK) and skins it, and the targets are drawn where the handles are.

Exit: closing the window, Ctrl-C or SIGTERM end the loop; we stop the threads and close the viewer
(:class:`~kinrig.viewer.passive.Window`: its drawing thread joined, then half a second more for it to let go
of GLX; docs/viewer.md).
"""

from __future__ import annotations

import os
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.scene.character import Character
from kinrig.scene.display import SkeletonStyle, SkinDisplay, copy_camera, default_camera
from kinrig.scene.session import Frame, Session
from kinrig.viewer.editing import Editor, read_pick
from kinrig.viewer.hud import banner, overlay
from kinrig.viewer.keys import Inbox
from kinrig.viewer.passive import PassiveViewer, Window
from kinrig.viewer.rates import RateMeter
from kinrig.viewer.recording import Playback, Recorder, Snapshots
from kinrig.viewer.state import view_state, write_state
from kinrig.viewer.threads import OverlayWriter, PoseWorker

if TYPE_CHECKING:
    from kinrig.servo import Mirror, PuppetReader

MESH_MODES = ("solid", "wireframe", "hidden")
#: The display loop's pause between syncs (it runs at most this often: picks up drags, keys, new poses).
IDLE_PERIOD = 1.0 / 60.0
#: How long the display loop waits, beyond that pause, for the pose of the targets it submitted (seconds).
POSE_WAIT = 0.05


@dataclass
class ViewerOptions:
    puppet: Path | None = None  # mirror poses onto this puppet config's servos
    from_puppet: Path | None = None  # read poses from this puppet config's servos
    port: str | None = None  # serial port of the puppet (default: the config's [bus] port)
    clip: Path | None = None  # play this clip on the character
    camera: str | None = None  # with a clip: "track" | "fixed" (None: track when the clip moves its root)
    record: Path | None = None  # record the poses shown into this clip file, from start to exit
    state_file: Path | None = None
    output_dir: Path = field(default_factory=Path.cwd)
    ik_method: str = "dls"
    skinning: str = "lbs"
    quit_after: float | None = None  # seconds; for scripted runs
    show_ui: bool = False
    handle_signals: bool = True  # SIGTERM / SIGINT / SIGUSR1 (the command's choice; a library caller's too)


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


def view(character: Character, options: ViewerOptions | None = None) -> int:
    """Run the viewer on ``character`` until its window closes; the exit status (0, or 130 on Ctrl-C)."""
    return InteractiveViewer(character, options or ViewerOptions()).run()


class InteractiveViewer(Inbox):
    """The display loop of ``kinrig view`` (module docstring)."""

    def __init__(self, character: Character, options: ViewerOptions) -> None:
        super().__init__()
        self.character = character
        self.options = options
        self.model = character.model
        self.session = Session(character, ik_method=options.ik_method, skinning=options.skinning)
        self.data = self.session.new_data()  # what the viewer shows
        self.skin = SkinDisplay(self.model)
        self.style = SkeletonStyle(self.model, character.index, character.rig.parents)
        self.skeleton = True
        self.mesh_mode = "solid"
        self.show_help = True  # the key help in the window (its own key hides it)
        self.mirror, self.reader = self._servo(options)
        self.playback = self._playback(options)
        player = self.playback.player if self.playback is not None else None
        self.worker = PoseWorker(self.session, self.mirror, self.reader, player)
        self.editor = Editor(character, self.session, self.data, self.skin, self.style, self.worker)
        self.snapshots = Snapshots(
            character, self.style, self.data, self.skin, self.kinematics, self.editor.draw_target_frames
        )
        with_root = player is not None and player.clip.root is not None
        self.recorder = Recorder(character, self.data, self.snapshots, options.output_dir, with_root)
        self.display_rate = RateMeter()
        self.mesh_rate = RateMeter()
        self.frame: Frame | None = None  # the pose shown
        self.shown_serial = 0
        self.frames_shown = 0

    def _servo(self, options: ViewerOptions) -> tuple[Mirror | None, PuppetReader | None]:
        """The puppet's Mirror (``--puppet``) or PuppetReader (``--from-puppet``), bound, not started."""
        if options.puppet is None and options.from_puppet is None:
            return None, None
        if options.puppet is not None and options.from_puppet is not None:
            raise KinrigError("--puppet and --from-puppet exclude each other (one bus owner)")
        from kinrig.servo import Mirror, PuppetReader

        if options.puppet is not None:
            mirror = Mirror(options.puppet, options.port)
            return mirror.bind(self.model), None
        assert options.from_puppet is not None
        reader = PuppetReader(options.from_puppet, options.port)
        return None, reader.bind(self.model)

    def _playback(self, options: ViewerOptions) -> Playback | None:
        if options.clip is None:
            return None
        if options.from_puppet is not None:
            raise KinrigError("--clip and --from-puppet exclude each other (one source of poses)")
        up = self.character.turn
        return Playback(options.clip, self.model, up, self.character.size(), options.camera)

    # --- keys and signals (called on the viewer's thread / signal handler: only queue work) ---
    def _install_signals(self) -> dict[str, Any]:
        handlers: dict[str, Any] = {}
        if not self.options.handle_signals:
            return handlers
        for name in ("SIGTERM", "SIGUSR1", "SIGINT"):
            if name == "SIGINT" and signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
                continue  # ignored (a background job) or taken by someone else: leave it
            if hasattr(signal, name):
                # the loop checks stop_requested between frames: no KeyboardInterrupt inside a viewer call
                handlers[name] = signal.signal(getattr(signal, name), self.on_signal)
        return handlers

    # --- the loop ---
    def run(self) -> int:
        require_display()
        handlers = self._install_signals()
        self.editor.show_vertex_targets()
        window = Window(
            self.model,
            self.data,
            key_callback=self.on_key,
            show_left_ui=self.options.show_ui,
            show_right_ui=self.options.show_ui,
        )
        viewer = window.viewer
        overlay_writer = OverlayWriter(viewer, lambda: overlay(self))
        status = 0
        started = time.monotonic()
        try:
            with viewer.lock():
                copy_camera(self.camera_for(viewer), viewer.cam)
                SkeletonStyle.show_skeleton(viewer.opt, True)
                self.apply_mesh_mode(viewer)
                # user_scn's flags override the viewer's: no shadows (an extra pass per light, and acne on
                # the skin under llvmpipe); the S key turns them back on
                viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            for bus in (self.mirror, self.reader):
                if bus is not None:
                    bus.start()  # raises (ServoError, a KinrigError) when the puppet does not answer
                    print(f"puppet: {bus.driver.port_name}, {len(bus.servos)} servos", flush=True)
            self.worker.start()
            overlay_writer.start()
            print(banner(self.character, self.session), flush=True)
            if self.options.record is not None:
                self.recorder.toggle_clip(self.options.record)
            while viewer.is_running() and not self.stop_requested:
                for thread in (self.worker, overlay_writer):
                    if thread.error is not None:
                        raise thread.error
                self.tick(viewer)
                if self.options.quit_after is not None and time.monotonic() - started > self.options.quit_after:
                    break
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.worker.stop()
            overlay_writer.stop()
            for bus in (self.mirror, self.reader):
                if bus is not None:
                    bus.stop()  # the mirror turns torque off
            self.recorder.stop()
            self.snapshots.close()
            window.close()  # its thread joined: exiting while it draws crashes
            for name, handler in handlers.items():
                signal.signal(getattr(signal, name), handler)
        if self.interrupted:
            print("kinrig: interrupted", file=sys.stderr)
            status = 130
        return status

    def camera_for(self, viewer: PassiveViewer) -> mujoco.MjvCamera:
        viewport = viewer.viewport
        aspect = viewport.width / viewport.height if viewport is not None and viewport.height > 0 else 4.0 / 3.0
        return default_camera(self.model, self.character.vertices, aspect)

    def tick(self, viewer: PassiveViewer) -> None:
        """One pass of the display loop: the newest pose in, sync, the targets out; keys, picks, recording."""
        serial, frame = self.worker.latest()
        fresh = frame is not None and serial != self.shown_serial
        if fresh:
            assert frame is not None
            self.shown_serial = serial
            with viewer.lock():
                self.show(frame)
                if self.playback is not None:
                    self.playback.follow(viewer.cam, frame)
        viewer.sync()  # hands the scene to the viewer; a drag lands here (mjv_applyPerturbPose on the targets)
        self.display_rate.tick()
        if fresh:
            self.mesh_rate.tick()
        with viewer.lock():  # one short hold a tick: the viewer's thread needs the lock to draw
            self.kinematics(self.data)  # the dragged targets' frames, for drawing
            targets = self.session.goal(self.data)
            viewer.user_scn.ngeom = 0
            self.editor.draw_target_frames(viewer.user_scn, self.data)
            self.recorder.add_pose(self.data.qpos, self.shown_root)
            pick = read_pick(viewer.perturb)
            viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(self.wireframe)
        self.worker.submit(targets)
        while not self.keys.empty():
            self.act(self.keys.get(), viewer)
        self.editor.on_pick(pick, viewer, translucent=self.skeleton)
        if self.editor.vertex_slots_changed():
            self.editor.show_vertex_targets(viewer)
        time.sleep(IDLE_PERIOD)
        self.worker.wait_published(self.shown_serial, POSE_WAIT)  # the pose of these targets, for the next sync
        if self.recorder.frame_due():
            self.recorder.record_frame(viewer, self.shown_root, skeleton=self.skeleton, wireframe=self.wireframe)

    def show(self, frame: Frame) -> None:
        """Put ``frame``'s pose and mesh into the viewer's data and model (the caller holds the lock)."""
        self.frame = frame
        self.data.qpos[:] = frame.qpos
        if self.worker.follows:  # the puppet or a clip poses the character: targets sit on the handles
            mocap = self.character.index.mocap
            self.data.mocap_pos[mocap] = frame.targets[: len(mocap)]
        self.kinematics(self.data)
        if self.worker.follows:  # and an oriented target turns with its handle
            self.editor.aim_targets(self.data, self.editor.oriented)
        if frame.positions is not None:
            self.skin.write(frame.positions)
        self.frames_shown += 1

    @property
    def shown_root(self) -> FloatArray | None:
        """The root's translation of the pose shown (a clip with root travel), else None."""
        return self.frame.root if self.frame is not None else None

    def kinematics(self, data: mujoco.MjData) -> None:
        """``mj_kinematics`` of ``data`` with the root body where the pose shown has it (the worker moves the
        shared model's root body for the poses it computes: :class:`~kinrig.scene.playback.ClipPlayer`)."""
        if self.playback is None:
            mujoco.mj_kinematics(self.model, data)
        else:
            self.playback.player.kinematics(data, self.shown_root)

    # --- what the keys do ---
    def act(self, action: str, viewer: PassiveViewer) -> None:
        """Do what the key for ``action`` (:data:`~kinrig.viewer.keys.KEYS`) does."""
        editor, worker = self.editor, self.worker
        if action == "ik":
            worker.request(self.session.next_ik_method)
        elif action == "skinning":
            worker.request(self.session.next_skinning, editor.goal(viewer))
        elif action == "reset":
            editor.reset(viewer)
        elif action == "skeleton":
            self.skeleton = not self.skeleton
            with viewer.lock():
                SkeletonStyle.show_skeleton(viewer.opt, self.skeleton)
                self.apply_mesh_mode(viewer)
        elif action == "mesh":
            self.mesh_mode = MESH_MODES[(MESH_MODES.index(self.mesh_mode) + 1) % len(MESH_MODES)]
            with viewer.lock():
                self.apply_mesh_mode(viewer)
        elif action == "vertex":
            editor.remove_vertex_handle(viewer)
        elif action == "screenshot":
            path = self.options.output_dir / time.strftime("kinrig-%Y%m%d-%H%M%S.png")
            if self.snapshots.save(viewer, path, skeleton=self.skeleton, wireframe=self.wireframe):
                print(f"screenshot: {path}", flush=True)
        elif action == "record":
            self.recorder.toggle_frames()
        elif action == "state":
            path = self.options.state_file or self.options.output_dir / "kinrig-view-state.json"
            write_state(path, view_state(self, viewer))
        elif action == "clip":
            self.recorder.toggle_clip()
        elif action in ("play", "previous", "next"):
            if self.playback is None:
                print("kinrig: no clip is playing (kinrig view --clip CLIP)", flush=True)
            else:
                self.playback.key(action)
        elif action == "orient":
            editor.toggle_orientation(viewer)
        elif action == "pin":
            editor.toggle_pin(viewer)
        elif action == "help":
            self.show_help = not self.show_help  # the overlay writer shows the change

    @property
    def wireframe(self) -> bool:
        return self.mesh_mode == "wireframe"

    def apply_mesh_mode(self, viewer: PassiveViewer) -> None:
        """Skin shown or hidden, translucent with the skeleton (the caller holds the lock)."""
        self.style.set_skin(viewer.opt, visible=self.mesh_mode != "hidden", translucent=self.skeleton)

    def rates(self) -> dict[str, float]:
        """The loop rates now (module docstring), per second."""
        return {
            "display_hz": self.display_rate.rate,
            "pose_hz": self.worker.rate.rate,
            "mesh_hz": self.mesh_rate.rate,
        }
