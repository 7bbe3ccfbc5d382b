"""Waiting in tests: on a condition, with a deadline, never a fixed sleep (a loaded machine is slow, not wrong)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import pytest

T = TypeVar("T")


def until(condition: Callable[[], T], what: str, timeout: float = 20.0, poll: float = 0.01) -> T:
    """Poll ``condition`` until it returns something true (which is returned); fail naming ``what`` when
    ``timeout`` seconds pass first."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(poll)
