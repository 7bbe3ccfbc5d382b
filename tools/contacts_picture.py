#!/usr/bin/env python3
"""Before/after picture of a planted foot (issue 26): the CMU walk retargeted onto the critter without contacts
(``--no-contacts``, left) and with them (right), each at the middle of one of the capture's contacts of the
left foot, the foot joint's path over the whole contact drawn as a trail (red: its first frame, yellow: its
last) and the ground as a grey slab; rendered offscreen (``MUJOCO_GL=egl``) through ``kinrig render``'s code
path (:class:`kinrig.render.offscreen.FrameRenderer`).

    MUJOCO_GL=egl python tools/contacts_picture.py [-o docs/contacts_foot.jpg] [--bvh WALK] [--contact 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kinrig.core.naming import RigIndex  # noqa: E402
from kinrig.io.bvh import read_bvh  # noqa: E402
from kinrig.render.offscreen import FrameRenderer, save_image  # noqa: E402
from kinrig.retarget import ik_model, retarget  # noqa: E402
from kinrig.retarget.feet import world_frames  # noqa: E402
from kinrig.retarget.metrics import runs  # noqa: E402
from kinrig.scene.character import load_character  # noqa: E402
from kinrig.scene.display import SkeletonStyle  # noqa: E402
from kinrig.scene.session import Session  # noqa: E402
from kinrig.scene.stage import upright_turn  # noqa: E402

WALK = ROOT.parent / "shared" / "data" / "motion" / "cmu_12_01_walk.bvh"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "contacts_foot.jpg")
    parser.add_argument("--bvh", type=Path, default=WALK)
    parser.add_argument(
        "--contact", type=int, help="which contact of the left foot (default: the one it slides most in, today)"
    )
    args = parser.parse_args(argv)
    character = load_character(ROOT / "data" / "critter", verbose=False)
    rig, model = character.rig, character.model
    motion = read_bvh(args.bvh)
    solve_index = RigIndex.from_model(ik_model(rig))
    turn = upright_turn(rig.vertices)[0]
    renderer = FrameRenderer(character, skeleton=True)  # the skin translucent: the trail shows through it
    SkeletonStyle.show_skeleton(renderer.offscreen.option, False)
    images = []
    try:
        for label, contacts in (("today (--no-contacts)", False), ("with contacts", True)):
            result = retarget(rig, motion, contacts=contacts)
            assert result.artifacts is not None and result.root is not None
            foot = result.artifacts.feet[0]
            joint = (rig.names or []).index(foot.label)
            _, positions = world_frames(ik_model(rig), solve_index, result.qpos, result.root)
            spans = runs(result.artifacts.contacts[0])
            if args.contact is None:
                slides = [np.linalg.norm((positions[b - 1, joint] - positions[a, joint])[:2]) for a, b in spans]
                args.contact = int(np.argmax(slides))
            start, stop = spans[args.contact]
            trail = positions[start:stop, joint] @ turn.T
            slide = np.linalg.norm((trail[-1] - trail[0])[:2])
            metrics = result.metrics()
            text = f"{label}: slides {100 * slide:.1f} cm"
            print(
                f"{text} in contact {args.contact}; the clip: skate {metrics['skate_ratio']:.2f}x the capture's, "
                f"sinks {100 * metrics['penetration_leg']:.2f} % of a leg, floats {100 * metrics['float_leg']:.2f} %"
            )
            middle = (start + stop) // 2
            clip = result.clip(ik_model(rig))
            session = Session(character)
            data = session.new_data()
            home = model.body_pos.copy()
            clip.apply(data, middle, model, up=turn)
            frame = session.pose_frame(data, skin=False)
            data.mocap_pos[session.target_mocap] = frame.targets + 10.0  # the targets out of sight
            mujoco.mj_kinematics(model, data)
            mesh = session.skin(data, "lbs")
            camera = renderer.camera
            camera.lookat[:] = trail.mean(axis=0) + np.array([0.0, 0.0, 0.03])
            camera.distance, camera.azimuth, camera.elevation = 0.6, 160.0, -10.0
            ground = result.artifacts.ground
            images.append(renderer.frame(data, [mesh], [text], extra=drawer(trail, ground, camera.lookat)))
            model.body_pos[:] = home
    finally:
        renderer.close()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save_image(np.vstack(images), args.output)
    print(f"wrote {args.output}")
    return 0


def drawer(trail: np.ndarray, ground: float, centre: np.ndarray):  # type: ignore[no-untyped-def]
    """Adds the trail (spheres, red to yellow) and a ground slab (its top at ``ground``) to a scene."""

    def draw(scene: mujoco.MjvScene) -> None:
        slab = scene.geoms[scene.ngeom]
        size = np.array([0.4, 0.4, 0.002])
        mujoco.mjv_initGeom(
            slab,
            mujoco.mjtGeom.mjGEOM_BOX,
            size,
            np.array([centre[0], centre[1], ground - size[2]]),
            np.eye(3).ravel(),
            np.array([0.45, 0.5, 0.45, 1.0], dtype=np.float32),
        )
        scene.ngeom += 1
        for k, point in enumerate(trail):
            if scene.ngeom >= scene.maxgeom:
                return
            share = k / max(len(trail) - 1, 1)
            rgba = np.array([1.0, share, 0.0, 1.0], dtype=np.float32)
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 0.005), point, np.eye(3).ravel(), rgba)
            scene.ngeom += 1

    return draw


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
