#!/usr/bin/env python3
"""Benchmarks: ``tools/bench.py SECTION [--json] [...]``, ``report``, ``compare`` (the package tools/bench/)."""

import sys

from bench.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
