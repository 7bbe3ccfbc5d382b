#!/usr/bin/env python3
"""Before/after picture of issue 17: the same one-hand drag on the critter, solved with stiffness 1 (left) and
with the bundle's stiffness (right), rendered offscreen (``MUJOCO_GL=egl``) through ``kinrig render``'s code
path (:class:`kinrig.render.offscreen.FrameRenderer`), skeleton shown through the translucent skin.

    MUJOCO_GL=egl python tools/stiffness_picture.py [-o docs/stiffness_drag.jpg] [--bundle data/critter]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kinrig.core.pose import rest_qpos  # noqa: E402
from kinrig.ik.stiffness import limb  # noqa: E402
from kinrig.render.offscreen import FrameRenderer, save_image  # noqa: E402
from kinrig.scene.character import load_character  # noqa: E402
from kinrig.scene.session import Session  # noqa: E402

#: the drag: the first handle's target moved by this × the character's size (viewer frame: z up)
DRAG = np.array([0.0, -0.10, 0.20])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "stiffness_drag.jpg")
    parser.add_argument("--bundle", type=Path, default=ROOT / "data" / "critter")
    parser.add_argument("--handle", type=int, default=0, help="index of the dragged handle (default: 0)")
    parser.add_argument("--drag", type=float, nargs=3, default=DRAG, help="target move in character sizes")
    args = parser.parse_args(argv)
    character = load_character(args.bundle, verbose=False)
    renderer = FrameRenderer(character, skeleton=True)
    images = []
    try:
        for label, stiffness in (("K = 1", 1.0), ("default K", None)):
            session = Session(character)
            session.solver.stiffness = stiffness
            data = session.new_data()
            targets = session.rest_targets()
            targets[args.handle] += np.asarray(args.drag) * character.size()
            data.mocap_pos[character.index.mocap] = targets
            frame = session.step(data, targets)
            assert frame.positions is not None
            rig, index = character.rig, character.index
            moved = np.abs(data.qpos - rest_qpos(character.model))[index.qpos].sum(axis=1)
            chain = limb(rig.parents, rig.handles, rig.handles[args.handle])
            share = 1.0 - moved[chain].sum() / moved.sum()
            text = f"{label}: {100 * share:.0f}% outside the arm"
            print(f"{text}; converged {frame.converged}")
            images.append(renderer.frame(data, [frame.positions], [text]))
    finally:
        renderer.close()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save_image(np.hstack(images), args.output)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
