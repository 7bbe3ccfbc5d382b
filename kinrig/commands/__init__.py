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
