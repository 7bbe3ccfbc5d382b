"""Running an :class:`~kinrig.servo.emulator.bus.Emulator`: in a thread, or in its own process.

``python -m kinrig.servo.emulator SPEC`` serves the bus described by the JSON ``SPEC`` (ids, model,
faults, link, positions, wire_baud, baudrate, log_limit) until SIGTERM or Ctrl-C, and prints the path to
open on the first line of stdout once the pty is up. ``kinrig servo-sim`` and :class:`EmulatedBus` (with
``process=True``) both use :func:`serve`.
"""

from __future__ import annotations

import gc
import json
import signal
import subprocess
import sys
import tempfile
import threading
import types
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from kinrig.core.errors import KinrigError
from kinrig.servo.config import PuppetConfig
from kinrig.servo.emulator.bus import Emulator
from kinrig.servo.emulator.spec import DEFAULT_MODEL, Faults, PuppetBus, format_faults, parse_faults


def serve(emulator: Emulator, *, banner: str | None = None) -> int:
    """Start ``emulator``, print its path (and ``banner`` on stderr), serve until SIGTERM or Ctrl-C.

    The process's heap as it stands (the imports) is frozen first (:func:`freeze_import_heap`)."""
    done = threading.Event()

    def finish(signum: int, frame: types.FrameType | None) -> None:
        done.set()

    previous = signal.signal(signal.SIGTERM, finish)
    freeze_import_heap()
    emulator.start()
    try:
        print(emulator.port, flush=True)
        if banner:
            print(banner, file=sys.stderr, flush=True)
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()
        signal.signal(signal.SIGTERM, previous)
    return 0


def freeze_import_heap() -> None:
    """Move every object this process has made so far out of reach of the cyclic garbage collector.

    A servo answers within its Return Delay Time (0 to 508 µs); the driver gives up on a reply after wire
    time + 2 · latency_ms + 2 ms. CPython's full collection (generation 2) walks every tracked object holding
    the GIL, in whichever thread happened to allocate, and the imports alone (``kinrig/__init__`` brings in
    mujoco and numpy) leave tens of thousands that an emulator never uses: a pass over them, held up further
    by a loaded machine, can outlast a reply's timeout (every reply then comes in late) or a Bus Watchdog
    (every servo stops). ``gc.freeze()`` after one last collection leaves the collector the objects made
    while serving, so a full pass costs well under a millisecond; the frozen imports are never freed, as
    they would not be anyway. docs/servo.md has the figures.
    """
    gc.collect()
    gc.freeze()


def main(argv: list[str]) -> int:
    spec: dict[str, Any] = json.loads(argv[0]) if argv else {}
    ids = spec.pop("ids", list(range(1, 13)))
    model = spec.pop("model", DEFAULT_MODEL)
    if isinstance(model, dict):
        model = {int(k): v for k, v in model.items()}
    positions = {int(k): float(v) for k, v in spec.pop("positions", {}).items()} or None
    faults = parse_faults(spec.pop("faults", ""))
    return serve(Emulator(ids, model=model, faults=faults, positions=positions, **spec))


class EmulatedBus:
    """Context manager running an :class:`Emulator`, in a thread (default) or in its own process.

    ``.port`` is a stable path (a symlink in a temporary folder) to the bus. In a thread the emulator is
    ``.emulator`` (state, logs, ``unplug()``/``replug()``/``raise_alert()``/``block()``/``obstacle()``); a process
    (``process=True``, used by the benchmark so the emulator does not share our interpreter) offers only
    ``.port`` and ``.pid``. Like the wire time (``wire_baud``), the servos' Return Delay Time is opt-in
    here (``return_delay=True``): tests and benchmarks get replies at once unless they ask for the timing
    (``kinrig servo-sim`` always honours it).
    """

    def __init__(
        self,
        ids: list[int] | range = range(1, 13),
        faults: Faults | str | None = None,
        *,
        model: str | Mapping[int, str] = DEFAULT_MODEL,
        process: bool = False,
        positions: dict[int, float] | None = None,
        wire_baud: int | None = None,
        baudrate: int = 1_000_000,
        return_delay: bool = False,
    ) -> None:
        self.ids = list(ids)
        self.wire_baud = wire_baud
        self.faults = parse_faults(faults) if isinstance(faults, str) else (faults or Faults())
        self.model = model
        self.process = process
        self.positions = positions
        self.baudrate = baudrate
        self.return_delay = return_delay
        self._folder = tempfile.TemporaryDirectory(prefix="kinrig-bus-")
        self.link = Path(self._folder.name) / "ttyDXL"
        self._emulator: Emulator | None = None
        self._child: subprocess.Popen[str] | None = None

    @classmethod
    def for_config(
        cls, config: PuppetConfig, faults: Faults | str | None = None, *, process: bool = False
    ) -> EmulatedBus:
        """The puppet of ``config``, emulated (:class:`~kinrig.servo.emulator.spec.PuppetBus`)."""
        bus = PuppetBus.of(config)
        return cls(bus.ids, faults, model=bus.models, process=process, positions=bus.positions, baudrate=bus.baudrate)

    @property
    def port(self) -> str:
        return str(self.link)

    @property
    def pid(self) -> int | None:
        return self._child.pid if self._child is not None else None

    @property
    def emulator(self) -> Emulator:
        if self._emulator is None:
            raise RuntimeError("the emulator runs in another process (process=True): only .port is available")
        return self._emulator

    def __enter__(self) -> EmulatedBus:
        try:
            return self._start()
        except BaseException:
            self._folder.cleanup()
            raise

    def _start(self) -> EmulatedBus:
        options = {
            "link": str(self.link),
            "positions": self.positions,
            "wire_baud": self.wire_baud,
            "baudrate": self.baudrate,
            "return_delay": self.return_delay,
        }
        if not self.process:
            self._emulator = Emulator(self.ids, model=self.model, faults=self.faults, **options).start()  # type: ignore[arg-type]
            return self
        spec = {
            **options,
            "ids": self.ids,
            "model": self.model if isinstance(self.model, str) else {str(k): v for k, v in self.model.items()},
            "faults": format_faults(self.faults),
            "positions": {str(k): v for k, v in (self.positions or {}).items()},
        }
        command = [sys.executable, "-m", "kinrig.servo.emulator", json.dumps(spec)]
        self._child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert self._child.stdout is not None
        line = self._child.stdout.readline()  # the emulator prints its path once the pty is up
        if not line:
            raise KinrigError(f"servo emulator did not start (exit status {self._child.wait()})")
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        try:
            if self._emulator is not None:
                self._emulator.stop()
            if self._child is not None:
                self._child.terminate()
                try:
                    self._child.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self._child.kill()
                    self._child.wait()
                if self._child.stdout:
                    self._child.stdout.close()
        finally:
            self._folder.cleanup()
