"""Progress on stderr (no dependency: it is a dozen lines).

On a terminal: one line redrawn in place, ``label [####    ] k/total 1.2s``, at most ten times a second.
Elsewhere (a log, CI output, a pipe) carriage returns would pile up into one endless line, so it prints a few
plain lines instead: one at the start, one at each quarter, one at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")

#: Fractions of the total at which a non-terminal gets a line (besides the start).
PLAIN_MARKS = (0.25, 0.5, 0.75, 1.0)


def progress(
    items: Iterable[T], total: int, label: str, enabled: bool = True, stream: TextIO | None = None
) -> Iterator[T]:
    """Yield ``items``, reporting progress on ``stream`` (default stderr) as above."""
    stream = stream if stream is not None else sys.stderr
    start = last = time.monotonic()
    terminal = enabled and stream.isatty()
    marks = [max(1, round(mark * total)) for mark in PLAIN_MARKS]
    if enabled and not terminal:
        print(f"{label}: 0/{total}", file=stream, flush=True)
    for done, item in enumerate(items, start=1):
        yield item
        if not enabled:
            continue
        now = time.monotonic()
        if terminal and (now - last > 0.1 or done == total):
            last = now
            stream.write(f"\r{bar(label, done, total, now - start)}")
            if done == total:
                stream.write("\n")
            stream.flush()
        elif not terminal and done in marks:
            print(
                f"{label}: {done}/{total} ({100 * done // max(total, 1)} %) {now - start:.1f}s", file=stream, flush=True
            )


def bar(label: str, done: int, total: int, elapsed: float) -> str:
    """The terminal's progress line: ``label [####    ] done/total 1.2s``."""
    filled = int(30 * done / max(total, 1))
    return f"{label} [{'#' * filled}{' ' * (30 - filled)}] {done}/{total} {elapsed:5.1f}s"
