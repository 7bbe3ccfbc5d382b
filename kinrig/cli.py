"""The ``kinrig`` command line: one subcommand per module in :mod:`kinrig.commands`."""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from kinrig.core.errors import KinrigError

#: Each module defines ``register(subparsers)``, which adds its parser and sets ``run=callable(args) -> int``.
COMMAND_MODULES = (
    "kinrig.commands.demo",
    "kinrig.commands.convert",
    "kinrig.commands.solve",
    "kinrig.commands.weights",
    "kinrig.commands.view",
    "kinrig.commands.render",
    "kinrig.commands.export",
    "kinrig.commands.puppet",
    "kinrig.commands.servo_sim",
    "kinrig.commands.retarget",
    "kinrig.commands.inspect",
    "kinrig.commands.import_clip",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kinrig",
        description="Character kinematics on MuJoCo: CS520 rig bundles to MJCF, IK, skinning, "
        "a live viewer and a Dynamixel servo puppet. 'kinrig COMMAND --help' explains each command.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # BundleWarnings (renormalised weights, a missing weights file) go to stderr as one line each
    warnings.showwarning = lambda message, category, *rest, **kw: print(f"kinrig: warning: {message}", file=sys.stderr)
    try:
        return int(args.run(args) or 0)
    except KinrigError as err:
        print(f"kinrig: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kinrig: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
