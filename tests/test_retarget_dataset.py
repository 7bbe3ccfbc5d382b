"""Retargeting many captures at once (``kinrig retarget MOTION… -o OUTDIR``), and a long capture's memory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from test_bvh import WALK, needs_motion

#: the issue's bound on a 100,000-frame capture's peak resident memory
LONG_FRAMES, PEAK_MB = 100_000, 500


def long_capture(path: Path, frames: int) -> Path:
    """A BVH of ``frames`` frames: the walk's hierarchy, its frames after the first (the T-pose) repeated."""
    lines = WALK.read_text().splitlines()
    motion = next(n for n, line in enumerate(lines) if line.split()[:1] == ["MOTION"])
    walk = [line for line in lines[motion + 3 :] if line.strip()][1:]
    with path.open("w") as out:
        out.write("\n".join([*lines[: motion + 1], f"Frames: {frames}", lines[motion + 2]]) + "\n")
        for start in range(0, frames, len(walk)):
            out.write("\n".join(walk[: frames - start]) + "\n")
    return path


def peak_mb(command: list[str], log: Path) -> tuple[int, float, str]:
    """(exit status, peak resident memory in MB, stdout and stderr) of ``command`` run in a child process: its own
    ``ru_maxrss`` (``os.wait4``), not the largest of all this process's children."""
    with log.open("w") as out:
        child = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)  # reaped here: tell Popen
    return child.returncode, usage.ru_maxrss / 1024, log.read_text()  # ru_maxrss: kB on Linux


@needs_motion
def test_a_100000_frame_capture_retargets_in_under_500_mb(tmp_path: Path) -> None:
    bvh = long_capture(tmp_path / "long.bvh", LONG_FRAMES)
    out = tmp_path / "long.csv"
    command = [sys.executable, "-m", "kinrig", "retarget", str(bvh), "-o", str(out), "--quiet"]
    status, peak, log = peak_mb(command, tmp_path / "log.txt")
    assert status == 0, log
    assert f"({LONG_FRAMES} frames at 120 fps)" in log
    assert peak < PEAK_MB, f"peak resident memory {peak:.0f} MB"
    with out.open() as clip:
        assert sum(1 for line in clip if not line.startswith("#")) == LONG_FRAMES + 1  # the column names, the frames
