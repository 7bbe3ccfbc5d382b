"""``tools/bench.py report``: docs/benchmarks.md from the benchmarks' ``--json`` output, one table each.

    tools/bench.py report [SECTION ...] [--out PATH] [--save DIR] [--load FILE ...]

Each section named (all of them by default, none when only ``--load`` is given) is run as
``tools/bench.py SECTION --json`` in a subprocess (:func:`bench.runs.run`), or read from a saved run:
``--load DIR/SECTION.json`` (what ``--save DIR`` writes: the result with its date, commit and machine) or
``--load SECTION=FILE`` (bare ``--json`` output; its date is the file's, the machine this one). Each becomes a
block of the file: the section's title and lead (its module docstring's first paragraph), one line of date,
kinrig commit and machine, its table (the module's ``table``). Blocks of the sections not given are kept,
and so is everything above the first block (the file's own prose); the file is written atomically once every
run has succeeded.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import re
import sys
from pathlib import Path
from types import ModuleType

from bench import SECTIONS
from bench.characters import ROOT
from bench.runs import Record, RunError, machine, run
from kinrig.io.atomic import write_text_atomic

DEFAULT_OUT = ROOT / "docs" / "benchmarks.md"
BLOCK = re.compile(r"<!-- bench:(\w+) -->\n.*?<!-- /bench:\1 -->\n", re.DOTALL)
HEADER = """# Benchmarks

Written by `tools/bench.py report` from each benchmark's `--json` output (the blocks below; the text above
them is kept when it rewrites them). Each benchmark measures kinrig beside a peer in the same run (mink,
MuJoCo's native skin, the bare Dynamixel SDK, an inline viewer loop, rendering), and each table names the
date, the kinrig commit and the machine of its run. On a shared machine absolute figures move by tens of
percent from run to run, with the load; the ratio of two things timed in the same minutes holds far better.
**The ratios are the goal**; the absolute figures describe the machine on that day.

- `tools/bench.py SECTION [--json] [...]` runs one benchmark (`tools/bench.py SECTION --help`).
- `tools/bench.py report [SECTION ...]` runs them and rewrites their tables here (`--save DIR` keeps the
  runs, `--load` reads them back).
- `tools/bench.py compare SECTION --base REV_OR_PATH [--rounds N] [-- ARGS]` measures before and after in one
  run: the section from each checkout in turn (`PYTHONPATH` set to each; the benchmark code is this
  checkout's unless `--harness each`), alternating which goes first, and prints each headline figure for
  both, with after / before. A refactor that keeps speed shows the same ratios to the peer on both sides
  and after / before within the spread of the rounds.

"""


def section_module(name: str) -> ModuleType:
    return importlib.import_module(f"bench.{name}")


def markdown(docstring: str) -> str:
    """reStructuredText literals and roles (``x``, :func:`x`) as markdown code."""
    return re.sub(r":\w+:`~?([^`]+)`", r"`\1`", docstring.replace("``", "`"))


def block(record: Record) -> str:
    module = section_module(record.section)
    lead = markdown(" ".join((module.__doc__ or record.section).split("\n\n")[0].split()))
    title, _, lead = lead.partition(": ")
    if not lead.startswith("kinrig"):  # kinrig is written in lower case
        lead = lead[:1].upper() + lead[1:]
    table = module.table(record.result).markdown()
    return (
        f"<!-- bench:{record.section} -->\n## {title}\n\n{lead}\n\n*{record.line()}*\n\n{table}\n"
        f"<!-- /bench:{record.section} -->\n"
    )


def merge(existing: str, blocks: dict[str, str]) -> str:
    """The file's prose, then every section's block in SECTIONS order (new ones replacing old ones)."""
    kept = {m.group(1): m.group(0) for m in BLOCK.finditer(existing)}
    first = BLOCK.search(existing)
    header = existing[: first.start()] if first else (existing or HEADER)
    merged = kept | blocks
    return header.rstrip("\n") + "\n\n" + "\n".join(merged[name] for name in SECTIONS if name in merged)


def load(spec: str) -> Record:
    """A saved run (``--save``'s file) or ``SECTION=FILE`` of bare ``--json`` output."""
    section, _, name = spec.rpartition("=") if "=" in spec else ("", "", spec)
    path = Path(name)
    try:
        text = path.read_text(encoding="utf-8")
        if not section:
            return Record.from_json(text)
        mtime = datetime.datetime.fromtimestamp(path.stat().st_mtime).strftime("%Y-%m-%d %H:%M")
        return Record(section, [], json.loads(text), date=mtime, machine=machine())
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"report: --load {spec}: not a saved run or --json output ({error})") from None


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py report", description=__doc__.split("\n\n")[0])
    parser.add_argument("sections", nargs="*", metavar="SECTION", help=f"of {', '.join(SECTIONS)} (default all)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the markdown file (default docs/benchmarks.md)")
    parser.add_argument("--save", type=Path, metavar="DIR", help="also write each run to DIR/SECTION.json")
    parser.add_argument("--load", action="append", default=[], metavar="FILE", help="a saved run, or SECTION=FILE")
    args = parser.parse_args(argv)
    for name in args.sections + [spec.rpartition("=")[0] for spec in args.load if "=" in spec]:
        if name not in SECTIONS:
            print(f"report: no benchmark named {name!r} (one of {', '.join(SECTIONS)})", file=sys.stderr)
            return 2
    try:
        loaded = [load(spec) for spec in args.load]
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    for record in loaded:
        if record.section not in SECTIONS:
            print(f"report: --load: unknown section {record.section!r}", file=sys.stderr)
            return 2
    records = {record.section: record for record in loaded}
    for name in args.sections or ([] if loaded else list(SECTIONS)):
        print(f"report: running {name} …", file=sys.stderr, flush=True)
        try:
            records[name] = run(name, [])
        except RunError as error:
            print(f"report: {error}; {args.out} left as it was", file=sys.stderr)
            return 1
        if args.save:
            args.save.mkdir(parents=True, exist_ok=True)
            write_text_atomic(args.save / f"{name}.json", records[name].to_json() + "\n")
    existing = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
    write_text_atomic(args.out, merge(existing, {name: block(r) for name, r in records.items()}))
    print(f"report: wrote {', '.join(records)} to {args.out}", file=sys.stderr)
    return 0
