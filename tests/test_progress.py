"""Progress: redrawn in place on a terminal, a few plain lines anywhere else (logs, CI, pipes)."""

from __future__ import annotations

import io
import os
import pty
import select
import time

from kinrig.io.progress import progress


def test_non_terminal_gets_start_quarters_and_end_as_plain_lines() -> None:
    stream = io.StringIO()
    assert list(progress(range(200), 200, "rendering", stream=stream)) == list(range(200))
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert [line.split(" (")[0] for line in lines] == [
        "rendering: 0/200",
        "rendering: 50/200",
        "rendering: 100/200",
        "rendering: 150/200",
        "rendering: 200/200",
    ]
    assert lines[-1].startswith("rendering: 200/200 (100 %)")


def test_non_terminal_with_few_items_prints_each_mark_once() -> None:
    stream = io.StringIO()
    list(progress(range(3), 3, "x", stream=stream))
    assert [line.split(" (")[0] for line in stream.getvalue().splitlines()] == ["x: 0/3", "x: 1/3", "x: 2/3", "x: 3/3"]


def test_disabled_prints_nothing() -> None:
    stream = io.StringIO()
    assert list(progress(iter("abc"), 3, "x", enabled=False, stream=stream)) == ["a", "b", "c"]
    assert stream.getvalue() == ""


def test_terminal_redraws_one_line_with_carriage_returns() -> None:
    leader, follower = pty.openpty()
    try:
        with open(follower, "w", closefd=False) as stream:
            list(progress(range(50), 50, "solving", stream=stream))
        output = ""
        deadline = time.monotonic() + 5.0
        while "\r\n" not in output and time.monotonic() < deadline:  # a pty may hand it over in pieces
            if select.select([leader], [], [], 0.1)[0]:
                output += os.read(leader, 65536).decode()
    finally:
        os.close(leader)
        os.close(follower)
    assert output.startswith("\rsolving [") and output.count("\r\n") == 1  # one line, ended once
    assert "solving [" + "#" * 30 + "] 50/50" in output
