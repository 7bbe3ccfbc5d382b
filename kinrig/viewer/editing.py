"""Editing the goals in the viewer: what a double-click picks, vertex handles, orientation targets and pins.

Picking. MuJoCo's double-click selects a body (a red target, or a bone: that joint and its descendants are
highlighted). A double-click on the translucent skin looks through it (:mod:`~kinrig.viewer.picking`) to the bone
or target behind; with none there the user picked the surface: a vertex handle goes on the nearest mesh vertex,
an orange target on the skinned surface, selected at once, which IK moves through the vertex's skin weights.
Delete removes the selected vertex handle (or the newest).

Orientation. A handle with orientation on (Keypad /, or the model's ``kinrig_orient``) takes its target's
``mocap_quat`` as well as its position; its target starts at the handle's orientation, so that turning it on
moves nothing, and is drawn with a small frame; MuJoCo's Ctrl+left-drag turns it (``sync()`` writes the rotation
into ``mocap_quat``). Pins: Keypad * pins the picked joint (the solver freezes its DOFs; pinned joints are drawn
blue).

The session belongs to the pose worker (:mod:`~kinrig.viewer.threads`): every change of it is a request the
worker makes between solves. The :class:`Editor` keeps the display's copies of the orientation handles and pins
and writes only the display's data and the viewer's selection, under the viewer's lock.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.scene.character import Character
from kinrig.scene.display import FRAME_LENGTH, SkeletonStyle, SkinDisplay, draw_frames
from kinrig.scene.session import Session
from kinrig.scene.stage import show_vertex_targets
from kinrig.viewer.passive import PassiveViewer
from kinrig.viewer.picking import behind_skin, camera_position, local_point, nearest_vertex, vertex_reach
from kinrig.viewer.threads import PoseWorker

#: MuJoCo's selection: (``perturb.select``, ``perturb.skinselect``, ``perturb.localpos``).
Pick = tuple[int, int, tuple[float, ...]]


def read_pick(perturb: mujoco.MjvPerturb) -> Pick:
    """The viewer's selection now (the caller holds the lock)."""
    return int(perturb.select), int(perturb.skinselect), tuple(float(x) for x in perturb.localpos)


class Editor:
    """The picked joint, the vertex handles, orientation targets and pins of the display loop (module docstring).

    ``data`` is the display's ``MjData`` (the one the viewer shows); ``worker`` makes the session's changes."""

    def __init__(
        self,
        character: Character,
        session: Session,
        data: mujoco.MjData,
        skin: SkinDisplay,
        style: SkeletonStyle,
        worker: PoseWorker,
    ) -> None:
        self.character, self.session, self.data = character, session, data
        self.skin, self.style, self.worker = skin, style, worker
        self.model, self.index = character.model, character.index
        self.reach = vertex_reach(character.vertices, character.rig.faces)
        #: the display's copies of the session's orientation handles and pins (the worker changes the session's)
        self.oriented: set[int] = set(session.oriented)
        self.pinned: set[int] = set()
        self.selected_body = 0
        self.selected_joint: int | None = None
        self.last_pick: Pick = (0, -1, ())
        self.slots_shown: list[int | None] = list(session.slots)
        self.aim_targets(data, self.oriented)

    # --- targets ---
    def aim_targets(self, data: mujoco.MjData, joints: Iterable[int]) -> None:
        """Turn the targets of joint handles ``joints`` to their handles' orientations in ``data`` (kinematics
        done), so that turning orientation on moves nothing."""
        for joint in joints:
            body = int(self.model.site_bodyid[self.index.site[joint]])
            data.mocap_quat[self.mocap_of(joint)] = data.xquat[body]

    def mocap_of(self, joint: int) -> int:
        return int(self.index.mocap[list(self.index.handles).index(joint)])

    def draw_target_frames(self, scene: mujoco.MjvScene, data: mujoco.MjData) -> None:
        """The frames of the targets with orientation on, as ``data`` has them, added to ``scene``."""
        oriented = [self.mocap_of(j) for j in sorted(self.oriented)]
        length = FRAME_LENGTH * self.character.size()
        draw_frames(scene, data.mocap_pos[oriented], data.mocap_quat[oriented], length)

    def goal(self, viewer: PassiveViewer) -> FloatArray:
        """The targets the display's data has now, as the worker takes them."""
        with viewer.lock():
            return self.session.goal(self.data)

    def reset(self, viewer: PassiveViewer) -> None:
        """Targets to rest (oriented ones at their handles' rest orientation), the pose with them."""
        rest = self.session.new_data()
        self.aim_targets(rest, self.oriented)
        with viewer.lock():
            self.data.mocap_pos[:] = rest.mocap_pos
            self.data.mocap_quat[:] = rest.mocap_quat
            viewer.perturb.active = 0
        self.worker.reset(self.session.goal(rest))

    # --- picking ---
    def on_pick(self, pick: Pick, viewer: PassiveViewer, translucent: bool) -> None:
        """React to the viewer's selection ``pick`` if it changed; ``translucent``: the skin lets what is inside
        show, and be picked."""
        if pick != self.last_pick:
            self.last_pick = pick
            self.picked(pick, viewer, translucent)

    def picked(self, pick: Pick, viewer: PassiveViewer, translucent: bool) -> None:
        """A new selection by MuJoCo's double-click: through the skin to what is behind it, else a vertex."""
        body, skin, localpos = pick
        if skin >= 0:
            point = np.array(localpos)  # the world body's frame: world coordinates
            with viewer.lock():
                behind = None
                if translucent:
                    eye = camera_position(viewer.cam)
                    vertex = nearest_vertex(self.skin.world_vertices(), point)
                    behind = behind_skin(self.model, self.data, viewer.opt, eye, point, float(self.reach[vertex]))
                if behind is not None:
                    body = behind.body
                    self._select_in_viewer(viewer, body, local_point(self.data, body, behind.point))
            if behind is None:
                self.add_vertex_handle(point, viewer)
                return
        if body != self.selected_body:
            self.select(body, viewer)

    def _select_in_viewer(self, viewer: PassiveViewer, body: int, localpos: FloatArray) -> None:
        """Select ``body`` as MuJoCo's double-click does (the caller holds the lock)."""
        perturb = viewer.perturb
        perturb.select, perturb.skinselect, perturb.active = body, -1, 0
        perturb.localpos[:] = localpos
        self.last_pick = read_pick(perturb)

    def select(self, body: int, viewer: PassiveViewer) -> None:
        """``body`` is the picked one: its joint and the joint's descendants highlighted, and named."""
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

    # --- vertex handles ---
    def add_vertex_handle(self, point: FloatArray, viewer: PassiveViewer) -> None:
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
            self._select_in_viewer(viewer, body, np.zeros(3))
        self.select(body, viewer)

    def remove_vertex_handle(self, viewer: PassiveViewer) -> None:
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
        self.worker.request(lambda: session.remove_slot(chosen))
        print(f"removed vertex handle {vertex}", flush=True)
        if session.slot_of_body(self.selected_body) == slot:
            with viewer.lock():
                self._select_in_viewer(viewer, 0, np.zeros(3))
            self.select(0, viewer)

    def _add(self, vertex: int) -> None:  # on the worker
        if vertex not in self.session.slots and None in self.session.slots:
            self.session.add_vertex(vertex)

    def _slot_body(self, slot: int) -> int:
        return int(np.flatnonzero(self.model.body_mocapid == self.session.slot_mocap[slot])[0])

    def vertex_slots_changed(self) -> bool:
        """The worker added or removed a vertex handle since their targets were last shown."""
        return self.session.slots != self.slots_shown

    def show_vertex_targets(self, viewer: PassiveViewer | None = None) -> None:
        """Show the used vertex slots' targets, hide the free ones (before the viewer opens: no ``viewer``)."""
        self.slots_shown = list(self.session.slots)
        with viewer.lock() if viewer is not None else contextlib.nullcontext():
            show_vertex_targets(self.model, [v is not None for v in self.slots_shown])

    # --- orientation and pins ---
    def toggle_orientation(self, viewer: PassiveViewer) -> None:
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

    def toggle_pin(self, viewer: PassiveViewer) -> None:
        """Pin / unpin the picked joint."""
        joint = self.selected_joint
        if joint is None:
            print("kinrig: pick a joint first (double-click a bone or a target), then Keypad *", flush=True)
            return
        on = joint not in self.pinned
        (self.pinned.add if on else self.pinned.discard)(joint)
        self.worker.request(lambda: self.session.set_pinned(joint, on), self.goal(viewer))
        with viewer.lock():
            self.style.pin(self.pinned)
        print(f"{'pinned' if on else 'unpinned'} joint {joint} ({self.character.rig.joint_name(joint)})", flush=True)
