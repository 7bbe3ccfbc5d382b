#!/usr/bin/env python3
"""Benchmarks: ``tools/bench.py NAME [--json] [...]`` runs ``tools/bench_<NAME>.py``'s ``main(argv)``.

Each benchmark prints its figures beside the named peers measured in the same run (docs/benchmarks.md).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
BENCHMARKS = sorted(p.stem.removeprefix("bench_") for p in TOOLS.glob("bench_*.py"))


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHMARKS:
        print(__doc__.strip())
        print(f"\nbenchmarks: {', '.join(BENCHMARKS)}  ('tools/bench.py NAME --help' for each)")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    sys.path.insert(0, str(TOOLS))
    module = importlib.import_module(f"bench_{argv[0]}")
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
