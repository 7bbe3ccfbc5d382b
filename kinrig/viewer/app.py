"""``kinrig view``: MuJoCo's passive viewer with draggable IK targets and a live skinned mesh.

Gestures are MuJoCo's own: double-click a red target (or a bone) to select it, Ctrl+right-drag to move it in
the screen plane (Ctrl+Shift+right-drag: in the horizontal plane). Double-clicking the mesh where no bone or
target lies behind it (:mod:`~kinrig.viewer.picking`) puts a vertex handle on the nearest mesh vertex: an
orange target on the skinned surface, selected at once, which IK moves through the vertex's skin weights;
Delete removes the selected vertex handle (or the newest). Our keys: :mod:`~kinrig.viewer.keys`.

Threads (:mod:`~kinrig.viewer.threads`): this display loop only copies the worker's newest pose into the
viewer (joint angles into ``data.qpos``, vertices into the display skin, under the lock), syncs, and reads
the targets back; IK and skinning run on the pose worker, the HUD text on the overlay writer.

Rates (sliding one-second windows, :mod:`~kinrig.viewer.rates`): ``display`` counts syncs (each hands the
viewer a new scene), ``pose`` the worker's solved and skinned poses, ``mesh`` the syncs that carried a new
skinned pose — distinct poses that reached the screen.

Clips (:mod:`kinrig.io.clip`). Keypad 0 records the poses shown (each display tick) and writes them, resampled to
15 fps, to ``kinrig-clip-<time>.csv`` in the output folder; ``End``'s JPEG recording writes ``clip.csv`` (one pose
per JPEG frame) beside its frames; ``--record OUT.csv`` records from start to exit into OUT.csv (with
``--from-puppet``: the puppet, posed by hand, as a motion-capture device). ``--clip CLIP`` plays a clip
(:mod:`~kinrig.scene.playback`) on the worker as it follows a puppet: no IK, the targets sit on the handles,
a clip's root travel moves the root body, and the free camera's lookat follows it (:mod:`~kinrig.scene.camera`:
``--camera track``, the default when the clip moves its root; ``fixed``): each pose shown moves the lookat by the
change of the track's shift since the last, so the user's turn, zoom and pan stay.

Orientation and pins. A handle with orientation on (Keypad /, or the model's ``kinrig_orient``) takes its
target's ``mocap_quat`` as well as its position; its target starts at the handle's orientation and is drawn with
a small frame; MuJoCo's Ctrl+left-drag turns it (``sync()`` writes the rotation into ``mocap_quat``).
Keypad * pins the picked joint (the solver freezes its DOFs); pinned joints are drawn blue.

Servo puppet (:mod:`kinrig.servo`). ``--puppet``: every solved pose is also handed to a
:class:`~kinrig.servo.Mirror` (its own bus thread; latest pose wins). ``--from-puppet``: a
:class:`~kinrig.servo.PuppetReader` is the input instead of the targets: the worker poses the character from
the newest reading (no IK) and skins it, and the targets are drawn where the handles are.

Exit: closing the window, Ctrl-C or SIGTERM end the loop; we stop the threads, close the viewer and wait half
a second (exiting at once after ``close()`` crashed GLX in 2 of 3 runs here).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from kinrig.core.errors import KinrigError
from kinrig.io.atomic import write_text_atomic
from kinrig.io.clip import ClipRecorder, read_clip
from kinrig.scene.camera import CameraTrack, clip_track
from kinrig.scene.character import Character
from kinrig.scene.display import FRAME_LENGTH, SkeletonStyle, SkinDisplay, copy_camera, default_camera, draw_frames
from kinrig.scene.playback import ClipPlayer
from kinrig.scene.session import Frame, Session
from kinrig.scene.stage import show_vertex_targets, upright_turn
from kinrig.viewer.keys import GESTURES, KEYS, help_key, keys_help, screen_help
from kinrig.viewer.picking import behind_skin, camera_position, local_point, nearest_vertex, vertex_reach
from kinrig.viewer.rates import RateMeter
from kinrig.viewer.threads import OverlayWriter, PoseWorker

MESH_MODES = ("solid", "wireframe", "hidden")
#: The HUD lists at most this many pinned joints (then how many more).
PINS_SHOWN = 8
RECORD_FPS = 15
RECORD_LIMIT = 600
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


class InteractiveViewer:
    """The display loop of ``kinrig view`` (module docstring)."""

    def __init__(self, character: Character, options: ViewerOptions) -> None:
        self.character = character
        self.options = options
        self.model = character.model
        self.index = character.index
        self.session = Session(character, ik_method=options.ik_method, skinning=options.skinning)
        self.data = self.session.new_data()
        self.skin = SkinDisplay(self.model)
        self.rest_vertices = character.vertices
        self.reach = vertex_reach(character.vertices, character.rig.faces)
        self.style = SkeletonStyle(self.model, self.index, character.rig.parents)
        self.skeleton = True
        self.mesh_mode = "solid"
        self.show_help = True  # the key help in the window (its own key hides it)
        self.mirror, self.reader = self._servo(options)
        self.up = upright_turn(character.rig.vertices)[0]
        self.player = self._player(options)
        self.track = self._track(options)
        self.camera_shift = np.zeros(3)  # the track's shift the camera's lookat has now
        self.worker = PoseWorker(self.session, self.mirror, self.reader, self.player)
        #: display-side copies of the session's orientation handles and pins (the worker changes the session's)
        self.oriented: set[int] = set(self.session.oriented)
        self.pinned: set[int] = set()
        self.aim_targets(self.data, self.oriented)
        self.shown_root: Any = None  # root translation of the pose shown (a clip with root travel)
        self.clip_recorder: ClipRecorder | None = None  # Keypad 0 / --record
        self.clip_path: Path | None = None
        self.frames_clip: ClipRecorder | None = None  # the clip of End's JPEG frames
        self.keys: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.display_rate = RateMeter()
        self.mesh_rate = RateMeter()
        self.frame: Frame | None = None
        self.shown_serial = 0
        self.selected_body = 0
        self.selected_joint: int | None = None
        self.last_pick: tuple[int, int, tuple[float, ...]] = (0, -1, ())
        self.recording: Path | None = None
        self.recorded = 0
        self.last_record = 0.0
        self.snapshots: Any = None  # offscreen renderer for screenshots and recording, made on first use
        self.stop_requested = False
        self.interrupted = False
        self.frames_shown = 0
        self.slots_shown: list[int | None] = list(self.session.slots)

    def _servo(self, options: ViewerOptions) -> tuple[Any, Any]:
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

    def _player(self, options: ViewerOptions) -> ClipPlayer | None:
        if options.clip is None:
            return None
        if options.from_puppet is not None:
            raise KinrigError("--clip and --from-puppet exclude each other (one source of poses)")
        return ClipPlayer(read_clip(options.clip, self.model), self.model, self.up)

    def _track(self, options: ViewerOptions) -> CameraTrack | None:
        if self.player is None:
            return None
        reference = self.player.rest_root if self.player.rest_root is not None else np.zeros(3)
        return clip_track(self.player.clip, self.up, reference, self.character.size(), options.camera)

    def _recorder(self) -> ClipRecorder:
        with_root = self.player is not None and self.player.clip.root is not None
        return ClipRecorder(self.model, with_root=with_root)

    def aim_targets(self, data: mujoco.MjData, joints: Any) -> None:
        """Turn the targets of joint handles ``joints`` to their handles' orientations in ``data`` (kinematics
        done), so that turning orientation on moves nothing."""
        handles = list(self.index.handles)
        for joint in joints:
            body = int(self.model.site_bodyid[self.index.site[joint]])
            data.mocap_quat[self.index.mocap[handles.index(joint)]] = data.xquat[body]

    def _mocap_of(self, joint: int) -> int:
        return int(self.index.mocap[list(self.index.handles).index(joint)])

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
        import mujoco.viewer

        require_display()
        handlers = self._install_signals()
        self.show_vertex_targets()
        viewer = mujoco.viewer.launch_passive(
            self.model,
            self.data,
            key_callback=self.on_key,
            show_left_ui=self.options.show_ui,
            show_right_ui=self.options.show_ui,
        )
        overlay = OverlayWriter(viewer, self.overlay)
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
            overlay.start()
            print(self.banner(), flush=True)
            if self.options.record is not None:
                self.toggle_clip(self.options.record)
            while viewer.is_running() and not self.stop_requested:
                for thread in (self.worker, overlay):
                    if thread.error is not None:
                        raise thread.error
                self.tick(viewer)
                if self.options.quit_after is not None and time.monotonic() - started > self.options.quit_after:
                    break
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.worker.stop()
            overlay.stop()
            for bus in (self.mirror, self.reader):
                if bus is not None:
                    bus.stop()  # the mirror turns torque off
            if self.recording is not None:
                self.toggle_recording()
            if self.clip_recorder is not None:
                self.toggle_clip()
            if self.snapshots is not None:
                self.snapshots.close()
            viewer.close()
            deadline = time.monotonic() + 5.0
            while viewer.is_running() and time.monotonic() < deadline:
                time.sleep(0.05)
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
        serial, frame = self.worker.latest()
        fresh = frame is not None and serial != self.shown_serial
        if fresh:
            assert frame is not None
            self.shown_serial = serial
            with viewer.lock():
                self.show(frame)
                self.follow(viewer.cam, frame)
        viewer.sync()  # hands the scene to the viewer; a drag lands here (mjv_applyPerturbPose on the targets)
        self.display_rate.tick()
        if fresh:
            self.mesh_rate.tick()
        with viewer.lock():  # one short hold a tick: the viewer's thread needs the lock to draw
            self.kinematics(self.data)  # the dragged targets' frames, for drawing
            targets = self.session.goal(self.data)
            viewer.user_scn.ngeom = 0
            self.draw_target_frames(viewer.user_scn, self.data)
            if self.clip_recorder is not None:
                self.clip_recorder.append(time.monotonic(), self.data.qpos, self.shown_root)
            perturb = viewer.perturb
            pick = (int(perturb.select), int(perturb.skinselect), tuple(float(x) for x in perturb.localpos))
            viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(self.mesh_mode == "wireframe")
        self.worker.submit(targets)
        while not self.keys.empty():
            self.act(self.keys.get(), viewer)
        if pick != self.last_pick:
            self.last_pick = pick
            self.picked(pick, viewer)
        if self.session.slots != self.slots_shown:
            self.show_vertex_targets(viewer)
        time.sleep(IDLE_PERIOD)
        self.worker.wait_published(self.shown_serial, POSE_WAIT)  # the pose of these targets, for the next sync
        if self.recording is not None and time.monotonic() - self.last_record >= 1.0 / RECORD_FPS:
            self.record_frame(viewer)

    # --- picking ---
    def picked(self, pick: tuple[int, int, tuple[float, ...]], viewer: Any) -> None:
        """A new selection by MuJoCo's double-click: through the skin to what is behind it, else a vertex."""
        body, skin, localpos = pick
        if skin >= 0:
            point = np.array(localpos)  # the world body's frame: world coordinates
            with viewer.lock():
                behind = None
                if self.skeleton:  # translucent: what is inside shows, and can be picked
                    eye = camera_position(viewer.cam)
                    vertex = nearest_vertex(self.skin.world_vertices(), point)
                    behind = behind_skin(self.model, self.data, viewer.opt, eye, point, float(self.reach[vertex]))
                if behind is not None:
                    body = behind.body
                    self._select(viewer, body, local_point(self.data, body, behind.point))
                    self.last_pick = (body, -1, tuple(viewer.perturb.localpos))
            if behind is None:
                self.add_vertex_handle(point, viewer)
                return
        if body != self.selected_body:
            self.select(body, viewer)

    def _select(self, viewer: Any, body: int, localpos: Any) -> None:
        """Select ``body`` as MuJoCo's double-click does (the caller holds the lock)."""
        perturb = viewer.perturb
        perturb.select, perturb.skinselect, perturb.active = body, -1, 0
        perturb.localpos[:] = localpos

    def add_vertex_handle(self, point: Any, viewer: Any) -> None:
        """A vertex handle at the mesh vertex nearest ``point``: its target on the skinned surface, selected."""
        vertices = self.skin.world_vertices()
        vertex = nearest_vertex(vertices, point)
        session = self.session
        if vertex in session.slots:
            body = self._slot_body(session.slots.index(vertex))
        elif None not in session.slots:
            print(f"kinrig: all {len(session.slots)} vertex handles are in use (Delete removes one)", flush=True)
            return
        else:
            slot = session.slots.index(None)
            body = self._slot_body(slot)
            with viewer.lock():
                self.data.mocap_pos[session.slot_mocap[slot]] = vertices[vertex]
            self.worker.request(lambda: self._add(vertex))
            print(f"vertex handle {vertex} (slot {slot})", flush=True)
        with viewer.lock():
            self._select(viewer, body, np.zeros(3))
            self.last_pick = (body, -1, (0.0, 0.0, 0.0))
        self.select(body, viewer)

    def _add(self, vertex: int) -> None:  # on the worker
        if vertex not in self.session.slots and None in self.session.slots:
            self.session.add_vertex(vertex)

    def _remove(self, slot: int) -> None:  # on the worker
        self.session.remove_slot(slot)

    def _slot_body(self, slot: int) -> int:
        return int(np.flatnonzero(self.model.body_mocapid == self.session.slot_mocap[slot])[0])

    def remove_vertex_handle(self, viewer: Any) -> None:
        """Delete: the selected vertex handle, else the newest."""
        session = self.session
        slot = session.slot_of_body(self.selected_body)
        if slot is None or session.slots[slot] is None:
            used = [s for s, v in enumerate(session.slots) if v is not None]
            if not used:
                return
            slot = used[-1]
        vertex = session.slots[slot]
        chosen = slot
        self.worker.request(lambda: self._remove(chosen))
        print(f"removed vertex handle {vertex}", flush=True)
        if session.slot_of_body(self.selected_body) == slot:
            with viewer.lock():
                self._select(viewer, 0, np.zeros(3))
                self.last_pick = (0, -1, (0.0, 0.0, 0.0))
            self.select(0, viewer)

    def show_vertex_targets(self, viewer: Any = None) -> None:
        """Show the used vertex slots' targets, hide the free ones."""
        self.slots_shown = list(self.session.slots)
        with viewer.lock() if viewer is not None else contextlib.nullcontext():
            show_vertex_targets(self.model, [v is not None for v in self.slots_shown])

    # --- actions ---
    def act(self, action: str, viewer: Any) -> None:
        session, worker = self.session, self.worker
        if action == "ik":
            worker.request(session.next_ik_method)
        elif action == "skinning":
            worker.request(session.next_skinning, self._targets(viewer))
        elif action == "reset":
            rest = session.new_data()
            self.aim_targets(rest, self.oriented)
            with viewer.lock():
                self.data.mocap_pos[:] = rest.mocap_pos
                self.data.mocap_quat[:] = rest.mocap_quat
                viewer.perturb.active = 0
            worker.reset(session.goal(rest))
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
            self.remove_vertex_handle(viewer)
        elif action == "screenshot":
            path = self.options.output_dir / time.strftime("kinrig-%Y%m%d-%H%M%S.png")
            if self.snapshot(viewer, path):
                print(f"screenshot: {path}", flush=True)
        elif action == "record":
            self.toggle_recording()
        elif action == "state":
            self.write_state(viewer)
        elif action == "clip":
            self.toggle_clip()
        elif action in ("play", "previous", "next"):
            self.play(action)
        elif action == "orient":
            self.toggle_orientation(viewer)
        elif action == "pin":
            self.toggle_pin(viewer)
        elif action == "help":
            self.show_help = not self.show_help  # the overlay writer shows the change

    def play(self, action: str) -> None:
        """Pause / resume the clip, or step it a frame back or on."""
        player = self.player
        if player is None:
            print("kinrig: no clip is playing (kinrig view --clip CLIP)", flush=True)
            return
        if action == "play":
            print(f"clip {'playing' if player.toggle() else 'paused'} at frame {player.frame()}", flush=True)
        else:
            frame = player.step(-1 if action == "previous" else 1)
            print(f"clip frame {frame} (t = {player.clip.times[frame]:.3f} s)", flush=True)

    def toggle_orientation(self, viewer: Any) -> None:
        """Orientation on / off for the picked joint handle; on, its target starts at the handle's orientation."""
        joint = self.selected_joint
        if joint is None or joint not in self.session.joint_handles:
            print("kinrig: pick a handle first (double-click its target), then Keypad /", flush=True)
            return
        on = joint not in self.oriented
        with viewer.lock():
            if on:
                self.aim_targets(self.data, [joint])
            goal = self.session.goal(self.data)
        (self.oriented.add if on else self.oriented.discard)(joint)
        self.worker.request(lambda: self.session.set_oriented(joint, on), goal)
        state = "on (Ctrl+left-drag turns its target)" if on else "off"
        print(f"orientation {state} for handle joint {joint} ({self.character.rig.joint_name(joint)})", flush=True)

    def toggle_pin(self, viewer: Any) -> None:
        """Pin / unpin the picked joint."""
        joint = self.selected_joint
        if joint is None:
            print("kinrig: pick a joint first (double-click a bone or a target), then Keypad *", flush=True)
            return
        on = joint not in self.pinned
        (self.pinned.add if on else self.pinned.discard)(joint)
        self.worker.request(lambda: self.session.set_pinned(joint, on), self._targets(viewer))
        with viewer.lock():
            self.style.pin(self.pinned)
        print(f"{'pinned' if on else 'unpinned'} joint {joint} ({self.character.rig.joint_name(joint)})", flush=True)

    def _targets(self, viewer: Any) -> Any:
        with viewer.lock():
            return self.session.goal(self.data)

    def show(self, frame: Frame) -> None:
        """Put ``frame``'s pose and mesh into the viewer's data and model (the caller holds the lock)."""
        self.frame = frame
        self.data.qpos[:] = frame.qpos
        self.shown_root = frame.root
        if self.worker.follows:  # the puppet or a clip poses the character: targets sit on the handles
            self.data.mocap_pos[self.index.mocap] = frame.targets[: len(self.index.mocap)]
        self.kinematics(self.data)
        if self.worker.follows:  # and an oriented target turns with its handle
            self.aim_targets(self.data, self.oriented)
        if frame.positions is not None:
            self.skin.write(frame.positions)
        self.frames_shown += 1

    def kinematics(self, data: mujoco.MjData) -> None:
        """``mj_kinematics`` of ``data`` with the root body where the pose shown has it (the worker moves the
        shared model's root body for the poses it computes: :class:`~kinrig.scene.playback.ClipPlayer`)."""
        if self.player is None:
            mujoco.mj_kinematics(self.model, data)
        else:
            self.player.kinematics(data, self.shown_root)

    def follow(self, camera: mujoco.MjvCamera, frame: Frame) -> None:
        """A free camera's lookat moved with the clip's root travel to ``frame``'s time (module docstring; the
        caller holds the lock)."""
        if self.track is None or frame.time is None or camera.type != mujoco.mjtCamera.mjCAMERA_FREE:
            return
        shift = self.track.offset(frame.time)
        camera.lookat[:] += shift - self.camera_shift
        self.camera_shift = shift

    def apply_mesh_mode(self, viewer: Any) -> None:
        """Skin shown or hidden, translucent with the skeleton (the caller holds the lock)."""
        self.style.set_skin(viewer.opt, visible=self.mesh_mode != "hidden", translucent=self.skeleton)

    def select(self, body: int, viewer: Any) -> None:
        self.selected_body = body
        joint = self.style.joint_of_body(body) if body > 0 else None
        slot = self.session.slot_of_body(body) if body > 0 else None
        self.selected_joint = joint
        chosen = self.style.descendants(joint) if joint is not None else []
        with viewer.lock():
            self.style.highlight(chosen)
        if joint is not None:
            name = self.character.rig.joint_name(joint)
            what = f"target of handle joint {joint}" if body not in self.index.body else f"joint {joint}"
            print(f"picked {what} ({name}); with its descendants {chosen}", flush=True)
        elif slot is not None and self.session.slots[slot] is not None:
            print(f"picked the target of vertex handle {self.session.slots[slot]}", flush=True)

    def draw_target_frames(self, scene: mujoco.MjvScene, data: mujoco.MjData) -> None:
        """The frames of the targets with orientation on, as ``data`` has them, added to ``scene``."""
        oriented = [self._mocap_of(j) for j in sorted(self.oriented)]
        length = FRAME_LENGTH * self.character.size()
        draw_frames(scene, data.mocap_pos[oriented], data.mocap_quat[oriented], length)

    def snapshot(self, viewer: Any, path: Path) -> bool:
        """Render the current view offscreen (same camera, pose, mesh and style) and save it."""
        from kinrig.render.offscreen import FrameRenderer, save_image

        try:
            if self.snapshots is None:
                self.snapshots = FrameRenderer(self.character, skeleton=self.skeleton, style=self.style)
            renderer = self.snapshots
            option = renderer.offscreen.option
            SkeletonStyle.show_skeleton(option, self.skeleton)
            with viewer.lock():
                copy_camera(viewer.cam, renderer.camera)
                option.skingroup[:] = viewer.opt.skingroup
                data = mujoco.MjData(self.model)
                data.qpos[:], data.mocap_pos[:], data.mocap_quat[:] = (
                    self.data.qpos,
                    self.data.mocap_pos,
                    self.data.mocap_quat,
                )
                self.kinematics(data)
                renderer.offscreen.scene.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(self.mesh_mode == "wireframe")
                positions = self.skin.world_vertices()
            pixels = renderer.frame(data, [positions], [""], lambda scene: self.draw_target_frames(scene, data))
            save_image(pixels, path)
            return True
        except KinrigError as err:
            print(f"kinrig: warning: no screenshot: {err}", file=sys.stderr)
            return False

    def toggle_recording(self) -> None:
        if self.recording is None:
            self.recording = self.options.output_dir / time.strftime("kinrig-recording-%Y%m%d-%H%M%S")
            self.recording.mkdir(parents=True, exist_ok=True)
            self.recorded = 0
            self.frames_clip = self._recorder()
            print(f"recording to {self.recording}/ (End stops)", flush=True)
        else:
            print(f"recorded {self.recorded} frames in {self.recording}/", flush=True)
            if self.frames_clip is not None and len(self.frames_clip):
                clip = self.frames_clip.clip(character=self.character.source)
                path = self.recording / "clip.csv"
                replace(clip, fps=float(RECORD_FPS)).write(path)
                print(f"clip of the frames: {path}", flush=True)
            self.recording, self.frames_clip = None, None

    def toggle_clip(self, path: Path | None = None) -> None:
        """Start recording a clip of the poses shown (into ``path``, default a new file in the output folder),
        or stop and write it (resampled to 15 fps)."""
        if self.clip_recorder is None:
            self.clip_path = path or self.options.output_dir / time.strftime("kinrig-clip-%Y%m%d-%H%M%S.csv")
            self.clip_recorder = self._recorder()
            print(f"recording a clip to {self.clip_path} (Keypad 0 stops)", flush=True)
            return
        recorder, target = self.clip_recorder, self.clip_path
        self.clip_recorder = None
        assert target is not None
        if len(recorder) == 0:
            print("kinrig: warning: no poses recorded, no clip written", file=sys.stderr)
            return
        clip = recorder.clip(fps=RECORD_FPS, character=self.character.source, metadata=["made by: kinrig view"])
        clip.write(target)
        print(f"clip: {target} ({clip.num_frames} frames, {clip.duration:.2f} s)", flush=True)

    def record_frame(self, viewer: Any) -> None:
        assert self.recording is not None
        self.last_record = time.monotonic()
        if not self.snapshot(viewer, self.recording / f"{self.recorded:03d}.jpg"):
            self.toggle_recording()
            return
        if self.frames_clip is not None:
            with viewer.lock():
                self.frames_clip.append(self.recorded / RECORD_FPS, self.data.qpos, self.shown_root)
        self.recorded += 1
        if self.recorded >= RECORD_LIMIT:
            self.toggle_recording()

    # --- text ---
    def banner(self) -> str:
        handles = ", ".join([str(h) for h in self.character.handles] + [f"v{v}" for v in self.session.vertices])
        return f"kinrig view: {self.character.source} — handles {handles}\n{GESTURES}\nkeys:\n{keys_help()}"

    def rates(self) -> dict[str, float]:
        return {
            "display_hz": self.display_rate.rate,
            "pose_hz": self.worker.rate.rate,
            "mesh_hz": self.mesh_rate.rate,
        }

    def overlay(self) -> list[tuple[Any, Any, str, str]]:
        """The HUD texts for ``viewer.set_texts``: (font, corner, left column, right column) each.

        MuJoCo's ``mjr_overlay`` draws at most ``mjMAXOVERLAY`` characters of a column and sizes each column's
        box to the rows it drew, aligned to the box's corner: a longer column is cut and its rows no longer sit
        beside the other column's (a bottom corner aligns them at the bottom). So every column here stays far
        below that limit, and both columns of a text have the same rows. The status sits top left (5 rows, at
        most 9); the key help (:func:`~kinrig.viewer.keys.screen_help`: short labels, in two blocks of at most 8
        rows) bottom left and bottom right, so that all of it fits, apart, in a window of 682x512 pixels or
        more in MuJoCo's normal font (the viewer opens at two thirds of the screen). The help key hides the
        help and leaves a one-row reminder of itself.
        """
        frame = self.frame
        error = f"{frame.errors.max(initial=0.0):.2e}" if frame is not None else "-"
        ik_ms = f"{1e3 * frame.ik_seconds:.2f} ms" if frame else "-"
        skin_ms = f"{1e3 * frame.skin_seconds:.2f} ms" if frame else "-"
        titles = "IK\nskinning\nhandle error\nloop rates (1 s)\npicked joint"
        picked = str(self.selected_joint) if self.selected_joint is not None else "-"
        rates = self.rates()
        values = (
            f"{self.session.ik_method} ({ik_ms})\n{self.session.skinning.upper()} ({skin_ms})\n{error}\n"
            f"display {rates['display_hz']:.0f} Hz, IK+skin {rates['pose_hz']:.0f} Hz, "
            f"mesh {rates['mesh_hz']:.0f} Hz\n{picked}"
        )
        if self.recording is not None:
            titles += "\nrecording"
            values += f"\n{self.recorded} frames"
        if self.clip_recorder is not None:
            titles += "\nrecording clip"
            values += f"\n{len(self.clip_recorder)} poses"
        if self.player is not None:
            titles += "\nclip"
            state = "playing" if self.player.playing else "paused"
            values += f"\nframe {self.player.frame()} / {self.player.clip.num_frames} ({state})"
        if self.pinned:
            pinned = sorted(self.pinned)
            titles += "\npinned"
            values += "\n" + ", ".join(str(j) for j in pinned[:PINS_SHOWN])
            values += f" and {len(pinned) - PINS_SHOWN} more" if len(pinned) > PINS_SHOWN else ""
        font = mujoco.mjtFontScale.mjFONTSCALE_100
        texts = [(font, mujoco.mjtGridPos.mjGRID_TOPLEFT, titles, values)]
        if not self.show_help:
            return [*texts, (font, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, help_key(), "show the keys")]
        corners = (mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, mujoco.mjtGridPos.mjGRID_BOTTOMRIGHT)
        return texts + [(font, corner, *block) for corner, block in zip(corners, screen_help(), strict=True)]

    def state(self, viewer: Any) -> dict[str, Any]:
        """What the app shows now, for tests and scripts (written by Insert or SIGUSR1)."""
        session = self.session
        with viewer.lock():
            vertices = self.skin.world_vertices()
            cam = viewer.cam
            viewport = viewer.viewport
            vertex_targets = self.data.mocap_pos[session.slot_mocap].tolist()
            handle_sites = self.index.site[np.asarray(self.character.handles, dtype=np.int64)]
            state = {
                "source": str(self.character.source),
                "handles": self.character.handles,
                "vertex_handles": list(session.slots),
                "vertex_targets": vertex_targets,
                "targets": self.data.mocap_pos[self.index.mocap].tolist(),
                "target_quats": self.data.mocap_quat[self.index.mocap].tolist(),
                "handle_quats": self.data.xquat[self.model.site_bodyid[handle_sites]].tolist(),
                "handle_positions": self.data.site_xpos[handle_sites].tolist(),
                "joint_positions": self.data.xpos[self.index.body].tolist(),
                "qpos": self.data.qpos.tolist(),
                "camera": {
                    "lookat": list(cam.lookat),
                    "distance": float(cam.distance),
                    "azimuth": float(cam.azimuth),
                    "elevation": float(cam.elevation),
                    "fovy": float(self.model.vis.global_.fovy),
                    "track": self.track is not None,
                },
                "viewport": [int(viewport.width), int(viewport.height)] if viewport is not None else None,
                "selected_body": int(viewer.perturb.select),
            }
        frame = self.frame
        displacement = np.linalg.norm(vertices - self.rest_vertices, axis=1)
        state.update(
            {
                "ik_method": session.ik_method,
                "skinning": session.skinning,
                "errors": frame.errors.tolist() if frame else None,
                "selected_joint": self.selected_joint,
                "highlighted": self.style.highlighted,
                "skeleton": self.skeleton,
                "mesh_mode": self.mesh_mode,
                "help": self.show_help,
                "mesh": {
                    "centroid": vertices.mean(axis=0).tolist(),
                    "max_displacement": float(displacement.max()),
                    "mean_displacement": float(displacement.mean()),
                    "slot_vertices": {
                        str(s): vertices[v].tolist() for s, v in enumerate(session.slots) if v is not None
                    },
                },
                **self.rates(),
                "ik_ms": 1e3 * frame.ik_seconds if frame else None,
                "skin_ms": 1e3 * frame.skin_seconds if frame else None,
                "frames_shown": self.frames_shown,
                "poses_shown": self.mesh_rate.count,
                "recording": str(self.recording) if self.recording else None,
                "recording_clip": str(self.clip_path) if self.clip_recorder is not None else None,
                "oriented": sorted(self.oriented),
                "pinned": sorted(self.pinned),
                "clip": None
                if self.player is None
                else {
                    "frame": self.player.frame(),
                    "frames": self.player.clip.num_frames,
                    "time": self.player.time(),
                    "playing": self.player.playing,
                },
            }
        )
        return state

    def write_state(self, viewer: Any) -> None:
        path = self.options.state_file or self.options.output_dir / "kinrig-view-state.json"
        write_text_atomic(path, json.dumps(self.state(viewer), indent=1) + "\n")
        print(f"state: {path}", flush=True)
