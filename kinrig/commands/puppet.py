"""``kinrig puppet``: mirror poses onto the servo puppet, calibrate it, scan its bus."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from kinrig.commands import puppet_config_argument
from kinrig.errors import KinrigError
from kinrig.paths import puppet_config


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "puppet",
        help="drive, calibrate or scan the Dynamixel servo puppet",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Drive the Dynamixel servo puppet described by a puppet config (hardware/*.toml).\n\n"
        "  kinrig puppet CONFIG --port PORT --play FILE   play a pose sequence (CSV: t,joint_<i>_<axis>,... in\n"
        "                                                 seconds and degrees), then turn torque off\n"
        "  kinrig puppet CONFIG --port PORT               move to the rest pose and hold it until Ctrl-C\n"
        "  kinrig puppet calibrate CONFIG --port PORT     torque off, you pose the puppet at rest, the present\n"
        "                                                 ticks become the config's zero offsets (atomic write)\n"
        "  kinrig puppet scan --port PORT [--baud B]      list the servo ids and models on the bus\n\n"
        "CONFIG is a path or the name of a bundled config (critter: hardware/critter.toml).\n"
        "Goals never leave the configured angle limits and move at most max_speed; torque goes off on exit,\n"
        "Ctrl-C and SIGTERM unless --hold. 'kinrig servo-sim' serves an emulated bus to try it without servos.",
    )
    parser.add_argument(
        "target",
        metavar="CONFIG|calibrate|scan",
        help="a puppet config (a path, or a bundled name: critter), or an action",
    )
    parser.add_argument("config", nargs="?", type=puppet_config_argument, help="the puppet config (after calibrate)")
    parser.add_argument("--port", help="serial port (default: [bus] port of the config)")
    parser.add_argument("--play", type=Path, metavar="FILE", help="pose sequence CSV to play")
    parser.add_argument("--loop", type=int, default=1, metavar="N", help="play the sequence N times (default 1)")
    parser.add_argument("--rate", type=float, metavar="HZ", help="mirror rate (default: [bus] rate_hz, 100)")
    parser.add_argument("--hold", action="store_true", help="keep torque on when the program ends")
    parser.add_argument("--bundle", type=Path, help="character skin.config (default: the config's 'character')")
    parser.add_argument("--yes", action="store_true", help="calibrate: do not wait for Enter")
    parser.add_argument("--baud", type=int, default=1_000_000, help="scan: baud rate (default 1000000)")
    parser.add_argument("--latency-ms", type=float, default=16.0, help="scan: USB latency timer in ms (default 16)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.target == "scan":
        return _scan(args)
    if args.target == "calibrate":
        if args.config is None:
            raise KinrigError("puppet calibrate: give the puppet config: kinrig puppet calibrate CONFIG --port PORT")
        return _calibrate(args)
    if args.config is not None:
        raise KinrigError(f"puppet: unexpected argument {str(args.config)!r} (actions: calibrate, scan)")
    return _mirror(args, puppet_config(args.target))


def _scan(args: argparse.Namespace) -> int:
    from kinrig.servo.config import BAUD_RATES, BusConfig, PuppetConfig
    from kinrig.servo.driver import Driver
    from kinrig.servo.models import model_name

    if args.port is None:
        raise KinrigError("puppet scan: --port PORT is required")
    if args.baud not in BAUD_RATES:
        raise KinrigError(f"--baud must be one of {BAUD_RATES}, got {args.baud}")
    config = PuppetConfig(None, "scan", None, BusConfig(port=args.port, baudrate=args.baud, latency_ms=args.latency_ms))
    driver = Driver(config, args.port)
    driver.open()
    try:
        found = driver.scan()
    finally:
        driver.close()
    if not found:
        print(f"no servo answered on {args.port} at {args.baud} baud")
        return 1
    print(f"{len(found)} servo(s) on {args.port} at {args.baud} baud:")
    for servo_id, number in found.items():
        print(f"  id {servo_id:3d}  {model_name(number)} (model number {number})")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from kinrig.servo.calibrate import calibrate, prompt_rest_pose

    offsets, config = calibrate(args.config, args.port, confirm=(lambda: None) if args.yes else prompt_rest_pose)
    for servo in config.servos:
        print(f"  {servo.label}: zero_offset = {offsets[servo.id]}")
    print(f"wrote {len(offsets)} zero offsets to {args.config}")
    return 0


def _mirror(args: argparse.Namespace, config_path: Path) -> int:
    from kinrig.bundle import load_bundle
    from kinrig.mjcf import build_model
    from kinrig.paths import default_bundle
    from kinrig.pose import rest_qpos
    from kinrig.servo.config import load_puppet_config
    from kinrig.servo.mirror import Mirror
    from kinrig.servo.play import load_pose_sequence

    config = load_puppet_config(config_path)
    bundle = args.bundle or config.character or default_bundle()
    model = build_model(load_bundle(bundle), mesh=False)
    rest = rest_qpos(model)
    sequence = load_pose_sequence(args.play, model, rest) if args.play else None
    if args.loop < 1:
        raise KinrigError(f"--loop must be ≥ 1, got {args.loop}")
    mirror = Mirror(config, args.port, rate_hz=args.rate or config.bus.rate_hz, hold=args.hold)
    mirror.bind(model)
    mirror.driver.on_fault = lambda event: print(f"kinrig: puppet: {event}", file=sys.stderr)
    with mirror:
        where = f"{mirror.driver.port_name} at {mirror.rate_hz:g} Hz"
        print(f"mirroring {len(config.servos)} servos on {where}", flush=True)
        if sequence is None:
            mirror.submit(rest)
            print("holding the rest pose; Ctrl-C to stop", flush=True)
            while True:
                mirror.submit(rest)
                time.sleep(mirror.dt)
        for _ in range(args.loop):
            start = time.monotonic()
            while (t := time.monotonic() - start) <= sequence.duration:
                mirror.submit(sequence.at(sequence.times[0] + t))
                time.sleep(mirror.dt)
        mirror.settle(sequence.qpos[-1])
    stats = mirror.stats()
    faults = ", ".join(f"{k} {v}" for k, v in sorted(stats["faults"].items())) or "none"
    print(f"played {args.play}: {stats['cycles']} cycles, faults: {faults}, torque {'on' if args.hold else 'off'}")
    return 0
