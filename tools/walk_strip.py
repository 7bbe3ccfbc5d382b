#!/usr/bin/env python3
"""A strip of a capture retargeted onto a character or a robot, the capture's skeleton beside each frame: runs
``kinrig retarget MOTION.bvh CHARACTER -o CLIP`` and ``kinrig render CHARACTER --clip CLIP
--side-by-side-source MOTION.bvh`` (offscreen, ``MUJOCO_GL=egl``) into a temporary folder, then crops the chosen
frames about their centre (the camera looks at the centre of what it frames, so both figures stay there as it
follows the walk), scales them to ``--height`` and sets them side by side in one JPEG, a dark line between.

    MUJOCO_GL=egl python tools/walk_strip.py [CHARACTER] [--bvh WALK] [--frames 5,17,29,41,53,65]
        [--crop 0.6x0.5] [--height 240] [-o docs/op3_walk.jpg]

The default is the README's robot strip: the CMU walk on ROBOTIS OP3 (``../shared/data/robots/op3/op3.xml``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kinrig.cli import main as kinrig  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
WALK = SHARED / "motion" / "cmu_12_01_walk.bvh"
OP3 = SHARED / "robots" / "op3" / "op3.xml"
GAP, GAP_RGB = 4, (24, 26, 30)  # a dark line between the frames
FRAMES = (5, 17, 29, 41, 53, 65)  # of the walk's 66 frames at 15 fps: its start (after the T-pose) to its end


def crop_box(width: int, height: int, crop: tuple[float, float]) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) of the centred box ``crop`` = (width, height) fractions of the frame."""
    w, h = round(width * crop[0]), round(height * crop[1])
    left, top = (width - w) // 2, (height - h) // 2
    return left, top, left + w, top + h


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("character", nargs="?", type=Path, default=OP3, help="robot MJCF or skin.config (OP3)")
    parser.add_argument("--bvh", type=Path, default=WALK, help="the capture (the CMU walk)")
    parser.add_argument("--frames", default=",".join(map(str, FRAMES)), help="rendered frames to show (15 fps)")
    parser.add_argument("--crop", default="0.6x0.5", help="WxH: the centred part of each frame kept (fractions)")
    parser.add_argument("--height", type=int, default=240, help="height of the strip in pixels")
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "op3_walk.jpg")
    args = parser.parse_args(argv)
    crop = tuple(float(part) for part in args.crop.lower().split("x"))
    if len(crop) != 2 or not all(0 < c <= 1 for c in crop):
        parser.error(f"--crop {args.crop}: expected WxH, each a fraction in (0, 1]")
    with tempfile.TemporaryDirectory(prefix="kinrig-strip-") as folder:
        clip, frames = Path(folder) / "walk.csv", Path(folder) / "frames"
        if kinrig(["retarget", str(args.bvh), str(args.character), "-o", str(clip), "--quiet"]) != 0:
            return 2
        render = ["render", str(args.character), "--clip", str(clip), "--side-by-side-source", str(args.bvh)]
        if kinrig([*render, "-o", str(frames), "--no-progress"]) != 0:
            return 2
        tiles = []
        for number in (int(k) for k in args.frames.split(",")):
            path = frames / f"{number:03d}.jpg"
            if not path.exists():
                parser.error(f"--frames: frame {number} was not rendered ({len(list(frames.glob('*.jpg')))} were)")
            with Image.open(path) as image:
                tile = image.convert("RGB").crop(crop_box(image.width, image.height, crop))  # type: ignore[arg-type]
            scale = args.height / tile.height
            tiles.append(tile.resize((round(tile.width * scale), args.height), Image.Resampling.LANCZOS))
    strip = Image.new("RGB", (sum(t.width for t in tiles) + GAP * (len(tiles) - 1), args.height), GAP_RGB)
    x = 0
    for tile in tiles:
        strip.paste(tile, (x, 0))
        x += tile.width + GAP
    args.output.parent.mkdir(parents=True, exist_ok=True)
    strip.save(args.output, quality=85, optimize=True)
    print(f"wrote {args.output} ({strip.width}x{strip.height}, {args.output.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
