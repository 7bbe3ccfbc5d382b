"""One benchmark run in a subprocess, as a :class:`Record`: what ran, when, on what machine, on which kinrig.

The subprocess is ``python HARNESS/tools/bench.py SECTION --json ARGS`` with ``PYTHONPATH`` and
``$KINRIG_BENCH_TREE`` set to the checkout measured (kinrig is imported from there: :func:`kinrig_origin`
checks it, and :class:`bench.OneTree` keeps every submodule to it) and
``$KINRIG_COURSE_DATA`` set to the course bundles this process finds, so that every checkout, a temporary
export too, reads the same bundles. Its stderr passes through (progress, the viewer's banner).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from bench import TREE_VARIABLE
from bench.characters import ROOT
from kinrig.io.paths import COURSE_DATA_VARIABLE, find_course_data


class RunError(RuntimeError):
    """A benchmark subprocess failed, or imported kinrig from somewhere other than the checkout asked for."""


@dataclass
class Record:
    """One run: the section, its arguments, its ``--json`` result, and where and when it ran."""

    section: str
    argv: list[str]
    result: Any
    date: str = field(default_factory=lambda: datetime.datetime.now().strftime("%Y-%m-%d %H:%M"))
    machine: dict[str, str] = field(default_factory=lambda: machine())
    kinrig: str = ""

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> Record:
        fields = json.loads(text)
        return cls(**{k: fields[k] for k in ("section", "argv", "result", "date", "machine", "kinrig")})

    def line(self) -> str:
        """The date, kinrig commit, machine and command of the run, on one line."""
        command = " ".join(["tools/bench.py", self.section, "--json", *self.argv])
        return f"{self.date} · kinrig {self.kinrig or '(not recorded)'} · {self.machine_text()} · `{command}`"

    def machine_text(self) -> str:
        m = self.machine
        peer = f" · mink {m['mink']}" if m.get("mink") else ""
        return (
            f"{m['cpu']}, {m['cores']} cores, load {m['load']} · {m['os']} · Python {m['python']} · "
            f"mujoco {m['mujoco']} · numpy {m['numpy']}{peer}"
        )


def machine() -> dict[str, str]:
    """CPU model, cores, the 1-minute load average now, the OS, and the versions that set the figures."""
    try:
        system = platform.freedesktop_os_release()["PRETTY_NAME"]
    except (OSError, KeyError):
        system = f"{platform.system()} {platform.release()}"
    versions = {}
    for package in ("mujoco", "numpy", "mink"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = ""
    return {
        "cpu": cpu_model(),
        "cores": str(os.cpu_count()),
        "load": f"{os.getloadavg()[0]:.1f}",
        "os": system,
        "python": platform.python_version(),
        **versions,
    }


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(tree: Path) -> dict[str, str]:
    """This process's environment with kinrig imported from ``tree`` and the course bundles found here."""
    env = dict(os.environ, **{TREE_VARIABLE: str(tree)})
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    course = find_course_data()
    if course is not None:
        env[COURSE_DATA_VARIABLE] = str(course)
    return env


def kinrig_origin(tree: Path) -> Path:
    """The kinrig package a subprocess with :func:`environment` imports; RunError unless it is ``tree``'s."""
    probe = "import kinrig, pathlib; print(pathlib.Path(kinrig.__file__).resolve().parent)"
    found = subprocess.run(  # from "/": with -c the current folder comes first on sys.path, for a script not
        [sys.executable, "-c", probe], env=environment(tree), capture_output=True, text=True, check=False, cwd="/"
    )
    origin = Path(found.stdout.strip())
    if found.returncode != 0 or origin != (tree / "kinrig").resolve():
        raise RunError(f"{tree}: kinrig imports from {origin or found.stderr.strip()!s}, not from this checkout")
    return origin


def describe(tree: Path) -> str:
    """The tree's commit (``b910f7d``, ``+changes`` when its work tree differs), or its folder outside git."""

    def git(*args: str) -> str:
        done = subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True, check=False)
        return done.stdout.strip() if done.returncode == 0 else ""

    if git("rev-parse", "--show-toplevel") != str(tree.resolve()):
        exported = tree / ".bench-revision"  # written by compare for a `git archive` export
        return exported.read_text().strip() if exported.is_file() else str(tree)
    commit = git("rev-parse", "--short", "HEAD")
    return commit + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")


def run(section: str, argv: list[str], tree: Path = ROOT, harness: Path = ROOT) -> Record:
    """``harness``'s ``tools/bench.py SECTION --json ARGV`` on ``tree``'s kinrig, as a Record."""
    command = [sys.executable, str(harness / "tools" / "bench.py"), section, "--json", *argv]
    record = Record(section, argv, None, kinrig=describe(tree))
    done = subprocess.run(command, env=environment(tree), stdout=subprocess.PIPE, text=True, check=False)
    record.machine["load"] += f"→{os.getloadavg()[0]:.1f}"  # at the start and at the end
    if done.returncode != 0:
        raise RunError(f"{' '.join(command[1:])} (kinrig from {tree}) exited with status {done.returncode}")
    try:
        record.result = json.loads(done.stdout)
    except json.JSONDecodeError as error:
        raise RunError(f"{' '.join(command[1:])}: stdout is not one JSON object ({error})") from None
    return record
