"""IK: kinrig's dls / pinv / transpose against mink on the same random reachable targets, in the same run.

Characters (``--characters``, default ``armadillo,critter``), each on its own bundle's IK handles. Cases:
targets = the handle sites after FK of seeded random poses within ±25° of rest on every DOF; every solve
starts at rest; tolerance 1e-4 × the mesh's bounding-box diagonal. mink (:mod:`bench.peers`): position-only
tasks, iterated until the same tolerance.

Frames: the same poses, each handle with its position and its orientation (kinrig: orientation weight 1;
mink: orientation cost 1), tolerance 1e-4 × size and 1e-4 rad.

Drags (:mod:`bench.ik_drag`): per character (critter, armadillo, hand) each handle's target dragged by
(0.05, 0, 0.08) × size from rest with the viewer's settings: the share of joint motion outside the dragged
limb (``collateral``), and the same drags timed beside mink (``collateral_timing``).

Robots (``--robots``, default ``op3,toddlerbot``; the shared ``../shared/data/robots``, skipped when absent):
the MJCF loaded as it is with kinrig's handles (:func:`kinrig.io.robot_rig.load_robot_rig`), targets = the
handle sites after FK of seeded poses within ±25° of the posture on every hinge (clipped to its range; the free
root at the posture); both solvers may move the free root; tolerance 1e-4 × the model's size L; mink with the
same sites as tasks, the model's ranges as its limits.

Timing: :func:`bench.timing.fastest_per_case` over ``--repeat`` rounds; ms per solve is the median over
cases, µs per iteration the total time over the total number of iterations. ``--json`` prints the summary
object, one per character keyed by name (the bare summary with a single character), beside the drag figures.
Without ``--json``, the general path's costs too (weights, posture, joint ranges) and the convergence plot of
the first character (``--plot``, default docs/ik_convergence.png; :mod:`bench.ik_plot`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bench import characters, ik_drag, ik_plot
from bench.figures import Table, cell, pick, ratio
from bench.ik_timing import from_rest, mink_from_rest, timed
from bench.peers import MinkPeer
from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_qpos
from kinrig.ik import METHODS, IKSolver
from kinrig.io.robot_rig import load_robot_rig

CHARACTERS = "armadillo,critter"
ROBOTS = "op3,toddlerbot"
SPREAD_DEG = 25.0
MAX_ITERS = 200
TURN_TOL = 1e-4  # radians: the frames case's orientation tolerance
LIMIT_SPAN_DEG = 30.0


def cases(model: mujoco.MjModel, sites: np.ndarray, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded random poses: (handle site positions, their bodies' orientations as quaternions w x y z)."""
    data = mujoco.MjData(model)
    bodies = model.site_bodyid[sites]
    out = []
    for qpos in characters.seeded_qpos(model, count, np.radians(SPREAD_DEG), seed):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        out.append((data.site_xpos[sites].copy(), data.xquat[bodies].copy()))
    return out


def robot_cases(model: mujoco.MjModel, sites: np.ndarray, count: int, seed: int) -> list[np.ndarray]:
    """Seeded poses of a robot: every hinge and slide within ±SPREAD_DEG of the posture (clipped to its range),
    balls and the free root at the posture; the handle sites' positions at each."""
    rng = np.random.default_rng(seed)
    rest = rest_qpos(model)
    spread = np.radians(SPREAD_DEG)
    data = mujoco.MjData(model)
    scalar = [
        j
        for j in range(model.njnt)
        if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    ]
    address = model.jnt_qposadr[scalar]
    low, high = rest[address] - spread, rest[address] + spread
    ranged = model.jnt_limited[scalar].astype(bool)
    low[ranged] = np.maximum(low[ranged], model.jnt_range[scalar][ranged, 0])
    high[ranged] = np.minimum(high[ranged], model.jnt_range[scalar][ranged, 1])
    out = []
    for _ in range(count):
        data.qpos[:] = rest
        data.qpos[address] = rng.uniform(low, high)
        mujoco.mj_kinematics(model, data)
        out.append(data.site_xpos[sites].copy())
    return out


def bench_robot(args: argparse.Namespace, name: str) -> dict[str, Any] | None:
    """One shared robot's position cases beside mink (None when the shared robots are absent)."""
    path = characters.robot_path(name)
    if path is None:
        return None
    rig = load_robot_rig(path)
    model, index = rig.model, rig.index
    sites = index.site[index.handles]
    solver = kinrig_solver(model, "dls", 1.0)
    tol = 1e-4 * solver.size
    solver.tol = tol
    positions = robot_cases(model, sites, args.cases, args.seed)
    dls = timed(from_rest(solver), positions, args.repeat)
    try:
        peer = timed(mink_from_rest(MinkPeer(model, sites), rest_qpos(model), tol, MAX_ITERS), positions, args.repeat)
    except ImportError:
        peer = None
    if not args.json:
        print(
            f"\nIK benchmark: robot {name} ({path.name}), handles {', '.join(index.handle_names)}, {args.cases} cases "
            f"(±{SPREAD_DEG:g}° of the posture), tol {tol:.3g}, fastest of {args.repeat} per case"
        )
        print_rows({"kinrig dls": dls, "mink": peer}, peer, args.cases)
    return {
        "cases": args.cases,
        "kinrig": {k: dls[k] for k in ("converged", "ms_per_solve", "us_per_iter")},
        "mink": {k: peer[k] for k in ("converged", "ms_per_solve")} if peer else None,
        "speedup_vs_mink": peer["ms_per_solve"] / dls["ms_per_solve"] if peer else None,
    }


def kinrig_solver(model: mujoco.MjModel, method: str, tol: float, **options: Any) -> IKSolver:
    return IKSolver(model, None, method=method, tol=tol, max_iters=MAX_ITERS, **options)


def bench_character(args: argparse.Namespace, name: str, plot_to: Path | None) -> dict[str, Any]:
    """One character's cases: its table (unless --json) and its summary object."""
    rig = characters.rig(name)
    model = build_model(rig)
    sites = RigIndex.from_model(model).site[rig.handles]
    rest = rest_qpos(model)
    tol = 1e-4 * float(np.linalg.norm(rig.vertices.max(axis=0) - rig.vertices.min(axis=0)))
    framed = cases(model, sites, args.cases, args.seed)
    positions = [p for p, _ in framed]

    rows: dict[str, dict[str, Any] | None] = {
        method: timed(from_rest(kinrig_solver(model, method, tol)), positions, args.repeat) for method in METHODS
    }
    if not args.json:  # the general path: what weights, a posture term and joint ranges cost
        limited = build_model(rig.limited_around_rest(LIMIT_SPAN_DEG))
        for label, on, options in (
            ("dls, stiffness 1", model, {"stiffness": 1.0}),
            ("dls + weights", model, {"handle_weights": [2.0] + [1.0] * (len(rig.handles) - 1)}),
            ("dls + posture", model, {"posture_weight": 0.05}),
            (f"dls + ranges ±{LIMIT_SPAN_DEG:g}°", limited, {}),
        ):
            rows[label] = timed(from_rest(kinrig_solver(on, "dls", tol, **options)), positions, args.repeat)
    try:
        peer = timed(mink_from_rest(MinkPeer(model, sites), rest, tol, MAX_ITERS), positions, args.repeat)
    except ImportError:
        peer = None
    rows["mink"] = peer
    frame_solver = IKSolver(model, None, tol=tol, orientation_tol=TURN_TOL, max_iters=MAX_ITERS)
    frame_solver.orientation_weights = np.ones(frame_solver.count)
    frames = timed(from_rest(frame_solver, frames=True), framed, args.repeat)
    frames_peer = None
    if peer is not None:
        turning = MinkPeer(model, sites, orientation_cost=1.0)
        frames_peer = timed(mink_from_rest(turning, rest, tol, MAX_ITERS, turn_tol=TURN_TOL), framed, args.repeat)
    dls = rows["dls"]
    assert dls is not None
    summary = {
        "cases": args.cases,
        "kinrig": {k: dls[k] for k in ("converged", "ms_per_solve", "us_per_iter")},
        "mink": {k: peer[k] for k in ("converged", "ms_per_solve")} if peer else None,
        "speedup_vs_mink": peer["ms_per_solve"] / dls["ms_per_solve"] if peer else None,
        "frames": {
            "cases": args.cases,
            "converged": frames["converged"],
            "ms_per_solve": frames["ms_per_solve"],
            "mink_converged": frames_peer["converged"] if frames_peer else None,
            "mink_ms_per_solve": frames_peer["ms_per_solve"] if frames_peer else None,
            "speedup_vs_mink": frames_peer["ms_per_solve"] / frames["ms_per_solve"] if frames_peer else None,
        },
    }
    if not args.json:
        print(
            f"IK benchmark: {name}, handles {rig.handles}, {args.cases} cases (±{SPREAD_DEG:g}° of rest), "
            f"tol {tol:.3g}, fastest of {args.repeat} per case"
        )
        print_rows({f"kinrig {k}" if k != "mink" else k: v for k, v in rows.items()}, peer, args.cases)
        print(f"\nframes: the same cases with each handle's orientation too (angle tolerance {TURN_TOL:g} rad)")
        print_rows({"kinrig dls (frames)": frames, "mink (frames)": frames_peer}, frames_peer, args.cases)
    if plot_to is not None:
        ik_plot.plot_convergence(name, model, sites, positions, tol, plot_to, mink=peer is not None)
        if not args.json:
            print(f"wrote {plot_to}")
    return summary


def print_rows(rows: dict[str, dict[str, Any] | None], peer: dict[str, Any] | None, count: int) -> None:
    print(
        f"{'solver':<24}{'converged':>10}{'med iters':>10}{'max iters':>10}{'ms/solve':>10}{'µs/iter':>9}"
        f"{'mink/this':>10}"
    )
    for label, row in rows.items():
        if row is None:
            print(f"{label:<24}  (not installed: pip install -e '.[bench]')")
            continue
        speedup = f"{peer['ms_per_solve'] / row['ms_per_solve']:.1f}x" if peer else "-"
        print(
            f"{label:<24}{row['converged']:>7}/{count}{row['median_iters']:>10.1f}{row['max_iters']:>10}"
            f"{row['ms_per_solve']:>10.3f}{row['us_per_iter']:>9.1f}{speedup:>10}"
        )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py ik", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the summary object")
    parser.add_argument("--cases", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=7, help="solves per case; the fastest is kept")
    parser.add_argument("--plot", type=Path, help="PNG of error against iteration (default without --json: docs/…)")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--characters", default=CHARACTERS, help=f"bundled critter or course bundles ({CHARACTERS})")
    parser.add_argument("--robots", default=ROBOTS, help=f"shared robots, '' for none ({ROBOTS})")
    args = parser.parse_args(argv)
    if args.cases < 1 or args.repeat < 1:
        parser.error("--cases and --repeat must be at least 1")
    default_plot = None if args.json or args.no_plot else characters.ROOT / "docs" / "ik_convergence.png"
    summaries = {}
    for number, name in enumerate(args.characters.split(",")):
        summaries[name] = bench_character(args, name, (args.plot or default_plot) if number == 0 else None)
    for name in filter(None, args.robots.split(",")):
        robot = bench_robot(args, name)
        if robot is not None:
            summaries[name] = robot
    output: dict[str, Any] = summaries if len(summaries) > 1 else next(iter(summaries.values()))
    output.update(ik_drag.measure(args.repeat, quiet=args.json))
    if args.json:
        print(json.dumps(output))
    return 0


def table(result: dict[str, Any]) -> Table:
    """ms per solve (median over the cases) and mink / kinrig, per character and case set."""
    summaries = {k: v for k, v in result.items() if isinstance(v, dict) and "kinrig" in v} or {"": result}
    rows = []
    for name, s in summaries.items():
        peer, count = s["mink"] or {}, s["cases"]
        rows.append(table_row(f"{name} positions", count, s["kinrig"], peer.get("ms_per_solve"), peer.get("converged")))
        if "frames" not in s:
            continue  # a robot: positions only
        frames = s["frames"]
        mink_frames = (frames["mink_ms_per_solve"], frames["mink_converged"])
        rows.append(table_row(f"{name} frames (position + orientation)", count, frames, *mink_frames))
    for name, cost in result.get("collateral_timing", {}).items():
        peer = cost["mink"] or {}
        label = f"{name} drags, the viewer's settings"
        rows.append(table_row(label, cost["handles"], cost["default"], peer.get("ms_per_solve"), peer.get("converged")))
    return Table(
        ["case", "kinrig ms/solve", "converged", "mink ms/solve", "mink converged", "mink / kinrig"],
        rows,
        "Fastest of 7 solves per case (`--repeat`), median over the cases (50 random targets, or one drag per "
        "handle). Goal: mink / kinrig well above 1.",
    )


def table_row(label: str, count: int, ours: dict[str, Any], mink_ms: float | None, mink_ok: int | None) -> list[str]:
    speedup = mink_ms / ours["ms_per_solve"] if mink_ms else None
    converged = f"{mink_ok}/{count}" if mink_ok is not None else "–"
    return [
        label,
        cell(ours["ms_per_solve"], 3),
        f"{ours['converged']}/{count}",
        cell(mink_ms, 3),
        converged,
        ratio(speedup),
    ]


def headline(result: dict[str, Any]) -> dict[str, float]:
    """The speedups over mink and kinrig's ms per solve."""
    return pick(result, "speedup_vs_mink", "kinrig.ms_per_solve", "frames.ms_per_solve", "default.ms_per_solve")
