"""``kinrig servo-sim``: an emulated Protocol 2.0 servo bus on a pseudo-terminal."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinrig.commands import puppet_config_argument


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "servo-sim",
        help="serve an emulated Dynamixel bus on a pty (try the puppet without servos)",
        description="Serve emulated X-series servos on a pseudo-terminal: every Protocol 2.0 instruction an "
        "X-series answers (ping, read, write, reg write/action, factory reset, reboot, clear, backup, sync and "
        "bulk read/write, fast sync/bulk read), each model's control table from the e-Manual (ranges, "
        "EEPROM lock, error codes 0x04-0x07, indirect area), Status Return Level, Return Delay Time, Bus "
        "Watchdog, trapezoidal profiles, every operating mode, current/load and temperature. Prints the path "
        "to open (the pty, or --link) on the first line of stdout and runs until Ctrl-C. "
        "--faults injects faults: drop=P (replies lost), corrupt=P (bad CRC), late=P and late_ms=MS (late "
        "replies), lose=P (instructions lost on the way to the servos), alert=ID@SECONDS[:BITS] (hardware "
        "alert, e.g. 3@2.5:0x20), unplug=AT+FOR (the port "
        "vanishes at AT s for FOR s; use --link for a path that survives), block=ID@SECONDS[+FOR] (shaft "
        "blocked: stall current, heat, overload), obstacle=ID@SECONDS:TICK[:PRESS] (the shaft stops at TICK; "
        "pushed on into it, the current rises towards the stall current; PRESS 0-1: it presses back), "
        "temp=ID@SECONDS:DEG (temperature jump), thermal=SECONDS "
        "(thermal time constant, default 120), overload_s=SECONDS (stall time before Overload Error, default "
        "2), seed=N. Example: kinrig servo-sim --ids 1-12 --faults drop=0.1,corrupt=0.05",
    )
    parser.add_argument("--ids", default="1-12", help="servo ids, e.g. 1-12 or 1,3,5-7 (default 1-12)")
    parser.add_argument(
        "--model",
        default="XL430-W250",
        help="servo model of every id (default XL430-W250), or per id: 1-4=XM430-W350,5=XL430-W250",
    )
    parser.add_argument(
        "--config",
        type=puppet_config_argument,
        help="emulate this puppet config's servos (ids, models, baud rate, at rest); a path or a bundled name "
        "(critter); --baud overrides its baud rate",
    )
    parser.add_argument("--faults", default="", help="fault injection, e.g. drop=0.1,corrupt=0.05,alert=3@2")
    parser.add_argument("--link", type=Path, help="also make this symlink to the pty (stable across unplug)")
    parser.add_argument("--position", type=float, help="initial present position of every servo (ticks)")
    parser.add_argument("--baud", type=int, help="the servos' baud rate at start (default: the config's, else 1000000)")
    parser.add_argument(
        "--wire-baud", type=int, metavar="BAUD", help="delay replies by the time the bytes take on a wire at BAUD"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from kinrig.servo.config import load_puppet_config
    from kinrig.servo.emulator import Emulator, parse_faults, parse_ids, parse_models, serve
    from kinrig.servo.emulator.spec import PuppetBus

    model = parse_models(args.model)
    positions: dict[int, float] | None = None
    baudrate = 1_000_000
    if args.config:
        bus = PuppetBus.of(load_puppet_config(args.config))
        ids, model, positions, baudrate = bus.ids, bus.models, bus.positions, bus.baudrate
    else:
        ids = parse_ids(args.ids)
        if args.position is not None:
            positions = {i: args.position for i in ids}
    faults = parse_faults(args.faults)
    # a long-running bus keeps only the newest goals in its log
    emulator = Emulator(
        ids,
        model=model,
        faults=faults,
        link=args.link,
        positions=positions,
        log_limit=10_000,
        wire_baud=args.wire_baud,
        baudrate=args.baud if args.baud is not None else baudrate,
    )
    banner = f"kinrig servo-sim: {len(ids)} servos (ids {ids[0]}…{ids[-1]}); Ctrl-C to stop"
    return serve(emulator, banner=banner)
