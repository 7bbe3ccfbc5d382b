"""``tools/bench.py``'s dispatch: a section's ``main``, ``report`` or ``compare`` (see :mod:`bench`)."""

from __future__ import annotations

import importlib
import sys

import bench
from bench import SECTIONS

COMMANDS = ("report", "compare")


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print((bench.__doc__ or "").strip())
        return 0 if argv else 2
    if argv[0] not in SECTIONS + COMMANDS:
        print(
            f"tools/bench.py: no benchmark named {argv[0]!r} (one of {', '.join(SECTIONS + COMMANDS)})", file=sys.stderr
        )
        return 2
    module = importlib.import_module(f"bench.{argv[0]}")
    return int(module.main(argv[1:]) or 0)
