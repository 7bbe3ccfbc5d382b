"""Fault soak: 2,000 mirror cycles against 12 emulated servos with 10 % dropped replies, 5 % bad CRCs,
one hardware alert and one unplug/replug. Every goal the bus receives is checked."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from servo_testing import write_config
from waiting import until

from kinrig.servo import EmulatedBus, Faults, Mirror
from kinrig.servo import models as m
from kinrig.servo.driver import ServoError

IDS = list(range(1, 13))
CYCLES = 2000
ALERT_AT, UNPLUG_AT, REPLUG_AT = 500, 1000, 1010
RATE = 200.0  # cycles a second; the servos move at max_speed, so they keep up with the goals


def test_two_thousand_cycles_with_faults(tmp_path: Path) -> None:
    servos = [{"id": i, "dof": f"joint_{i}_x", "min_angle": -45.0, "max_angle": 45.0, "max_speed": 200.0} for i in IDS]
    # latency 1 ms: a dropped reply costs ~4 ms instead of the SDK default's ~34 ms
    config = write_config(tmp_path / "p.toml", servos, bus={"reconnect_interval_s": 0.05, "retries": 4})
    rng = np.random.default_rng(11)
    with EmulatedBus(IDS, Faults(drop=0.10, corrupt=0.05, seed=4)) as bus:
        emulator = bus.emulator
        mirror = Mirror(config, bus.port, rate_hz=RATE)
        try:

            def connected() -> bool:  # every try of one read may come late on a loaded machine: try again
                try:
                    mirror.connect()
                except ServoError:
                    return False
                return True

            until(connected, "the first connect", timeout=60)  # then the test drives the cycles itself (the
            # code the thread runs), paced at RATE
            connected_after_replug = None
            schedule = time.monotonic()
            for cycle in range(CYCLES):
                mirror.submit_angles(rng.uniform(-3.0, 3.0, len(IDS)))  # wild: ±170°, far beyond ±45°
                if cycle == ALERT_AT:
                    emulator.raise_alert(5, m.HW_OVERLOAD)
                elif cycle == UNPLUG_AT:
                    emulator.unplug()
                elif cycle == REPLUG_AT:
                    time.sleep(0.1)
                    emulator.replug()
                mirror.step()
                if cycle > REPLUG_AT and connected_after_replug is None and mirror.driver.connected:
                    connected_after_replug = cycle
                schedule = max(schedule + 1.0 / RATE, time.monotonic() - 1.0 / RATE)
                time.sleep(max(0.0, schedule - time.monotonic()))
            completed = mirror.stats()
            for _ in range(20):  # calm: the driver is healthy again
                mirror.step()
            assert mirror.stats()["reads"] == completed["reads"] + 20
            # what was injected and what was reported, at the same moment
            stats = mirror.stats()
            injected = {kind: dict(ids) for kind, ids in emulator.injected.items()}
        finally:
            mirror.shutdown()  # torque off and the port closed, whatever failed
        log = list(emulator.goal_log)
        assert not any(emulator.torque(i) for i in IDS)

    assert completed["cycles"] == CYCLES and stats["error"] is None
    assert connected_after_replug is not None and connected_after_replug < REPLUG_AT + 100
    faults, by_id = stats["faults"], stats["faults_by_id"]
    # every fault the emulator injected is reported, against the right servo
    assert sum(injected["drop"].values()) > 1000 and sum(injected["corrupt"].values()) > 500
    lost = {i: injected["drop"].get(i, 0) + injected["corrupt"].get(i, 0) for i in IDS}
    reported = {i: by_id["timeout"].get(i, 0) + by_id["corrupt"].get(i, 0) for i in IDS}
    unreported = sum(max(0, lost[i] - reported[i]) for i in IDS)
    extra = sum(max(0, reported[i] - lost[i]) for i in IDS) + faults.get("stray", 0)
    # On an idle machine both are 0. A loaded one can delay a good reply past its timeout (an extra report);
    # that late reply may then stand in for the next reply of the same servo, hiding that one's fault: so
    # each unreported fault is paid for by an extra report. The driver sees most late replies arrive (it
    # counts each it drops as ``late``): those extra reports are the machine's, not the driver's; the
    # others stay rare.
    assert unreported <= extra, (unreported, extra)
    assert extra - faults.get("late", 0) <= 0.05 * stats["reads"] * len(IDS), (extra, faults.get("late", 0))
    assert by_id["hardware_error"] == {5: 1} and stats["recovered"] == 1
    assert faults["disconnect"] == 1 and faults["reconnect"] == 1
    # no command outside the limits, ever; steps within the limit except where a servo was taken back
    # from its present position (after the alert's reboot and after the reconnect): there the goal restarts
    # next to where the servo is, which is at most a couple of steps behind the last goal it was sent
    limits = {s.id: s.tick_limits for s in config.servos}
    step = dict(zip(IDS, mirror.step_ticks, strict=True))
    assert all(limits[i][0] <= tick <= limits[i][1] for _, i, tick, _ in log)
    last: dict[int, int] = {}
    big_steps = 0
    for _, i, tick, _ in log:
        if i in last and abs(tick - last[i]) > step[i]:
            big_steps += 1
            assert abs(tick - last[i]) <= 3 * step[i]
        last[i] = tick
    assert big_steps <= len(IDS) + 1  # one per servo for the reconnect, one for the rebooted servo
    assert len(log) >= 12 * (CYCLES - 50)
