"""Stall and heat guards: per-servo state from present current and temperature readings (no bus here).

Stall. A servo's load share is |Present Current| / its model's stall current (``stall_current_ma``; models
that report Present Load, in 0.1 % of the stall torque, give |load| / 1000 directly). Above ``stall_share``
for ``stall_s`` seconds the servo is *stalled*: the mirror freezes its goal where the servo is (so it stops
pushing) and reports it. Still above the share ``stall_off_s`` after the freeze: its torque goes off. A frozen
servo follows the pose again as soon as the pose asks it to turn back, away from what it pushed against
(:meth:`Guard.release`).

Heat. With Temperature Limit L (the servo's own, address 31, where it shuts itself down) and Present
Temperature T: T ≥ L − ``heat_margin_c`` derates the servo to ``heat_derate`` of its max_speed (step limit
and Profile Velocity); T ≥ L − ``heat_off_margin_c`` turns its torque off. A derated servo gets its speed
back once T < L − heat_margin_c − 2 °C (2 °C of hysteresis, so it does not flap).

:meth:`Guard.current` and :meth:`Guard.temperature` take readings and a time and return the
:class:`Action` list the mirror carries out, each with the one-line message it reports.
"""

from __future__ import annotations

from dataclasses import dataclass

from kinrig.servo import models as m
from kinrig.servo.config import SafetyConfig, ServoConfig

HEAT_HYSTERESIS_C = 2.0


def load_scale(model: m.ServoModel) -> float:
    """Share of the stall current per unit of address 126 (its unit from the model's control table):
    Present Current in ``u`` mA → u / stall_current_ma; Present Load in 0.1 % → 0.001."""
    number, unit = model.table.by_address[m.PRESENT_CURRENT.address].unit.split()
    if unit == "%":
        return float(number) / 100.0
    return float(number) / model.stall_current_ma


@dataclass(frozen=True)
class Action:
    kind: str  # "freeze", "resume", "stall_off" (stall guard); "derate", "restore", "heat_off" (heat guard)
    id: int
    message: str


@dataclass
class _State:
    over_since: float | None = None  # load above the share since
    frozen_at: float | None = None  # goal frozen since
    off: bool = False
    derated: bool = False


class Guard:
    """The stall and heat state of each servo of a puppet."""

    def __init__(self, servos: list[ServoConfig], safety: SafetyConfig) -> None:
        self.servos = {s.id: s for s in servos}
        self.safety = safety
        self.state = {s.id: _State() for s in servos}
        self.scale = {s.id: load_scale(s.model) for s in servos}  # share of stall current per register unit
        self.temperature_limit: dict[int, int] = {}  # id → Temperature Limit (°C), read at connect

    def frozen(self, servo_id: int) -> bool:
        return self.state[servo_id].frozen_at is not None

    def derated(self, servo_id: int) -> bool:
        return self.state[servo_id].derated

    def current(self, now: float, raw: dict[int, int]) -> list[Action]:
        """Present Current/Load readings (address 126, signed) at monotonic time ``now``."""
        safety = self.safety
        actions = []
        for servo_id, value in raw.items():
            state, servo = self.state[servo_id], self.servos[servo_id]
            if state.off:
                continue
            share = abs(value) * self.scale[servo_id]
            if share <= safety.stall_share:
                state.over_since = None
                continue
            if state.over_since is None:
                state.over_since = now
            if state.frozen_at is None:
                if now - state.over_since >= safety.stall_s:
                    state.frozen_at = now
                    message = (
                        f"stalled ({servo.dof}): {share:.0%} of its stall current for "
                        f"{now - state.over_since:.2f} s (limit {safety.stall_share:.0%} for {safety.stall_s:g} s): "
                        "goal frozen where it is"
                    )
                    actions.append(Action("freeze", servo_id, message))
            elif now - max(state.frozen_at, state.over_since) >= safety.stall_off_s:
                state.off = True
                message = (
                    f"still stalled ({servo.dof}): {share:.0%} of its stall current {safety.stall_off_s:g} s "
                    "after its goal was frozen: torque off"
                )
                actions.append(Action("stall_off", servo_id, message))
        return actions

    def release(self, servo_id: int) -> Action:
        """The pose turned a frozen servo back: it follows again."""
        state = self.state[servo_id]
        state.frozen_at = state.over_since = None
        return Action("resume", servo_id, f"{self.servos[servo_id].label}: the pose turns it back: follows again")

    def temperature(self, raw: dict[int, int]) -> list[Action]:
        """Present Temperature readings (°C) against each servo's Temperature Limit."""
        safety = self.safety
        actions = []
        for servo_id, celsius in raw.items():
            state, servo = self.state[servo_id], self.servos[servo_id]
            limit = self.temperature_limit.get(servo_id)
            if state.off or not limit:
                continue
            if celsius >= limit - safety.heat_off_margin_c:
                state.off = True
                message = (
                    f"too hot ({servo.dof}): {celsius} °C, within {safety.heat_off_margin_c:g} °C of its "
                    f"{limit} °C limit: torque off (let it cool, then restart)"
                )
                actions.append(Action("heat_off", servo_id, message))
            elif celsius >= limit - safety.heat_margin_c and not state.derated:
                state.derated = True
                message = (
                    f"hot ({servo.dof}): {celsius} °C, within {safety.heat_margin_c:g} °C of its {limit} °C "
                    f"limit: speed derated to {safety.heat_derate:.0%}"
                )
                actions.append(Action("derate", servo_id, message))
            elif state.derated and celsius < limit - safety.heat_margin_c - HEAT_HYSTERESIS_C:
                state.derated = False
                actions.append(Action("restore", servo_id, f"{servo.label} cooled to {celsius} °C: full speed"))
        return actions
