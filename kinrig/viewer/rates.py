"""Loop rates over a sliding window, so that the HUD shows the rate of what happens now (during a drag), not an
average over idle time: an idle loop's rate falls to 0 within one window."""

from __future__ import annotations

import threading
import time
from collections import deque


class RateMeter:
    """Events per second over the last ``span`` seconds: r = (n − 1) / (t_n − t_1) for the n ≥ 2 events
    t_1 ≤ … ≤ t_n in (now − span, now]; 0 with fewer. Thread-safe (one thread ticks, another reads)."""

    def __init__(self, span: float = 1.0) -> None:
        self.span = span
        self._times: deque[float] = deque()
        self._lock = threading.Lock()
        self.count = 0  # events ever

    def tick(self, now: float | None = None) -> None:
        now = time.perf_counter() if now is None else now
        with self._lock:
            self._times.append(now)
            self.count += 1
            self._drop(now)

    def _drop(self, now: float) -> None:
        while self._times and now - self._times[0] > self.span:
            self._times.popleft()

    def rate_at(self, now: float) -> float:
        with self._lock:
            self._drop(now)
            if len(self._times) < 2:
                return 0.0
            return (len(self._times) - 1) / max(self._times[-1] - self._times[0], 1e-9)

    @property
    def rate(self) -> float:
        return self.rate_at(time.perf_counter())
