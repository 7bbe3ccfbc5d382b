"""An emulated X-series Protocol 2.0 bus on a pseudo-terminal, with fault injection.

Modules by job, from one servo up: :mod:`.registers` (the control table and its access rules),
:mod:`.motion` (the position modes' profile), :mod:`.physics` (motor load, the driven modes, obstacles,
heat), :mod:`.servo` (one servo: the three in time, Bus Watchdog, hardware errors), :mod:`.dispatch`
(instruction packets → actions and status replies), :mod:`.pty` (the pseudo-terminal: link, line speed,
timing of bytes), :mod:`.bus` (:class:`Emulator`: the servos on a pty, served by a thread, faults
injected), :mod:`.spec` (ids, models and the ``--faults`` text), :mod:`.process` (running it in a thread or
its own process: :class:`EmulatedBus`).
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
