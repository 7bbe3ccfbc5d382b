"""CLI subcommands; each module's ``register(subparsers)`` adds one (see :mod:`kinrig.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinrig.core.errors import KinrigError
from kinrig.io.paths import puppet_config


def puppet_config_argument(value: str) -> Path:
    """argparse ``type=`` for a puppet config: a path or a bundled name (see :func:`kinrig.io.paths.puppet_config`)."""
    try:
        return puppet_config(value)
    except KinrigError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_limits_argument(parser: argparse.ArgumentParser) -> None:
    """``--limits FILE``: joint limits (and stiffness, orientation handles) for the character, in the joint info
    format (docs/bundles.md); a glTF has none of its own, so without it none are assumed."""
    parser.add_argument(
        "--limits",
        type=Path,
        metavar="FILE",
        help="joint limits in the joint info format ('index [name|-] [axis lower upper]...', degrees); they replace "
        "the character's own (a glTF has none: without this none are assumed)",
    )
