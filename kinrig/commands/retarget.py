"""``kinrig retarget``: BVH motion capture onto a rig by IK, written as kinrig clips (one, or a dataset's:
:mod:`kinrig.retarget.dataset`)."""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

from kinrig.commands import add_limits_argument
from kinrig.core.errors import KinrigError

if TYPE_CHECKING:
    from kinrig.retarget.dataset import Options

EPILOG = """\
handles: the bundle's IK handles (*IKJointIDs), matched to BVH joints by name: the same part on the same
side, across dialects (CMU LeftHand / LeftFoot / Head, Mixamo mixamorig:LeftHand, Blender/Rigify hand.L,
HumanIK LeftWrist, l_hand, hand_L, LeftFingerBase, ...; an End Site is <joint>_End, e.g. Head_End for the
top of the head). --map sets or adds handles: HANDLE=BVHJOINT, comma-separated, HANDLE a rig joint id or
name, HANDLE=- drops one. Rigs without joint names need it, e.g. the course armadillo:

  kinrig retarget walk.bvh ../shared/data/cs520/armadillo/skin.config -o walk.csv \\
      --map 15=LeftHand,19=RightHand,4=LeftFoot,8=RightFoot

robots: a MuJoCo model (ROBOT.xml) instead of a bundle retargets onto the robot with no per-robot file: its
hands, feet and head found by body name or shape ('kinrig inspect ROBOT.xml' shows them and why; --handles
BODY,... overrides, --map BODY=BVHJOINT sets or drops one), scaled by leg length (the hip's height above the
feet), the hands and feet following the capture's from the shoulders and hips by limb length, turned to its
rest facing, posed from its own keyframe, its joint ranges held, its root held square to the walk and then
moved and turned with the capture's; the clip's columns are the robot's own joint names and root_tx/ty/tz its
free root's position. A limb it lacks is left out and said so (docs/robots.md). Contacts as below, the root
lowered with the held feet; a robot's feet stand on their collision geoms.

method: the BVH's up axis and facing are turned onto the character's, it is scaled by the ratio of leg
lengths (root height above the feet; BVH first frame, character rest pose), and each handle's target moves
along its BVH joint's scaled path relative to the root, the capture's median upright pose placed on
the character's rest pose. IK is solved frame by frame, warm-started, with joint limits and a posture term,
the pelvis held within --root-span of rest and turned with the capture's facing; no joint angle changes
by more than 20 deg between frames except where the capture itself jumps. The root's travel becomes the
clip's root_tx/ty/tz columns (not with --in-place).

contacts (default; --no-contacts: off): where the capture's foot is planted (its lowest point within 0.1 leg
of the capture's ground, moving at most 0.3 leg/s), the foot's target is held where the contact began, on
the ground (--ground Z, default the feet's lowest point at rest: the character stands on it), blended in and
out over 0.1 s; the root is lowered where a held foot is out of reach, and held feet are levelled by the
foot and toe joints.

report (printed, and written into the clip's header): frames; per handle, the median and largest distance
between handle and target as a percentage of the character's size (bounding-box diagonal), also over the
frames whose target is within reach; frames that did not converge; the largest joint change per frame.
Artifacts, in leg lengths L (root height above the feet at rest; a robot's hip height): per foot the contact
frames, skate (its speed there, beside the capture's), floating (its lowest skinned point, a robot's lowest
foot geom point, above the ground there), penetration (below it, any frame); joint range excess; the largest
joint speed and its excess over --max-speed or the --puppet config's servo speeds; jitter (mean third
difference of each handle's path against the capture's); a robot's self-penetration (its collision geoms).
--report FILE.json writes the same as {"clip", "frames", "fps", "metrics": {...}} (docs/clips.md).

datasets: several BVH files, a folder (every .bvh below it) or a glob pattern write OUTDIR/<name>.csv each
(subfolders kept) and OUTDIR/summary.csv (a row per capture: status, frames, fps, seconds, every figure of
the report), --jobs N at once. A clip newer than its BVH file is skipped (--force redoes it); a bad capture
is one error line and the others go on; the exit status is the number that failed (at most 100):

  kinrig retarget ../shared/data/motion -o clips/ --jobs 2"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "retarget",
        help="retarget BVH motion capture onto a rig by IK; write kinrig clips (CSV), one or a dataset's",
        description=textwrap.fill(
            "Read a BVH file, match the rig's IK handles to its joints, and solve IK frame by frame so the "
            "handles follow the capture, scaled and turned onto the character. Writes a kinrig clip (the CSV "
            "that 'kinrig view --clip', 'render --clip', 'export --clip' and 'puppet --play' read) atomically, "
            "with the quality report in its header. Several BVH files, a folder or a pattern: a folder of clips "
            "and summary.csv, in parallel, resumable.",
            width=100,
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "inputs",
        nargs="+",
        metavar="MOTION",
        help="BVH file(s), folders of them or glob patterns, then the rig (skin.config, a skinned "
        "CHARACTER.glb/.gltf, or a robot's MuJoCo model ROBOT.xml) if the last argument is no .bvh, folder or "
        "pattern (default rig: the bundled character)",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="CLIP.csv|OUTDIR",
        help="clip to write (one BVH file); for several, a folder or a pattern: the folder of clips and summary.csv",
    )
    parser.add_argument("--map", metavar="HANDLE=BVHJOINT,...", help="set, add or drop (HANDLE=-) handles")
    parser.add_argument("--handles", metavar="BODY,...", help="a robot's handle bodies (default: found by name/shape)")
    parser.add_argument("--fps", type=float, help="frame rate of the clip (default: the BVH's)")
    parser.add_argument("--in-place", action="store_true", help="no root travel (what the puppet plays)")
    parser.add_argument("--scale", type=float, help="BVH units to model units (default: leg length ratio)")
    parser.add_argument("--frames", metavar="A:B", help="BVH frames A to B-1 (Python slice; either may be empty)")
    parser.add_argument(
        "--limb-weight",
        type=float,
        default=0.0,
        metavar="W",
        help="also follow elbows and knees (named rigs) with this handle weight (default 0: off)",
    )
    parser.add_argument("--posture", type=float, help="posture weight in [0, 1] (default 0.1)")
    parser.add_argument(
        "--root-span",
        type=float,
        metavar="DEG",
        help="the root (pelvis) stays within DEG of rest, turned with the capture's facing (default 15; "
        "a negative value: free)",
    )
    parser.add_argument(
        "--no-contacts", action="store_true", help="do not hold the capture's planted feet on the ground"
    )
    parser.add_argument(
        "--ground", type=float, metavar="Z", help="the ground's height along up (default: the feet's lowest at rest)"
    )
    parser.add_argument("--report", type=Path, metavar="FILE.json", help="also write the metrics as JSON")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--max-speed", type=float, metavar="DEG_PER_S", help="joint speed limit for the report")
    speed.add_argument("--puppet", type=Path, metavar="CONFIG", help="the report's speed limits: its servos' speeds")
    parser.add_argument("--quiet", action="store_true", help="print only the one-line summary")
    parser.add_argument(
        "--jobs", type=int, metavar="N", help="datasets: retarget N clips at once in processes (default: the cores)"
    )
    parser.add_argument("--force", action="store_true", help="datasets: redo clips newer than their BVH file")
    add_limits_argument(parser)
    parser.set_defaults(run=run)


def _positive(name: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise KinrigError(f"{name} must be a positive number, got {value}")


def run(args: argparse.Namespace) -> int:
    from kinrig.retarget import dataset
    from kinrig.retarget.solve import POSTURE, ROOT_SPAN_DEG, count_frames

    _positive("--fps", args.fps)
    _positive("--scale", args.scale)
    if not (math.isfinite(args.limb_weight) and args.limb_weight >= 0):
        raise KinrigError(f"--limb-weight must be >= 0, got {args.limb_weight}")
    posture = POSTURE if args.posture is None else args.posture
    root_span = ROOT_SPAN_DEG if args.root_span is None else (None if args.root_span < 0 else args.root_span)
    if root_span is not None and not math.isfinite(root_span):
        raise KinrigError(f"--root-span must be a number of degrees, got {args.root_span}")
    if not (math.isfinite(posture) and 0 <= posture <= 1):
        raise KinrigError(f"--posture must be in [0, 1], got {posture}")
    if args.jobs is not None and args.jobs < 1:
        raise KinrigError(f"--jobs must be at least 1, got {args.jobs}")
    if args.ground is not None and not math.isfinite(args.ground):
        raise KinrigError(f"--ground must be a number, got {args.ground}")
    _positive("--max-speed", args.max_speed)
    max_speed: float | dict[str, float] | None = args.max_speed
    if args.puppet is not None:
        from kinrig.servo.config import load_puppet_config

        max_speed = {servo.dof: servo.max_speed for servo in load_puppet_config(args.puppet).servos}
    motions, config = split_inputs(args.inputs)
    robot = config is not None and config.suffix.lower() == ".xml"
    if args.handles and not robot:
        raise KinrigError("--handles: only for a robot model (ROBOT.xml); a bundle's handles are its *IKJointIDs")
    if robot and args.limits is not None:
        raise KinrigError("--limits: a robot's joint ranges are in its file")
    if robot and args.root_span is not None:
        raise KinrigError("--root-span: a robot's root is held in the capture's facing (docs/robots.md)")
    options = dataset.Options(
        config=config,
        map=args.map,
        limb_weight=args.limb_weight,
        scale=args.scale,
        fps=args.fps,
        frames=args.frames,
        in_place=args.in_place,
        posture=posture,
        root_span=root_span,
        handles=args.handles,
        contacts=not args.no_contacts,
        ground=args.ground,
        max_speed=max_speed,
        limits=args.limits,
    )
    if not (len(motions) == 1 and not dataset.is_pattern(motions[0]) and not Path(motions[0]).is_dir()) or (
        args.output.is_dir()
    ):
        return run_dataset(motions, options, args)
    worker = dataset.Worker(options)
    result = worker.retarget(Path(motions[0]))
    worker.write(result, args.output)
    metrics = result.metrics()
    if args.report is not None:
        write_report(args.report, args.output, result.quality.frames, result.fps, metrics)
    if not args.quiet:
        for line in [*(f"handle {m}" for m in result.mapping), f"scale: {result.alignment.scale:.6g}"]:
            print(f"  {line}")
        for line in [*result.quality.lines(), *(result.artifacts.lines() if result.artifacts else [])]:
            print(f"  {line}")
    q = result.quality
    feet = (
        f"; feet: skate {metrics['skate_ratio']:.2f}x the capture's, floating {100 * metrics['float_leg']:.2f} %, "
        f"penetration {100 * metrics['penetration_leg']:.2f} % of a leg"
        if "skate_ratio" in metrics
        else ""
    )
    print(
        f"kinrig retarget: wrote {args.output} ({q.frames} frames at {result.fps:g} fps); handle error median "
        f"{100 * q.median.max():.3f} %, max {100 * q.max.max():.2f} % of size; {count_frames(q.not_converged)} not "
        f"converged; largest joint change {q.max_change_deg:.1f} deg a frame{feet}",
    )
    return 0


def write_report(path: Path, clip: Path, frames: int, fps: float, metrics: dict[str, float]) -> None:
    """``{"clip", "frames", "fps", "metrics": {name: number or null}}`` (names: kinrig.retarget.artifacts),
    written atomically."""
    import json

    from kinrig.io.atomic import write_text_atomic

    numbers = {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}
    text = json.dumps({"clip": str(clip), "frames": frames, "fps": fps, "metrics": numbers}, indent=1)
    write_text_atomic(path, text + "\n")


def split_inputs(inputs: list[str]) -> tuple[list[str], Path | None]:
    """(the motions, the rig): the last of several arguments is the rig unless it is a .bvh file, a folder or
    a glob pattern."""
    from kinrig.retarget.dataset import BVH_SUFFIX, is_pattern

    last = inputs[-1]
    if len(inputs) > 1 and not (last.lower().endswith(BVH_SUFFIX) or is_pattern(last) or Path(last).is_dir()):
        return inputs[:-1], Path(last)
    return inputs, None


def run_dataset(motions: list[str], options: Options, args: argparse.Namespace) -> int:
    """Many captures into the folder ``args.output`` (:mod:`kinrig.retarget.dataset`); the exit status is the
    number of captures that failed (at most 100)."""
    from kinrig.retarget import dataset

    outdir: Path = args.output
    if (outdir.exists() and not outdir.is_dir()) or (not outdir.exists() and outdir.suffix.lower() == ".csv"):
        raise KinrigError(f"-o {outdir}: not a folder (several captures write a folder of clips and summary.csv)")
    jobs = dataset.find_motions(motions, outdir)
    dataset.Worker(options)  # the rig's errors now, as one line, before any process starts
    summary = outdir / dataset.SUMMARY
    previous = dataset.previous_rows(summary)
    progress = dataset.Progress(len(jobs), args.quiet)
    workers = min(args.jobs or dataset.default_jobs(), len(jobs))
    outdir.mkdir(parents=True, exist_ok=True)
    try:
        outcomes = dataset.run(jobs, options, workers, force=args.force, report=progress)
    except KeyboardInterrupt:  # the clips written so far are whole: summarise them, the next run skips them
        progress.close()
        dataset.write_summary(summary, progress.outcomes, previous)
        raise
    progress.close()
    dataset.write_summary(summary, outcomes, previous)
    failed = [o for o in outcomes if o.status == "failed"]
    written = sum(o.status == "ok" for o in outcomes)
    skipped = sum(o.status == "skipped" for o in outcomes)
    frames = sum(int(o.row.get("frames", 0)) for o in outcomes if o.status == "ok")
    print(
        f"kinrig retarget: {len(jobs)} captures: {written} written ({frames} frames, {workers} "
        f"{'job' if workers == 1 else 'jobs'}), {skipped} skipped, {len(failed)} failed; summary {summary}"
    )
    return min(len(failed), 100)
