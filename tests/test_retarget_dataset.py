"""Retargeting many captures at once (``kinrig retarget MOTION… -o OUTDIR``), and a long capture's memory."""

from __future__ import annotations

import csv
import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest
from test_bvh import MOTION, PYBVH, WALK, needs_motion

from kinrig.cli import main
from kinrig.core.mjcf import build_model
from kinrig.io.bundle import load_bundle
from kinrig.io.bvh import read_bvh
from kinrig.io.clip import read_clip
from kinrig.io.paths import default_bundle
from kinrig.retarget import retarget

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


#: runs its arguments as a child and prints the child's peak resident memory (kB) last, on stderr
LAUNCHER = """import os, subprocess, sys
child = subprocess.Popen(sys.argv[1:])
_, status, usage = os.wait4(child.pid, 0)
print(f"peak_kb {usage.ru_maxrss}", file=sys.stderr)
sys.exit(os.waitstatus_to_exitcode(status))
"""


def peak_mb(command: list[str], log: Path) -> tuple[int, float, str]:
    """(exit status, peak resident memory in MB, output) of ``command``. Linux keeps a process's ``ru_maxrss``
    across exec, so a child forked from this (large, long-running) test process starts out with this process's
    memory counted: the command runs under a small launcher instead, which reports its child's own."""
    with log.open("w") as out:
        done = subprocess.run([sys.executable, "-c", LAUNCHER, *command], stdout=out, stderr=subprocess.STDOUT)
    text = log.read_text()
    peak = int(text.rstrip().rsplit("peak_kb ", 1)[1])
    return done.returncode, peak / 1024, text  # ru_maxrss: kB on Linux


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


def retarget_cli(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    status = main(["retarget", *map(str, args)])
    out = capsys.readouterr()
    return status, out.out, out.err


def summary(outdir: Path) -> list[dict[str, str]]:
    with (outdir / "summary.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def clip_frames(path: Path) -> int:
    return read_clip(path, MODEL).num_frames


MODEL = build_model(load_bundle(default_bundle()), mesh=False)
#: every shared capture, by its clip's path below OUTDIR (the folder form keeps the subfolders)
SHARED = {bvh.relative_to(MOTION).with_suffix(".csv").as_posix(): bvh for bvh in sorted(MOTION.rglob("*.bvh"))}
FRAMES = 12  # --frames 0:12 keeps each test short


@needs_motion
def test_a_folder_retargets_with_two_jobs_resumes_and_is_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "clips"
    status, stdout, stderr = retarget_cli(capsys, MOTION, "-o", out, "--jobs", "2", "--frames", f"0:{FRAMES}")
    assert status == 0, stderr
    assert len(SHARED) >= 5 and "cmu_131/131_03.csv" in SHARED
    rows = summary(out)
    assert [r["clip"] for r in rows] == list(SHARED)  # one row per capture, in input order
    for row in rows:
        bvh = read_bvh(SHARED[row["clip"]])
        assert row["status"] == "ok" and row["motion"] == str(SHARED[row["clip"]])
        assert int(row["frames"]) == FRAMES == clip_frames(out / row["clip"])
        assert int(row["source_frames"]) == bvh.num_frames
        assert float(row["fps"]) == pytest.approx(bvh.fps, rel=1e-5)
        assert float(row["seconds"]) == pytest.approx((FRAMES - 1) / bvh.fps, rel=1e-5)
        assert 0 <= float(row["handle_median_pct"]) <= float(row["handle_max_pct"]) < 10
        assert float(row["hand_L_max_pct"]) <= float(row["handle_max_pct"])
    assert "2 jobs" in stdout and f"{len(SHARED)} written" in stdout
    assert sum(line.startswith("[") for line in stdout.splitlines()) == len(SHARED)  # a line per clip
    # a second run skips every clip and keeps the summary's figures
    times = {name: (out / name).stat().st_mtime_ns for name in SHARED}
    status, stdout, _ = retarget_cli(capsys, MOTION, "-o", out, "--jobs", "2", "--frames", f"0:{FRAMES}")
    assert status == 0 and f"{len(SHARED)} skipped" in stdout
    assert times == {name: (out / name).stat().st_mtime_ns for name in SHARED}
    again = summary(out)
    assert [r["status"] for r in again] == ["skipped"] * len(SHARED)
    assert [r["frames"] for r in again] == [r["frames"] for r in rows]
    # a clip older than its capture is redone, the others still skipped
    stale = "cmu_12_01_walk.csv"
    os.utime(out / stale, (0, 0))
    status, stdout, _ = retarget_cli(capsys, MOTION, "-o", out, "--frames", f"0:{FRAMES}", "--jobs", "1")
    assert status == 0 and "1 written" in stdout
    assert {r["clip"]: r["status"] for r in summary(out)}[stale] == "ok"
    # --force redoes them all
    status, stdout, _ = retarget_cli(capsys, MOTION, "-o", out, "--jobs", "2", "--frames", f"0:{FRAMES}", "--force")
    assert status == 0 and f"{len(SHARED)} written" in stdout
    assert all((out / name).stat().st_mtime_ns > times[name] for name in SHARED)


@needs_motion
def test_broken_captures_are_one_line_each_and_the_others_are_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "motion"
    folder.mkdir()
    (folder / "walk.take2.bvh").symlink_to(WALK)  # dots in a name are kept
    (folder / "fixture.bvh").symlink_to(PYBVH)
    text = WALK.read_text()
    (folder / "cut.bvh").write_text(text[: text.rindex("\n", 0, len(text) // 2) + 1])  # half its frames
    (folder / "empty.bvh").write_text("")
    out = tmp_path / "clips"
    status, stdout, stderr = retarget_cli(capsys, folder, "-o", out, "--jobs", "2", "--frames", f"0:{FRAMES}")
    assert status == 2  # the number of captures that failed
    errors = stderr.splitlines()
    assert len(errors) == 2 and all(line.startswith("kinrig: error: ") for line in errors)
    assert any(f"{folder / 'cut.bvh'}:" in line and "frame lines follow" in line for line in errors)
    assert any(f"{folder / 'empty.bvh'}:" in line for line in errors)
    assert sorted(p.name for p in out.iterdir()) == ["fixture.csv", "summary.csv", "walk.take2.csv"]  # no temporaries
    assert clip_frames(out / "walk.take2.csv") == clip_frames(out / "fixture.csv") == FRAMES
    rows = {r["clip"]: r for r in summary(out)}
    assert [rows[n]["status"] for n in ("cut.csv", "empty.csv", "fixture.csv", "walk.take2.csv")] == [
        "failed",
        "failed",
        "ok",
        "ok",
    ]
    assert "frame lines follow" in rows["cut.csv"]["error"] and rows["cut.csv"]["frames"] == ""
    assert "1 failed" not in stdout and "2 failed" in stdout


@needs_motion
def test_glob_and_files_with_the_rig_last(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "clips"
    pattern = str(MOTION / "cmu_131" / "*.bvh")
    status, stdout, stderr = retarget_cli(
        capsys, pattern, WALK, default_bundle(), "-o", out, "--jobs", "2", "--frames", "1:9", "--in-place", "--quiet"
    )
    assert status == 0, stderr
    names = ["131_01.csv", "131_02.csv", "131_03.csv", "cmu_12_01_walk.csv"]
    assert [r["clip"] for r in summary(out)] == names
    assert sorted(p.name for p in out.iterdir()) == [*names, "summary.csv"]
    clip = read_clip(out / "131_02.csv", MODEL)
    assert clip.num_frames == 8 and clip.root is None and clip.character == "critter"  # the options reach the workers
    assert stdout.count("\n") == 1  # --quiet: the one line at the end
    # a pattern matching nothing, a folder without captures, two captures for one clip: one line, nothing written
    (tmp_path / "empty").mkdir()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "cmu_12_01_walk.bvh").symlink_to(PYBVH)  # another capture, the same name
    cases: list[tuple[list[str | Path], str]] = [
        ([str(MOTION / "*.nothing.bvh")], "no .bvh file matches"),
        ([tmp_path / "empty"], "no .bvh files in the folder"),
        ([WALK, tmp_path / "other" / "cmu_12_01_walk.bvh"], "would both write"),
        ([WALK, PYBVH], "not a folder"),  # -o fresh.csv
    ]
    for args, message in cases:
        fresh = tmp_path / ("fresh.csv" if message == "not a folder" else "fresh")
        status, stdout, stderr = retarget_cli(capsys, *args, "-o", fresh)
        assert status == 2 and message in stderr and len(stderr.splitlines()) == 1
        assert not fresh.exists()


@needs_motion
def test_the_one_file_form_is_as_before(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "walk.csv"
    status, stdout, _ = retarget_cli(capsys, WALK, "-o", out, "--frames", "0:30")
    assert status == 0
    rig = load_bundle(default_bundle())
    motion = read_bvh(WALK)
    expected = retarget(rig, motion, frames=slice(0, 30)).clip(MODEL, character=default_bundle()).text()
    assert out.read_text() == expected
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.csv"]  # no summary
    assert stdout.splitlines()[-1].startswith(f"kinrig retarget: wrote {out} (30 frames at 120 fps); handle error")
    assert "  handle hand_L (" in stdout
    # an existing folder as -o takes the one capture into it, with its summary
    status, stdout, _ = retarget_cli(capsys, WALK, default_bundle(), "-o", tmp_path, "--frames", "0:30")
    assert status == 0 and (tmp_path / "cmu_12_01_walk.csv").read_text() == expected
    assert [r["clip"] for r in summary(tmp_path)] == ["cmu_12_01_walk.csv"]


def run_on_terminal(command: list[str]) -> str:
    """What ``command`` writes to its stdout and stderr when both are a terminal (a pty)."""
    leader, follower = pty.openpty()
    child = subprocess.Popen(command, stdout=follower, stderr=follower, stdin=subprocess.DEVNULL)
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    assert child.wait() == 0
    return b"".join(chunks).decode()


@needs_motion
def test_a_bar_on_a_terminal_plain_lines_elsewhere(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "kinrig", "retarget", str(WALK), str(PYBVH), "--frames", "0:5", "--jobs", "1"]
    shown = run_on_terminal([*command, "-o", str(tmp_path / "a")])
    lines = shown.replace("\r\n", "\n").split("\n")
    assert lines[0].startswith(f"retarget [{' ' * 30}] 0/2 ")  # the bar at once, then each clip's line over it
    assert "s\r\x1b[K[1/2] cmu_12_01_walk.csv: 5 frames at 120 fps in " in lines[0]
    assert (
        lines[1].startswith(f"retarget [{'#' * 15}{' ' * 15}] 1/2 ") and "\r\x1b[K[2/2] pybvh_example.csv" in lines[1]
    )
    assert lines[2].startswith(f"retarget [{'#' * 30}] 2/2 ") and lines[3].startswith("kinrig retarget: 2 captures")
    piped = subprocess.run([*command, "-o", str(tmp_path / "b")], capture_output=True, text=True, check=True)
    assert "\r" not in piped.stdout + piped.stderr and "retarget [" not in piped.stderr
    assert [line[:5] for line in piped.stdout.splitlines()] == ["[1/2]", "[2/2]", "kinri"]
