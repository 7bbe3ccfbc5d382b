"""An emulated X-series Protocol 2.0 bus on a pseudo-terminal, with fault injection.

Modules by job: :mod:`.spec` (ids, models and the ``--faults`` text), :mod:`.servo` (one servo: control
table rules, motion, load, heat, Bus Watchdog), :mod:`.bus` (the pty server and the instructions),
:mod:`.process` (running it in a thread or its own process: :class:`EmulatedBus`).
"""

from kinrig.servo.emulator.bus import Emulator
from kinrig.servo.emulator.process import EmulatedBus, serve
from kinrig.servo.emulator.servo import EmulatedServo
from kinrig.servo.emulator.spec import (
    DEFAULT_MODEL,
    Faults,
    format_faults,
    format_models,
    parse_faults,
    parse_ids,
    parse_models,
)

__all__ = [
    "DEFAULT_MODEL",
    "EmulatedBus",
    "EmulatedServo",
    "Emulator",
    "Faults",
    "format_faults",
    "format_models",
    "parse_faults",
    "parse_ids",
    "parse_models",
    "serve",
]
