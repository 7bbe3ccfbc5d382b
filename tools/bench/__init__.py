"""kinrig's benchmarks: each measures kinrig beside a peer in the same run, because the ratio is what counts.

    tools/bench.py SECTION [--json] [...]       one benchmark ('tools/bench.py SECTION --help')
    tools/bench.py report [SECTION ...]         run them and write docs/benchmarks.md
    tools/bench.py compare SECTION --base REV   the same benchmark on two checkouts, alternately, in one run

Sections (one module each; the peer in brackets): ``ik`` (mink), ``skin`` (MuJoCo's native skin),
``retarget`` (mink), ``servo`` (the bare Dynamixel SDK), ``view`` (an inline viewer loop), ``weights`` (none:
compare it with itself), ``clip`` (rendering), ``gltf`` (importing glTF characters; their skin beside MuJoCo's).
They run on the bundled critter and on the course's bundles
(``$KINRIG_COURSE_DATA`` or ``../shared/data/cs520`` beside the checkout). ``--json`` prints one JSON object
on stdout and nothing else; its keys are the benchmark's interface (docs and other tools read them).

Shared pieces: :mod:`bench.timing` (the one best-of-N / median / rate timer, the garbage collector paused
while timing), :mod:`bench.peers` (mink set up once: configuration, one task per handle, the solve loop and
its stopping rule), :mod:`bench.characters` (bundles and characters by name, seeded poses, the circling
target), :mod:`bench.figures` (a section's table for the report and its headline figures for compare).

A section module has ``main(argv) -> int``, ``table(result) -> Table`` (its ``--json`` result as the table in
docs/benchmarks.md) and ``headline(result) -> dict[str, float]`` (the figures ``compare`` prints: the ratios to
the peer first, then kinrig's own times); its docstring's first line is the report's title and lead.

``report`` (:mod:`bench.report`) runs each section's ``--json`` in a subprocess (or reads saved runs,
``--load``) and rewrites that section's block of docs/benchmarks.md atomically: one table per benchmark and one
line naming the date, the kinrig commit and the machine (CPU model, cores, load, Python, mujoco, numpy, mink).
Blocks of sections not run are kept.

``compare`` (:mod:`bench.compare`) measures before and after in one run: it runs the section's ``--json`` from
each checkout in turn, ``--rounds`` times, alternating which goes first, each in a subprocess with
``PYTHONPATH`` set to that checkout (so that kinrig is imported from it; checked before timing), and prints
each headline figure for both (median over the rounds, every round's value) and after / before. ``--base``
(and ``--head``, default this checkout with its uncommitted changes) is a folder or a git revision of this
repository (exported to a temporary folder with ``git archive``). The benchmark code is this checkout's by
default, so that only kinrig differs; ``--harness each`` runs each checkout's own ``tools/bench.py`` instead
(for a change that moves what a benchmark imports). In a subprocess started for a checkout (``$KINRIG_BENCH_TREE``
set), kinrig and every submodule must come from that checkout: an installed kinrig's import hook (an editable
install's finder) would otherwise supply the modules the checkout lacks, and measure a mix of two trees.
Arguments after ``--`` go to the section::

    tools/bench.py compare ik --base main -- --cases 20 --repeat 3
    tools/bench.py compare skin --base ../base-checkout --rounds 4 -- --only armadillo
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

#: the sections, in the report's order
SECTIONS = ("ik", "skin", "retarget", "gmr", "servo", "view", "weights", "clip", "gltf")
#: the checkout a benchmark subprocess measures (set by ``report`` and ``compare``)
TREE_VARIABLE = "KINRIG_BENCH_TREE"


class OneTree(importlib.abc.MetaPathFinder):
    """Finds kinrig and its submodules on sys.path only, and only inside ``tree``; ModuleNotFoundError else."""

    def __init__(self, tree: Path) -> None:
        self.tree = tree.resolve()

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "kinrig" and not fullname.startswith("kinrig."):
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.origin is None or not Path(spec.origin).resolve().is_relative_to(self.tree):
            raise ModuleNotFoundError(f"{fullname} is not in {self.tree}, the checkout measured", name=fullname)
        return spec


if os.environ.get(TREE_VARIABLE):
    sys.meta_path.insert(0, OneTree(Path(os.environ[TREE_VARIABLE])))
elif importlib.util.find_spec("kinrig") is None:  # a plain checkout: kinrig from it, after PYTHONPATH's
    sys.path.append(str(Path(__file__).resolve().parents[2]))
