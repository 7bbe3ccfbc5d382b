"""The state file: what the viewer shows now, as JSON, for tests and scripts (Insert or SIGUSR1 writes it).

Positions are world coordinates of the shown (upright) model; quaternions (w, x, y, z); rates per second over the
last second (:mod:`~kinrig.viewer.rates`); ``null`` for what there is not (no pose yet, no clip, no recording).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kinrig.io.atomic import write_text_atomic
from kinrig.viewer.passive import PassiveViewer

if TYPE_CHECKING:
    from kinrig.viewer.app import InteractiveViewer


def view_state(app: InteractiveViewer, viewer: PassiveViewer) -> dict[str, Any]:
    """The state of ``app`` and its window ``viewer`` now (the targets, the pose, the camera, the mesh, what is
    picked, shown, recorded and played)."""
    session, character, index, data = app.session, app.character, app.character.index, app.data
    with viewer.lock():
        vertices = app.skin.world_vertices()
        cam = viewer.cam
        viewport = viewer.viewport
        handle_sites = index.site[np.asarray(character.handles, dtype=np.int64)]
        state: dict[str, Any] = {
            "source": str(character.source),
            "handles": character.handles,
            "vertex_handles": list(session.slots),
            "vertex_targets": data.mocap_pos[session.slot_mocap].tolist(),
            "targets": data.mocap_pos[index.mocap].tolist(),
            "target_quats": data.mocap_quat[index.mocap].tolist(),
            "handle_quats": data.xquat[character.model.site_bodyid[handle_sites]].tolist(),
            "handle_positions": data.site_xpos[handle_sites].tolist(),
            "joint_positions": data.xpos[index.body].tolist(),
            "qpos": data.qpos.tolist(),
            "camera": {
                "lookat": list(cam.lookat),
                "distance": float(cam.distance),
                "azimuth": float(cam.azimuth),
                "elevation": float(cam.elevation),
                "fovy": float(character.model.vis.global_.fovy),
                "track": app.playback is not None and app.playback.track is not None,
            },
            "viewport": [int(viewport.width), int(viewport.height)] if viewport is not None else None,
            "selected_body": int(viewer.perturb.select),
        }
    frame, editor, recorder, playback = app.frame, app.editor, app.recorder, app.playback
    displacement = np.linalg.norm(vertices - character.vertices, axis=1)
    state.update(
        {
            "ik_method": session.ik_method,
            "skinning": session.skinning,
            "errors": frame.errors.tolist() if frame else None,
            "selected_joint": editor.selected_joint,
            "highlighted": app.style.highlighted,
            "skeleton": app.skeleton,
            "mesh_mode": app.mesh_mode,
            "help": app.show_help,
            "mesh": {
                "centroid": vertices.mean(axis=0).tolist(),
                "max_displacement": float(displacement.max()),
                "mean_displacement": float(displacement.mean()),
                "slot_vertices": {str(s): vertices[v].tolist() for s, v in enumerate(session.slots) if v is not None},
            },
            **app.rates(),
            "ik_ms": 1e3 * frame.ik_seconds if frame else None,
            "skin_ms": 1e3 * frame.skin_seconds if frame else None,
            "frames_shown": app.frames_shown,
            "poses_shown": app.mesh_rate.count,
            "recording": str(recorder.frames_dir) if recorder.frames_dir else None,
            "recording_clip": str(recorder.clip_path) if recorder.clip is not None else None,
            "oriented": sorted(editor.oriented),
            "pinned": sorted(editor.pinned),
            "clip": None
            if playback is None
            else {
                "frame": playback.player.frame(),
                "frames": playback.player.clip.num_frames,
                "time": playback.player.time(),
                "playing": playback.player.playing,
            },
        }
    )
    return state


def write_state(path: Path, state: dict[str, Any]) -> None:
    """``state`` as JSON into ``path``, atomically (a reader never sees half a file)."""
    write_text_atomic(path, json.dumps(state, indent=1) + "\n")
    print(f"state: {path}", flush=True)
