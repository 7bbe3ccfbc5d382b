"""``kinrig view``: drag IK handles in MuJoCo's viewer and watch the skinned mesh follow."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

from kinrig.commands import add_limits_argument, puppet_config_argument
from kinrig.core.errors import KinrigError
from kinrig.ik import METHODS as IK_METHODS
from kinrig.io.paths import default_bundle
from kinrig.scene.camera import CAMERAS
from kinrig.skinning import METHODS as SKINNING_METHODS
from kinrig.viewer.keys import GESTURES, keys_help

if TYPE_CHECKING:
    from kinrig.scene.robot import RobotScene


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="interactive viewer: drag IK targets, watch the skinned mesh follow",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Open a character in MuJoCo's viewer. Each IK handle has a red target: double-click it to "
            "select it, then Ctrl+right-drag to move it in the screen plane (Ctrl+Shift+right-drag: horizontal "
            "plane) — MuJoCo's own gestures. Every change of a target runs IK (warm start, sub-steps on long "
            "moves) and skinning on a worker thread; the mesh follows in every displayed frame. "
            "Double-clicking a bone or a target highlights that joint and its descendants and prints its id "
            "(to choose --handles). Double-clicking the mesh where no bone or target lies behind it (hide the "
            "skeleton with F10 to pick anywhere on the surface) puts a vertex handle on the nearest vertex: an "
            "orange target, selected at once, that IK moves through the vertex's skin weights; Delete removes "
            "it. With --puppet every pose is mirrored onto the Dynamixel servo puppet; with "
            "--from-puppet the puppet, posed by hand, drives the character. --clip plays a clip (from 'kinrig "
            "retarget', 'kinrig render --clip' or a recording) on a loop, the camera following its root's "
            "travel (--camera fixed: it stays); Pause and Keypad -/+ pause and step it. "
            "Keypad 0 records a clip of the poses shown; --record does from start to exit (with --from-puppet: "
            "the puppet as a motion-capture device). Keypad / gives the picked handle an orientation target "
            "(drawn as a small frame; Ctrl+left-drag turns it); Keypad * pins the picked joint (drawn blue; IK "
            "does not move it). Needs a display; without one use 'kinrig render'.",
            width=100,
        ),
        epilog=f"gestures: {GESTURES}\n\nkeys (ones MuJoCo's viewer leaves free):\n" + keys_help() + "\n\n"
        "MuJoCo's own keys still work (F1 help, Tab / Shift+Tab its side panels, Esc free camera, ...).",
    )
    parser.add_argument(
        "character",
        nargs="?",
        type=Path,
        help="skin.config (or its folder), a skinned CHARACTER.glb/.gltf, a MODEL.xml from 'kinrig convert', or a "
        "robot's MJCF (shown with its own geoms, posed by --clip) (default: the bundled character)",
    )
    parser.add_argument(
        "--handles",
        help="IK handles: joint ids and mesh vertices v<N>, e.g. 15,19,v1234 (joint ids replace the bundle's "
        "*IKJointIDs)",
    )
    parser.add_argument("--ik", choices=IK_METHODS, default="dls", help="IK method to start with (default dls)")
    parser.add_argument("--skinning", choices=SKINNING_METHODS, default="lbs", help="skinning to start with")
    parser.add_argument("--state-file", type=Path, help="where Insert (or SIGUSR1) writes the viewer's state as JSON")
    parser.add_argument(
        "--output-dir", type=Path, default=Path("."), help="folder for screenshots and recordings (default: .)"
    )
    parser.add_argument(
        "--puppet",
        type=puppet_config_argument,
        metavar="CONFIG",
        help="also mirror every pose onto the servo puppet of CONFIG (a path, or a bundled name: critter)",
    )
    parser.add_argument(
        "--from-puppet",
        type=puppet_config_argument,
        metavar="CONFIG",
        help="pose the character from the servo puppet of CONFIG (torque off, move it by hand) instead of IK",
    )
    parser.add_argument(
        "--clip",
        type=Path,
        metavar="CLIP",
        help="play this clip (CSV, the kinrig clip format) on a loop instead of IK (default character: the clip's own)",
    )
    parser.add_argument(
        "--camera",
        choices=CAMERAS,
        help="with --clip: the camera follows the root's travel (track) or stays (fixed); default: track when the "
        "clip moves its root",
    )
    parser.add_argument(
        "--record",
        type=Path,
        metavar="OUT.csv",
        help="record the poses shown into this clip file, from start to exit (e.g. with --from-puppet)",
    )
    parser.add_argument("--port", help="the puppet's serial port (default: the config's [bus] port)")
    parser.add_argument("--ui", action="store_true", help="show MuJoCo's side panels from the start (Tab toggles)")
    parser.add_argument("--quit-after", type=float, metavar="SECONDS", help=argparse.SUPPRESS)
    add_limits_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from kinrig.scene.character import load_scene
    from kinrig.scene.robot import RobotScene
    from kinrig.viewer.app import ViewerOptions, require_display, view

    if args.camera and not args.clip:
        raise KinrigError("--camera goes with --clip CLIP")
    require_display()  # before loading: a missing display is the most common mistake
    character_path = args.character
    puppet_config = args.puppet or args.from_puppet
    if character_path is None and puppet_config is not None:
        from kinrig.servo import load_puppet_config

        character_path = load_puppet_config(puppet_config).character  # the character the puppet is built for
    if character_path is None and args.clip is not None:
        from kinrig.io.clip import clip_character

        character_path = clip_character(args.clip)  # the character the clip was made for, if it still exists
    character = load_scene(character_path or default_bundle(), handles=args.handles, limits=args.limits)
    if isinstance(character, RobotScene):
        return _view_robot(args, character)
    options = ViewerOptions(
        puppet=args.puppet,
        from_puppet=args.from_puppet,
        port=args.port,
        clip=args.clip,
        camera=args.camera,
        record=args.record,
        state_file=args.state_file,
        output_dir=args.output_dir,
        ik_method=args.ik,
        skinning=args.skinning,
        quit_after=args.quit_after,
        show_ui=args.ui,
    )
    return view(character, options)


def _view_robot(args: argparse.Namespace, scene: RobotScene) -> int:
    """``view ROBOT.xml [--clip CLIP]``: the robot's own geoms, its posture or the clip on a loop."""
    from kinrig.io.clip import read_clip
    from kinrig.viewer.robot import view_robot

    for flag, given in (("--puppet", args.puppet), ("--from-puppet", args.from_puppet), ("--record", args.record)):
        if given is not None:
            raise KinrigError(f"{flag} is not supported on a robot model yet ({scene.source})")
    clip = read_clip(args.clip, scene.model) if args.clip is not None else None
    return view_robot(
        scene,
        clip,
        camera=args.camera,
        state_file=args.state_file,
        output_dir=args.output_dir,
        quit_after=args.quit_after,
        show_ui=args.ui,
    )
