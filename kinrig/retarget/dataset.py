"""Retargeting a dataset: many BVH captures onto one rig, in parallel processes, resumable, with a summary.

    kinrig retarget motion/ -o clips/ --jobs 2      # every .bvh under motion/ → clips/<same path>.csv

**Inputs** (:func:`find_motions`): BVH files, folders (every ``*.bvh`` below them, subfolders included) and glob
patterns (``'motion/**/*.bvh'``, for shells that do not expand them). Each capture's clip is
``OUTDIR/<its path below the folder or the pattern's fixed part>.csv`` (a file named directly: ``OUTDIR/<stem>.csv``);
two captures that would write the same clip are refused before anything runs.

**Resumable**: a clip that exists and is newer than its BVH file is skipped (``force`` redoes it). The check
reads only the two files' modification times: after changing the rig or the options, ``--force``.

**Workers** (:func:`run`): ``jobs`` processes of the ``spawn`` context (never ``fork``: MuJoCo and BLAS keep
threads), each loading the rig and building its models once (:class:`Worker`); clips are handed out largest
BVH file first, so the last to finish is a short one. Each worker writes its clips itself, atomically
(:func:`kinrig.io.clip.Clip.write`), and sends back only the clip's summary row. With one job everything runs
in this process. A capture that fails (a bad file, a handle the capture lacks, anything raised) is one
:class:`Outcome` with a one-line message; the others go on.

**Summary** (:func:`write_summary`): ``OUTDIR/summary.csv``, one row per capture of the run in input order:
``clip`` (the clip's path below OUTDIR), ``motion`` (the BVH as found), ``status`` (``ok``, ``skipped``,
``failed``), ``error``, ``time_s`` (wall seconds of that retarget), then :func:`summary_row`'s columns. A skipped
clip keeps the figures of its row in the previous summary, if there is one.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import glob
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import mujoco
import numpy as np

from kinrig.core.errors import InputError, KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.rig import Rig
from kinrig.io.atomic import atomic_open
from kinrig.io.bvh import read_bvh
from kinrig.io.paths import default_bundle
from kinrig.io.progress import bar
from kinrig.io.rigs import load_rig
from kinrig.io.robot_rig import RobotRig, load_robot_rig
from kinrig.retarget import Retargeted, frame_range, ik_model, retarget
from kinrig.retarget.mapping import parse_map
from kinrig.retarget.robot import retarget_robot, robot_skeleton
from kinrig.retarget.solve import POSTURE, ROOT_SPAN_DEG

SUMMARY = "summary.csv"
#: the columns every summary row starts with (then :func:`summary_row`'s)
LEADING = ("clip", "motion", "status", "error", "time_s")
BVH_SUFFIX = ".bvh"
Row = dict[str, float | int | str]


@dataclass(frozen=True)
class Options:
    """What one retarget takes from the command line (picklable: it goes to the worker processes)."""

    config: Path | None = None  # the rig (None: the bundled critter)
    map: str | None = None
    limb_weight: float = 0.0
    scale: float | None = None
    fps: float | None = None
    frames: str | None = None  # 'A:B'
    in_place: bool = False
    posture: float = POSTURE
    root_span: float | None = ROOT_SPAN_DEG
    handles: str | None = None  # a robot's handle bodies, 'BODY,BODY'
    contacts: bool = True
    ground: float | None = None
    max_speed: float | dict[str, float] | None = None  # deg/s, for the report's speed excess
    limits: Path | None = None  # a joint info file for the rig (a glTF has none of its own)

    @property
    def rig_path(self) -> Path:
        return self.config or default_bundle()


class Worker:
    """The rig and its models, loaded once; :meth:`retarget` one capture after another."""

    def __init__(self, options: Options) -> None:
        self.options = options
        self.robot: RobotRig | None = None
        self.model: mujoco.MjModel  # what the clip names
        self.ik: mujoco.MjModel  # what IK solves on
        if options.rig_path.suffix.lower() == ".xml":  # a robot's MuJoCo model, loaded as it is
            handles = [n.strip() for n in options.handles.split(",") if n.strip()] if options.handles else None
            self.robot = load_robot_rig(options.rig_path, handles, shapes=False)  # the meshes only slow IK down
            self.model = self.ik = self.robot.model
            return
        self.rig: Rig = load_rig(options.rig_path, options.limits)
        self.model = build_model(self.rig, mesh=False)
        self.ik = ik_model(self.rig, options.root_span)

    def retarget(self, path: Path) -> Retargeted:
        """The capture at ``path`` retargeted with the options (KinrigError on bad input)."""
        o = self.options
        motion = read_bvh(path)
        common: dict[str, Any] = dict(  # what rigs and robots take alike
            limb_weight=o.limb_weight,
            scale=o.scale,
            fps=o.fps,
            frames=frame_range(o.frames, motion.num_frames),
            in_place=o.in_place,
            posture=o.posture,
            contacts=o.contacts,
            ground=o.ground,
            max_speed=o.max_speed,
        )
        if self.robot is not None:
            rig = self.robot
            skeleton = robot_skeleton(rig.robot, rig.found, rig.model)
            return retarget_robot(rig, motion, mapping=parse_map(o.map, skeleton, motion), **common)
        mapping = parse_map(o.map, self.rig, motion)
        return retarget(self.rig, motion, mapping=mapping, root_span=o.root_span, model=self.ik, **common)

    def write(self, result: Retargeted, output: Path) -> None:
        """Write ``result`` as a clip at ``output``, atomically."""
        result.clip(self.model, character=self.options.rig_path).write(output)

    def job(self, job: Job) -> Outcome:
        """Retarget and write one capture; any failure is the outcome's one-line message."""
        start = time.perf_counter()
        try:
            result = self.retarget(job.motion)
            self.write(result, job.output)
        except Exception as err:  # one bad capture must not stop the others
            return Outcome(job, "failed", error=one_line(job.motion, err), time_s=time.perf_counter() - start)
        return Outcome(job, "ok", summary_row(result), time_s=time.perf_counter() - start)


def summary_row(result: Retargeted) -> Row:
    """A retargeted clip's figures as one flat row (the columns of ``summary.csv`` after :data:`LEADING`):
    ``frames``, ``fps``, ``seconds`` (the clip's duration, last frame's time), ``source_frames``,
    ``source_fps``, ``scale``; the quality report (:class:`~kinrig.retarget.solve.Quality`): ``not_converged``,
    ``capped``, ``capture_jumps``, ``max_change_deg``, ``max_change_smooth_deg``; handle errors as % of the
    character's size, of the worst handle (``handle_median_pct``, ``handle_max_pct``,
    ``handle_max_reachable_pct``) and of each handle (``<handle>_median_pct``, ``<handle>_max_pct``,
    ``<handle>_max_reachable_pct``, and ``<handle>_reachable``, the fraction of frames within reach); then the
    artifact metrics (:meth:`Retargeted.metrics <kinrig.retarget.Retargeted.metrics>`). Every
    figure a retarget reports belongs here, so that it lands in the summary."""
    q = result.quality
    row: Row = {
        "frames": q.frames,
        "fps": result.fps,
        "seconds": float(result.times[-1]),
        "source_frames": result.motion.num_frames,
        "source_fps": result.motion.fps,
        "scale": result.alignment.scale,
        "not_converged": q.not_converged,
        "capped": q.capped,
        "capture_jumps": q.capture_jumps,
        "max_change_deg": q.max_change_deg,
        "max_change_smooth_deg": q.max_change_smooth_deg,
        "handle_median_pct": 100 * float(q.median.max()),
        "handle_max_pct": 100 * float(q.max.max()),
        "handle_max_reachable_pct": _largest(100 * q.max_reachable),
    }
    for h, label in enumerate(q.labels):
        name = label.split(" (")[0].replace(" ", "_")  # 'hand_L (14)' → hand_L, 'joint 4' → joint_4
        row[f"{name}_median_pct"] = 100 * float(q.median[h])
        row[f"{name}_max_pct"] = 100 * float(q.max[h])
        row[f"{name}_max_reachable_pct"] = 100 * float(q.max_reachable[h])
        row[f"{name}_reachable"] = float(q.reachable[h])
    row.update(result.metrics())  # the artifacts (kinrig.retarget.artifacts), where the retarget measured them
    return row


def _largest(values: np.ndarray) -> float:
    """The largest of ``values`` that is a number (nan if none is)."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def one_line(path: Path, err: BaseException) -> str:
    """``err`` as one line naming the capture: an InputError names its file and line itself."""
    text = " ".join(str(err).split()) or type(err).__name__
    if isinstance(err, InputError) and err.path == path:
        return text
    return f"{path}: {text}" if isinstance(err, KinrigError) else f"{path}: {type(err).__name__}: {text}"


@dataclass(frozen=True)
class Job:
    """One capture: the BVH ``motion``, its clip ``output`` and that clip's path ``name`` below OUTDIR."""

    motion: Path
    output: Path
    name: str


@dataclass
class Outcome:
    """What became of one job: ``status`` ok, skipped or failed (``error`` one line), its summary ``row``."""

    job: Job
    status: str
    row: Row = field(default_factory=dict)
    error: str = ""
    time_s: float = 0.0

    def summary(self) -> Row:
        """The job's row of ``summary.csv`` (module docstring)."""
        time_s: float | str = round(self.time_s, 3) if self.status != "skipped" else ""
        own: Row = {"clip": self.job.name, "motion": str(self.job.motion), "status": self.status, "error": self.error}
        return {**own, "time_s": time_s, **self.row}


def is_pattern(text: str) -> bool:
    return glob.has_magic(text)


def find_motions(inputs: Sequence[str], outdir: Path) -> list[Job]:
    """The jobs for ``inputs`` (files, folders, glob patterns: module docstring), in input order, each capture
    once; KinrigError for a folder or pattern without BVH files, or two captures writing the same clip."""
    found: list[tuple[Path, Path]] = []  # (BVH, its path below the folder or the pattern's fixed part)
    for text in inputs:
        path = Path(text)
        if is_pattern(text):
            base = Path(*_fixed_parts(path.parts))
            matches = sorted(Path(m) for m in glob.glob(text, recursive=True) if m.lower().endswith(BVH_SUFFIX))
            if not matches:
                raise KinrigError(f"{text}: no {BVH_SUFFIX} file matches")
            found += [(m, m.relative_to(base)) for m in matches if m.is_file()]
        elif path.is_dir():
            matches = sorted(m for m in path.rglob("*") if m.suffix.lower() == BVH_SUFFIX and m.is_file())
            if not matches:
                raise KinrigError(f"{path}: no {BVH_SUFFIX} files in the folder")
            found += [(m, m.relative_to(path)) for m in matches]
        else:
            found.append((path, Path(path.name)))
    jobs: list[Job] = []
    seen: set[Path] = set()  # the BVH files, resolved
    owners: dict[str, Path] = {}  # clip → its BVH
    for motion, relative in found:
        key = motion.resolve()
        if key in seen:
            continue
        name = relative.with_name(relative.stem + ".csv").as_posix()  # walk.take2.bvh → walk.take2.csv
        if name in owners:
            raise KinrigError(f"{owners[name]} and {motion} would both write {outdir / name}: retarget them separately")
        seen.add(key)
        owners[name] = motion
        jobs.append(Job(motion, outdir / name, name))
    return jobs


def _fixed_parts(parts: Sequence[str]) -> Iterator[str]:
    """The leading parts of a glob pattern's path without wildcards (where its matches' paths are taken from)."""
    for part in parts[:-1]:
        if is_pattern(part):
            return
        yield part


def up_to_date(job: Job) -> bool:
    """Whether the job's clip exists and is newer than its BVH file."""
    try:
        return job.output.stat().st_mtime > job.motion.stat().st_mtime
    except OSError:
        return False


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_WORKER: Worker | None = None


def _start_worker(options: Options) -> None:
    global _WORKER
    _WORKER = Worker(options)


def _run_job(job: Job) -> Outcome:
    assert _WORKER is not None, "the worker process was not started with _start_worker"
    return _WORKER.job(job)


def run(
    jobs: Sequence[Job],
    options: Options,
    workers: int,
    force: bool = False,
    report: Callable[[Outcome], None] | None = None,
    pool: concurrent.futures.Executor | None = None,
) -> list[Outcome]:
    """Retarget every job (module docstring) in ``workers`` processes (or in ``pool``, one of :func:`worker_pool`,
    kept for another run); ``report`` is called with each outcome as it comes (skipped ones first). Returns the
    outcomes in the jobs' order."""
    outcomes: dict[int, Outcome] = {}
    todo = []
    for i, job in enumerate(jobs):
        if not force and up_to_date(job):
            outcomes[i] = Outcome(job, "skipped")
            if report:
                report(outcomes[i])
        else:
            todo.append(i)
    todo.sort(key=lambda i: -_size(jobs[i].motion))  # the largest first: the last to finish is a short one
    if pool is None and (workers <= 1 or len(todo) <= 1):
        worker = Worker(options) if todo else None
        for i in todo:
            assert worker is not None
            outcomes[i] = worker.job(jobs[i])
            if report:
                report(outcomes[i])
    elif todo:
        with contextlib.ExitStack() as stack:
            if pool is None:
                pool = stack.enter_context(worker_pool(options, min(workers, len(todo))))
            futures = {pool.submit(_run_job, jobs[i]): i for i in todo}
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                try:
                    outcomes[i] = future.result()
                except Exception as err:  # the worker died (killed, out of memory) or could not start
                    outcomes[i] = Outcome(jobs[i], "failed", error=one_line(jobs[i].motion, err))
                if report:
                    report(outcomes[i])
    return [outcomes[i] for i in range(len(jobs))]


def worker_pool(options: Options, workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """``workers`` processes of the spawn context, each with its :class:`Worker` (module docstring)."""
    context = multiprocessing.get_context("spawn")
    return concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=context, initializer=_start_worker, initargs=(options,)
    )


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def previous_rows(path: Path) -> dict[str, Row]:
    """The rows of an earlier ``summary.csv`` by clip (none if it is missing or unreadable)."""
    try:
        with path.open(newline="") as handle:
            return {row["clip"]: dict(row) for row in csv.DictReader(handle) if row.get("clip")}
    except (OSError, UnicodeDecodeError, csv.Error, KeyError):
        return {}


def write_summary(path: Path, outcomes: Sequence[Outcome], previous: dict[str, Row] | None = None) -> None:
    """``summary.csv`` (module docstring) at ``path``, atomically; ``previous`` the earlier rows by clip."""
    rows = []
    for outcome in outcomes:
        row = outcome.summary()
        if outcome.status == "skipped" and previous and outcome.job.name in previous:
            before = {k: v for k, v in previous[outcome.job.name].items() if k not in LEADING and v not in ("", None)}
            row = {**row, **before}
        rows.append(row)
    columns = list(LEADING)
    for row in rows:
        columns += [key for key in row if key not in columns]
    with atomic_open(path, "w") as handle:
        writer = csv.DictWriter(handle, columns, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(v) for k, v in row.items()})


def _cell(value: float | int | str) -> str:
    return format(value, ".6g") if isinstance(value, float) else str(value)


class Progress:
    """A line per clip on ``out`` (a failed one: ``kinrig: error: …`` on ``bar``; ``quiet``: only those); on a
    terminal also an overall bar on ``bar`` (stderr), redrawn below them."""

    def __init__(self, total: int, quiet: bool = False, out: TextIO | None = None, bar: TextIO | None = None) -> None:
        self.total, self.done, self.start, self.quiet = total, 0, time.monotonic(), quiet
        self.out = out if out is not None else sys.stdout
        self.bar = bar if bar is not None else sys.stderr
        self.terminal = self.bar.isatty() and not quiet
        self.outcomes: list[Outcome] = []  # as they came
        if self.terminal:
            self.draw()  # 0/total, at once

    def __call__(self, outcome: Outcome) -> None:
        self.outcomes.append(outcome)
        self.done += 1
        if self.terminal:
            self.bar.write("\r\033[K")
            self.bar.flush()
        if outcome.status == "failed":  # the one line about a bad capture, as the CLI's errors are
            print(f"kinrig: error: [{self.done}/{self.total}] {outcome.error}", file=self.bar, flush=True)
        elif not self.quiet:
            print(f"[{self.done}/{self.total}] {clip_line(outcome)}", file=self.out, flush=True)
        if self.terminal:
            self.draw()

    def draw(self) -> None:
        self.bar.write(bar("retarget", self.done, self.total, time.monotonic() - self.start))
        self.bar.flush()

    def close(self) -> None:
        if self.terminal:
            self.bar.write("\n")
            self.bar.flush()


def clip_line(outcome: Outcome) -> str:
    """One line about a finished job."""
    job, row = outcome.job, outcome.row
    if outcome.status == "skipped":
        return f"{job.name}: skipped (newer than {job.motion}; --force redoes it)"
    if outcome.status == "failed":
        return f"{job.name}: failed: {outcome.error}"  # (Progress prints the error alone, on stderr)
    return (
        f"{job.name}: {row['frames']} frames at {row['fps']:g} fps in {outcome.time_s:.1f} s; handle error median "
        f"{row['handle_median_pct']:.3f} %, max {row['handle_max_pct']:.2f} % of size; {row['not_converged']} not "
        f"converged; largest joint change {row['max_change_deg']:.1f} deg a frame"
    )
