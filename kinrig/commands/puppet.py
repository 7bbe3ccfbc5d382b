"""``kinrig puppet``: mirror poses onto the servo puppet, calibrate it, scan its bus, clear its watchdogs."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType

from kinrig.core.errors import KinrigError
from kinrig.io.paths import puppet_config

ACTIONS = ("init", "calibrate", "scan", "reset")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "puppet",
        help="drive, calibrate, scan or reset the Dynamixel servo puppet, or make its config from a robot model",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Drive the Dynamixel servo puppet described by a puppet config (hardware/*.toml).\n\n"
        "  kinrig puppet CONFIG --port PORT --play CLIP   play a clip (CSV: t,joint_<i>_<axis>,... in seconds\n"
        "                                                 and degrees), then turn torque off; refused, naming\n"
        "                                                 the servo, if one would turn faster than its max_speed\n"
        "  kinrig puppet CONFIG --play CLIP --fit         the same, the clip slowed down until every servo can follow\n"
        "  kinrig puppet CONFIG --port PORT               move to the rest pose and hold it until Ctrl-C\n"
        "  kinrig puppet calibrate CONFIG --port PORT     torque off, you pose the puppet at rest, the present\n"
        "                                                 ticks become the config's zero offsets (atomic write)\n"
        "  kinrig puppet scan --port PORT [--baud B]      list the servo ids and models on the bus\n"
        "  kinrig puppet reset CONFIG --port PORT         clear the servos a killed run left stopped by their\n"
        "                                                 Bus Watchdog (a start refuses until then)\n"
        "  kinrig puppet init ROBOT.xml -o CONFIG [--model M] [--ids 1-20] [--baud B]\n"
        "                                                 write a config for a robot model (MJCF): one servo per\n"
        "                                                 actuator driving a hinge (else per hinge), ids in that\n"
        "                                                 order, dof = the hinge's name, limits = the joint's range\n"
        "                                                 (none in the file: the servo's full turn), zero offsets\n"
        "                                                 and directions uncalibrated (the servo's middle, +1),\n"
        "                                                 max_speed = the model's no-load speed; --model M (default\n"
        "                                                 XM430-W350) or per id 1-8=XM430-W350,9-20=XL430-W250\n\n"
        "CONFIG is a path or the name of a bundled config (critter: hardware/critter.toml). Its character is a\n"
        "skin.config or a MuJoCo model (.xml); clips name a robot's DOFs by its joint names (degrees).\n"
        "Goals never leave the configured angle limits and move at most max_speed; torque goes off on exit,\n"
        "Ctrl-C and SIGTERM unless --hold. Each servo's Bus Watchdog stops it when this program dies; stall and\n"
        "heat guards freeze, slow down or turn off servos ([safety] in the config; hardware/README.md).\n"
        "'kinrig servo-sim' serves an emulated bus to try it without servos.",
    )
    parser.add_argument(
        "target",
        metavar="CONFIG|init|calibrate|scan|reset",
        help="a puppet config (a path, or a bundled name: critter), or an action",
    )
    parser.add_argument("config", nargs="?", help="the puppet config (after calibrate or reset); init: ROBOT.xml")
    parser.add_argument("-o", "--output", type=Path, metavar="CONFIG", help="init: the config to write")
    parser.add_argument("--model", help="init: servo model of every servo (default XM430-W350), or per id")
    parser.add_argument("--ids", help="init: the servos' ids in order, e.g. 1-20 or 1,3,5-7 (default 1…N)")
    parser.add_argument("--force", action="store_true", help="init: overwrite an existing CONFIG")
    parser.add_argument("--port", help="serial port (default: [bus] port of the config)")
    parser.add_argument("--play", type=Path, metavar="CLIP", help="clip (pose sequence CSV) to play")
    parser.add_argument("--fit", action="store_true", help="slow the clip down until every servo can follow it")
    parser.add_argument("--loop", type=int, default=1, metavar="N", help="play the clip N times (default 1)")
    parser.add_argument("--rate", type=float, metavar="HZ", help="mirror rate (default: [bus] rate_hz, 100)")
    parser.add_argument("--hold", action="store_true", help="keep torque on when the program ends")
    parser.add_argument(
        "--bundle", type=Path, help="character skin.config or MODEL.xml (default: the config's 'character')"
    )
    parser.add_argument("--yes", action="store_true", help="calibrate: do not wait for Enter")
    parser.add_argument("--baud", type=int, default=1_000_000, help="scan, init: baud rate (default 1000000)")
    parser.add_argument("--latency-ms", type=float, default=16.0, help="scan: USB latency timer in ms (default 16)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.target == "init":
        return _init(args)
    if args.target in ("calibrate", "reset") and args.config is None:
        raise KinrigError(
            f"puppet {args.target}: give the puppet config: kinrig puppet {args.target} CONFIG --port PORT"
        )
    if args.config is not None and args.target in ("calibrate", "reset"):
        args.config = puppet_config(args.config)
    if args.target == "scan":
        return _scan(args)
    if args.target == "calibrate":
        return _calibrate(args)
    if args.target == "reset":
        return _reset(args)
    if args.config is not None:
        raise KinrigError(f"puppet: unexpected argument {str(args.config)!r} (actions: {', '.join(ACTIONS)})")
    if args.fit and args.play is None:
        raise KinrigError("puppet: --fit needs --play CLIP")
    return _mirror(args, puppet_config(args.target))


def _init(args: argparse.Namespace) -> int:
    from kinrig.io.robot import load_robot
    from kinrig.servo.config import BAUD_RATES
    from kinrig.servo.emulator.spec import parse_ids, parse_models
    from kinrig.servo.robot import DEFAULT_MODEL, write_robot_config

    if args.config is None or args.output is None:
        raise KinrigError("puppet init: give the robot and the config to write: kinrig puppet init ROBOT.xml -o CONFIG")
    if args.output.exists() and not args.force:
        raise KinrigError(f"{args.output}: exists (a calibrated config?): give another -o, or --force to replace it")
    if args.baud not in BAUD_RATES:
        raise KinrigError(f"--baud must be one of {BAUD_RATES}, got {args.baud}")
    ids = parse_ids(args.ids) if args.ids else None
    try:
        model = parse_models(args.model) if args.model else DEFAULT_MODEL
    except KinrigError as err:
        raise KinrigError(f"--model: {err}") from None
    robot = load_robot(args.config)
    config = write_robot_config(robot, args.output, ids=ids, model=model, baudrate=args.baud)
    print(f"wrote {args.output}: {len(config.servos)} servos (ids {config.ids[0]}…{config.ids[-1]}) for {robot.path}")
    for servo in config.servos:
        print(f"  {servo.label}: {servo.model.name}, {servo.min_angle:g}…{servo.max_angle:g}°, {servo.max_speed:g}°/s")
    print(f"next: kinrig servo-sim --config {args.output}   (or kinrig puppet calibrate {args.output} --port PORT)")
    return 0


def _sigterm(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def exit_on_sigterm() -> None:
    """SIGTERM raises SystemExit in the main thread (if it still has its default action), so ``with`` blocks
    and ``finally`` clauses run: the mirror turns torque off. The command's choice, not the library's."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _sigterm)


def _scan(args: argparse.Namespace) -> int:
    from kinrig.servo.config import BAUD_RATES, BusConfig, PuppetConfig
    from kinrig.servo.driver import Driver
    from kinrig.servo.models import model_name

    if args.port is None:
        raise KinrigError("puppet scan: --port PORT is required")
    if args.baud not in BAUD_RATES:
        raise KinrigError(f"--baud must be one of {BAUD_RATES}, got {args.baud}")
    config = PuppetConfig(None, "scan", None, BusConfig(port=args.port, baudrate=args.baud, latency_ms=args.latency_ms))
    with Driver(config, args.port) as driver:
        found = driver.scan()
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


def _reset(args: argparse.Namespace) -> int:
    from kinrig.servo import models as m
    from kinrig.servo.config import load_puppet_config
    from kinrig.servo.driver import Driver

    config = load_puppet_config(args.config)
    with Driver(config, args.port) as driver:
        driver.check()
        tripped = driver.tripped_watchdogs()
        driver.set_watchdogs(0, tripped)
        torque = {i: driver.read(i, m.TORQUE_ENABLE) for i in tripped}
    if not tripped:
        print(f"no servo on {driver.port_name} was stopped by its Bus Watchdog: nothing to clear")
        return 0
    for servo_id in tripped:
        state = "on (holding where it stopped)" if torque[servo_id] else "off"
        print(f"  {config.servo(servo_id).label}: Bus Watchdog cleared (was -1), torque {state}")
    print(f"cleared {len(tripped)} servo(s) on {driver.port_name}: 'kinrig puppet {args.config}' may run again")
    return 0


def _mirror(args: argparse.Namespace, config_path: Path) -> int:
    from kinrig.core.mjcf import build_model
    from kinrig.core.pose import rest_qpos
    from kinrig.io.bundle import load_bundle
    from kinrig.io.clip import read_clip
    from kinrig.io.paths import default_bundle
    from kinrig.io.robot import compile_robot
    from kinrig.servo.config import load_puppet_config
    from kinrig.servo.mirror import Mirror
    from kinrig.servo.play import fit_to_servos
    from kinrig.servo.worker import dof_addresses

    config = load_puppet_config(config_path)
    if args.loop < 1:
        raise KinrigError(f"--loop must be ≥ 1, got {args.loop}")
    character = args.bundle or config.character or default_bundle()
    # a MuJoCo model (a robot, or a MODEL.xml kinrig wrote) is used as it is; a bundle is built into one
    model = (
        compile_robot(character)
        if character.suffix.lower() == ".xml"
        else build_model(load_bundle(character), mesh=False)
    )
    rest = rest_qpos(model)
    sequence = None
    if args.play:
        # every servo's speed is checked before anything moves (or the port is even opened)
        index, servo_rest = dof_addresses(model, [s.dof for s in config.servos])
        sequence, factor, fastest = fit_to_servos(
            read_clip(args.play, model), config.servos, index, servo_rest, args.play, args.fit
        )
        if fastest is not None and factor > 1.0:
            print(
                f"fitted {args.play}: {factor:.3g}× slower ({fastest.servo.label} would turn at "
                f"{fastest.speed:.4g}°/s, max_speed {fastest.servo.max_speed:g}°/s): {sequence.duration:.3g} s",
                flush=True,
            )
    exit_on_sigterm()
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
