"""``tools/bench.py compare``: one benchmark on two checkouts, alternately, in one run (before and after).

    tools/bench.py compare SECTION --base REV_OR_PATH [--head REV_OR_PATH] [--rounds N] [--harness this|each]
                           [--all] [--json] [-- SECTION ARGS]

Each round runs the section's ``--json`` once on each checkout (:func:`bench.runs.run`: a subprocess with
``PYTHONPATH`` set to the checkout, kinrig's origin checked first), base first in odd rounds and head first in
even ones, so that load drifting over minutes hits both sides alike. Printed per headline figure (the
section's ``headline``; every number with ``--all``): the median over the rounds for base and for head, each
round's value, and head / base. A revision is exported with ``git archive`` to a temporary folder, removed
afterwards. With ``--harness this`` (the default) both sides run this checkout's benchmark code, so only
kinrig differs; ``--harness each`` runs each checkout's own ``tools/bench.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from bench import SECTIONS
from bench.characters import ROOT
from bench.figures import flatten
from bench.report import section_module
from bench.runs import Record, RunError, describe, kinrig_origin, run

SIDES = ("base", "head")


def checkout(spec: str, flag: str, stack: contextlib.ExitStack) -> Path:
    """The folder of ``spec``: a checkout's folder as given, or a revision of this repository exported."""
    folder = Path(spec)
    if folder.is_dir():
        if not (folder / "kinrig" / "__init__.py").is_file():
            raise ValueError(f"compare: {flag} {spec}: no kinrig/ in this folder")
        return folder.resolve()
    found = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{spec}^{{commit}}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if found.returncode != 0:
        raise ValueError(f"compare: {flag} {spec}: neither a folder nor a revision of {ROOT}")
    commit = found.stdout.strip()
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", commit], capture_output=True, check=True
    )
    export = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="kinrig-compare-")))
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        # relative symlinks (kinrig/_data/*) stay inside; Python before 3.11.4 (Debian 12's 3.11.2) has no
        # filters, and the archive is this repository's own
        if hasattr(tarfile, "data_filter"):
            tar.extractall(export, filter="data")
        else:
            tar.extractall(export)
    named = "" if commit.startswith(spec) else f" ({spec})"
    (export / ".bench-revision").write_text(f"{commit[:7]}{named}\n")
    return export


def figures(section: str, record: Record, every: bool) -> dict[str, float]:
    if every:
        return dict(flatten(record.result))
    try:
        return section_module(section).headline(record.result)
    except (KeyError, TypeError, AttributeError):  # another harness's output without some of the keys
        return dict(flatten(record.result))


def summary(section: str, runs: dict[str, list[Record]], every: bool) -> dict[str, dict[str, Any]]:
    """Per figure: each side's values over the rounds, their medians, and head / base."""
    values: dict[str, dict[str, list[float]]] = {}
    for side in SIDES:
        for record in runs[side]:
            for key, value in figures(section, record, every).items():
                values.setdefault(key, {s: [] for s in SIDES})[side].append(value)
    out = {}
    for key, sides in values.items():
        medians = {s: statistics.median(v) if v else None for s, v in sides.items()}
        base, head = medians["base"], medians["head"]
        out[key] = {**{f"{s}_rounds": sides[s] for s in SIDES}, **medians}
        out[key]["head_over_base"] = head / base if base and head is not None else None
    return out


def show(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"


def print_summary(rows: dict[str, dict[str, Any]]) -> None:
    cells = {
        key: [f"{show(row[s])} [{' '.join(show(v) for v in row[f'{s}_rounds'])}]" for s in SIDES]
        + ["–" if row["head_over_base"] is None else f"{row['head_over_base']:.2f}"]
        for key, row in rows.items()
    }
    lines = [["figure", "base: median [rounds]", "head: median [rounds]", "head / base"]]
    lines += [[key, *texts] for key, texts in cells.items()]
    widths = [max(len(line[i]) for line in lines) for i in range(4)]
    for line in lines:
        print("  ".join(text.ljust(width) for text, width in zip(line, widths, strict=True)).rstrip())


def main(argv: list[str]) -> int:
    section_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(prog="tools/bench.py compare", description=__doc__.split("\n\n")[0])
    parser.add_argument("section", choices=SECTIONS)
    parser.add_argument("--base", required=True, help="the checkout before: a folder, or a revision of this repo")
    parser.add_argument("--head", default=str(ROOT), help="the checkout after (default this one, as it is now)")
    parser.add_argument("--rounds", type=int, default=3, help="runs of each side, alternating (default 3)")
    parser.add_argument("--harness", choices=("this", "each"), default="this", help="whose tools/bench.py runs")
    parser.add_argument("--all", action="store_true", help="every number of the --json output, not the headline")
    parser.add_argument("--json", action="store_true", help="print the summary and every run as JSON")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    with contextlib.ExitStack() as stack:
        try:
            trees = {side: checkout(getattr(args, side), f"--{side}", stack) for side in SIDES}
        except ValueError as error:
            print(error, file=sys.stderr)
            return 2
        runs: dict[str, list[Record]] = {side: [] for side in SIDES}
        try:
            for tree in trees.values():
                kinrig_origin(tree)
            for number in range(args.rounds):
                for side in SIDES if number % 2 == 0 else SIDES[::-1]:
                    print(f"compare: round {number + 1}/{args.rounds}, {side} …", file=sys.stderr, flush=True)
                    harness = trees[side] if args.harness == "each" else ROOT
                    runs[side].append(run(args.section, section_args, trees[side], harness))
        except RunError as error:
            hint = "; if that checkout lacks what this benchmark code imports, try --harness each"
            print(f"compare: {error}{hint if args.harness == 'this' else ''}", file=sys.stderr)
            return 1
        rows = summary(args.section, runs, args.all)
        names = {side: describe(tree) for side, tree in trees.items()}
    if args.json:
        sides = {side: {"kinrig": names[side], "runs": [asdict(r) for r in runs[side]]} for side in SIDES}
        print(json.dumps({"section": args.section, "figures": rows, **sides}))
        return 0
    print(f"{args.section}: base {names['base']}, head {names['head']}; {args.rounds} rounds, alternating")
    print(f"  {runs['base'][0].date} · {runs['base'][0].machine_text()}")
    print_summary(rows)
    return 0
