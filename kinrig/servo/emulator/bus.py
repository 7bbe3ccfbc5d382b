"""A Protocol 2.0 bus of emulated X-series servos on a pseudo-terminal, served by a thread, with fault injection.

The parts: the servos (:mod:`.servo`), the instructions they carry out (:mod:`.dispatch`), the pty
(:mod:`.pty`). :class:`Emulator` joins them and owns the time: its thread reads what a driver sent,
carries it out, and lets the servos' own time run (watchdogs trip and heat builds without traffic too).

**Faults** (:class:`~kinrig.servo.emulator.spec.Faults`, read live: a test may change them while the bus
runs): each status reply is dropped, corrupted (a flipped CRC bit) or sent late with the faults'
probabilities, each instruction packet lost on the line; the timed events (alerts, blocks, temperatures,
obstacles, an unplug) happen at their seconds after :meth:`Emulator.start`. Every injected fault is counted
by kind and servo id (``injected``), so tests can check what the driver reported.
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import select
import threading
import time
import typing
from collections.abc import Mapping
from pathlib import Path

from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.emulator.dispatch import Dispatcher
from kinrig.servo.emulator.pty import Pty
from kinrig.servo.emulator.servo import EmulatedServo
from kinrig.servo.emulator.spec import DEFAULT_MODEL, Faults

_RETURN_DELAY = m.RETURN_DELAY_TIME.address


class Emulator:
    """Servos on a pty, served by a thread: ``start()``, ``stop()``, ``port`` (the path to open).

    ``baudrate`` is the Baud Rate the servos start with (a bus already set up for that speed; the
    e-Manual's initial value, 57,600, comes back with Factory Reset). ``return_delay=False`` ignores
    Return Delay Time (replies at once); ``wire_baud`` makes replies wait for their time on a wire at that
    rate (:class:`~kinrig.servo.emulator.pty.Pty`).
    """

    def __init__(
        self,
        ids: list[int] | range,
        *,
        model: str | Mapping[int, str] = DEFAULT_MODEL,
        faults: Faults | None = None,
        link: str | Path | None = None,
        positions: dict[int, float] | None = None,
        log_limit: int = 1_000_000,
        wire_baud: int | None = None,
        baudrate: int = 1_000_000,
        return_delay: bool = True,
    ) -> None:
        models = {i: model for i in ids} if isinstance(model, str) else {i: model.get(i, DEFAULT_MODEL) for i in ids}
        positions = positions or {}
        self.faults = faults or Faults()
        now = time.monotonic()
        self.servos: dict[int, EmulatedServo] = {}
        for i in ids:
            self.servos[i] = EmulatedServo(
                i,
                m.model_by_name(models[i]),
                positions.get(i),
                now=now,
                baudrate=baudrate,
                thermal_s=self.faults.thermal_s,
                overload_s=self.faults.overload_s,
            )
        self.return_delay = return_delay
        self.link = Path(link) if link else None
        self.pty = Pty(self.link, wire_baud)
        self.dispatcher = Dispatcher(self.servos, self, log_limit)
        self.goal_log = self.dispatcher.goal_log  # (time, id, tick, "applied" or "rejected") of every goal
        self.torque_log = self.dispatcher.torque_log  # (time, id, torque on) of every Torque Enable written
        self.rng = random.Random(self.faults.seed)
        self.lock = threading.RLock()
        #: injected fault kind → Counter of servo ids
        self.injected: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
        self.instructions: collections.Counter[int] = collections.Counter()
        self.protocol_errors = 0  # instruction packets that broke the byte-stuffing rule
        self.crc_errors = 0  # instruction packets with a bad CRC
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = 0.0
        self._pending: list[tuple[float, str, int, object]] = sorted(
            [(t, "alert", i, bits) for t, i, bits in self.faults.alerts]
            + [(t, "block", i, d) for t, i, d in self.faults.blocks]
            + [(t, "temp", i, deg) for t, i, deg in self.faults.temps]
            + [(t, "obstacle", i, (tick, press)) for t, i, tick, press in self.faults.obstacles],
            key=lambda event: event[0],
        )
        self._unplug_done = False
        self._replug_at: float | None = None

    # -- the pty ------------------------------------------------------------------------------------------
    @property
    def port(self) -> str:
        """The path a driver opens: the link if there is one, else the pty slave."""
        return str(self.link) if self.link else self.pty.path

    @property
    def pty_path(self) -> str:
        return self.pty.path

    @property
    def plugged(self) -> bool:
        return self.pty.plugged

    def line_baud(self) -> int | None:
        """The speed the client set on the line (:meth:`~kinrig.servo.emulator.pty.Pty.line_baud`)."""
        return self.pty.line_baud()

    def unplug(self) -> None:
        """The adapter vanishes: the pty closes (open fds read EIO) and the link goes away."""
        with self.lock:
            if self.plugged:
                self.pty.close()
                self.injected["unplug"][0] += 1
        self._wake()

    def replug(self) -> None:
        """The adapter returns: a new pty, the link points at it; the servos kept their state."""
        with self.lock:
            if not self.plugged:
                self.pty.open()
        self._wake()

    # -- state for tests ----------------------------------------------------------------------------------
    def _servo_now(self, servo_id: int) -> EmulatedServo:
        """The servo, advanced to now (hold :attr:`lock`)."""
        servo = self.servos[servo_id]
        servo.advance(time.monotonic())
        return servo

    def raise_alert(self, servo_id: int, bits: int = m.HW_OVERLOAD) -> None:
        with self.lock:
            self._servo_now(servo_id).alert(bits)
            self.injected["hardware_error"][servo_id] += 1

    def block(self, servo_id: int, blocked: bool = True) -> None:
        """Block (or free) a servo's shaft: it cannot move and draws stall current towards its goal."""
        with self.lock:
            self._servo_now(servo_id).blocked = blocked
            if blocked:
                self.injected["block"][servo_id] += 1

    def obstacle(self, servo_id: int, tick: float | None, press: float = 0.0) -> None:
        """Put an obstacle at Present Position ``tick`` of a servo (None: take it away): its shaft cannot pass
        it from the side it is on; pushed into it the servo draws what its position loop asks, and the
        obstacle presses back with ``press`` of the stall torque while the shaft touches it (the model is
        :mod:`~kinrig.servo.emulator.physics`'s)."""
        with self.lock:
            servo = self._servo_now(servo_id)
            if tick is None:
                servo.obstacle, servo.contact = None, False
                return
            wall = float(tick) - servo.get(m.HOMING_OFFSET)
            servo.obstacle = (wall, 1.0 if servo.position <= wall else -1.0, float(press))
            self.injected["obstacle"][servo_id] += 1

    def set_temperature(self, servo_id: int, celsius: float) -> None:
        with self.lock:
            servo = self._servo_now(servo_id)
            servo.temperature = float(celsius)
            servo.refresh(time.monotonic())
            self.injected["temp"][servo_id] += 1

    def set_position(self, servo_id: int, tick: float) -> None:
        """Move a servo by hand (as a user posing the puppet with torque off would)."""
        with self.lock:
            servo = self._servo_now(servo_id)
            servo.position = float(tick) - servo.get(m.HOMING_OFFSET)

    def present(self, servo_id: int) -> int:
        return self.value(servo_id, m.PRESENT_POSITION)

    def torque(self, servo_id: int) -> bool:
        with self.lock:
            return self._servo_now(servo_id).torque

    def value(self, servo_id: int, item: m.Field) -> int:
        """The servo's item now (present values refreshed first)."""
        with self.lock:
            servo = self.servos[servo_id]
            servo.refresh(time.monotonic())
            return servo.get(item)

    # -- serving ------------------------------------------------------------------------------------------
    def start(self) -> Emulator:
        self.pty.open()
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread:
            self._thread.join(timeout=5)
        with self.lock:
            self.pty.close()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _serve(self) -> None:
        """Serve until stopped: the bytes waiting on the pty first, then the servos' own time (watchdogs trip
        and heat builds without traffic too). In that order a servo hears every instruction already sent
        before its watchdog is checked: a thread of this process held up by a loaded machine must not trip
        a watchdog that a real servo, receiving the bytes as they came, would have kept fed."""
        while not self._stop.is_set():
            self._scheduled(time.monotonic())
            fds = [self._wake_r] + ([self.pty.master] if self.pty.plugged else [])
            ready, _, _ = select.select(fds, [], [], 0.005)
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            with self.lock:
                master = self.pty.master
                if master >= 0 and master in ready:
                    for packet in self.pty.receive():
                        self._handle(packet)
                        self.pty.flush()
                now = time.monotonic()
                for servo in self.servos.values():
                    if servo.table[m.BUS_WATCHDOG.address] or servo.blocked or servo.obstacle is not None:
                        servo.advance(now, watch=True)

    def _scheduled(self, now: float) -> None:
        """The timed faults now due."""
        elapsed = now - self._started
        while self._pending and self._pending[0][0] <= elapsed:
            at, kind, servo_id, value = self._pending.pop(0)
            if servo_id not in self.servos:
                continue
            if kind == "alert":
                self.raise_alert(servo_id, int(value))  # type: ignore[call-overload]
            elif kind == "temp":
                self.set_temperature(servo_id, float(value))  # type: ignore[arg-type]
            elif kind == "block":
                self.block(servo_id)
                if value is not None:
                    self._pending.append((at + float(value), "unblock", servo_id, None))  # type: ignore[arg-type]
                    self._pending.sort(key=lambda event: event[0])
            elif kind == "unblock":
                self.block(servo_id, False)
            elif kind == "obstacle":
                wall, press = typing.cast(tuple[float, float], value)
                self.obstacle(servo_id, wall, press)
        if self.faults.unplug_at is not None and not self._unplug_done and elapsed >= self.faults.unplug_at:
            self._unplug_done = True
            self.unplug()
            self._replug_at = now + self.faults.unplug_for
        if self._replug_at is not None and now >= self._replug_at:
            self._replug_at = None
            self.replug()

    def _handle(self, packet: p.Packet) -> None:
        """One packet off the line: dropped as a servo would drop it, or lost (fault), else carried out."""
        if not packet.crc_ok:
            self.crc_errors += 1
            return  # a servo drops an instruction with a bad CRC
        if self.faults.lose and packet.instruction != p.STATUS and self.rng.random() < self.faults.lose:
            self.injected["lose"][packet.id] += 1
            return  # lost on the line: what the servos hear has a bad CRC (the RNG is not drawn without the fault)
        if not packet.stuffing_ok:
            self.protocol_errors += 1
            return  # an unstuffed FF FF FD inside parameters: a real servo loses the frame
        if packet.instruction == p.STATUS:
            return
        self.instructions[packet.instruction] += 1
        self.pty.heard(10 + len(packet.params))
        self.dispatcher.handle(packet, time.monotonic(), self.pty.line_baud())

    # -- the dispatcher's outbox --------------------------------------------------------------------------
    def reply(self, servo: EmulatedServo, packet: bytes, servo_id: int) -> None:
        """Queue one status reply after the servo's Return Delay Time, through the fault injector (replies to
        one instruction go out together, like back-to-back replies on a real bus)."""
        if self.return_delay and servo.table[_RETURN_DELAY]:
            self.pty.pause(servo.return_delay_s)
        roll = self.rng.random()
        faults = self.faults
        if roll >= faults.drop + faults.corrupt + faults.late:  # no fault (the usual case)
            self.pty.queue(packet)
            return
        if roll < faults.drop:
            self.injected["drop"][servo_id] += 1
            return
        if roll < faults.drop + faults.corrupt:
            self.injected["corrupt"][servo_id] += 1
            packet = packet[:-1] + bytes((packet[-1] ^ 0x01,))
        else:
            self.injected["late"][servo_id] += 1
            self.pty.pause(faults.late_ms / 1000.0)
        self.pty.queue(packet)

    def flush(self) -> None:
        self.pty.flush()
