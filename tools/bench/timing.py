"""The timers every benchmark uses: repeated runs, fastest per case, mean per call, loop rate.

Noise from other processes on a shared machine only ever adds time, so a run's *fastest* time is the estimate
of what the code costs (:attr:`Runs.best`); :attr:`Runs.median` is there for the stages whose spread is the
point. The garbage collector is paused while a timed call runs, so that a collection started by earlier
allocations does not land in one solver's figure and not in its peer's.
"""

from __future__ import annotations

import contextlib
import gc
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")
C = TypeVar("C")


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The garbage collector off inside the block (and back on after it, whatever happens)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


@dataclass(frozen=True)
class Runs(Generic[T]):
    """Seconds of each run of one call, and the last run's result."""

    times: list[float]
    result: T

    @property
    def best(self) -> float:
        return min(self.times)

    @property
    def median(self) -> float:
        return statistics.median(self.times)


def repeat(call: Callable[[], T], count: int, budget_s: float | None = None) -> Runs[T]:
    """``call()`` run ``count`` times (at least once), each timed with the collector paused; fewer runs once
    their total passes ``budget_s`` seconds (a slow peer gets a best of fewer, not an hour)."""
    times: list[float] = []
    result: T
    for _ in range(max(count, 1)):
        with gc_paused():
            start = time.perf_counter()
            result = call()
            times.append(time.perf_counter() - start)
        if budget_s is not None and sum(times) > budget_s:
            break
    return Runs(times, result)


def fastest_per_case(solve: Callable[[C], T], cases: Sequence[C], rounds: int) -> tuple[np.ndarray, list[T]]:
    """(fastest seconds of each case over ``rounds`` rounds, each case's result): every round solves every case
    in turn, so that a burst of load hits one round of many cases rather than every round of one case."""
    best = np.full(len(cases), np.inf)
    results: dict[int, T] = {}
    with gc_paused():
        for _ in range(max(rounds, 1)):
            for c, case in enumerate(cases):
                start = time.perf_counter()
                results[c] = solve(case)
                best[c] = min(best[c], time.perf_counter() - start)
    return best, [results[c] for c in range(len(cases))]


def mean_per_call(step: Callable[[T], object], items: Sequence[T], count: int) -> float:
    """Mean seconds of ``step(item)`` over ``count`` calls cycling through ``items``."""
    start = time.perf_counter()
    for i in range(count):
        step(items[i % len(items)])
    return (time.perf_counter() - start) / count


def loop_rate(step: Callable[[float], object], seconds: float) -> float:
    """Calls per second of ``step(t)`` run back to back for ``seconds`` (``t``: seconds since the start)."""
    calls, start = 0, time.perf_counter()
    while (now := time.perf_counter()) - start < seconds:
        step(now - start)
        calls += 1
    return calls / (time.perf_counter() - start)
