#!/usr/bin/env python3
"""IK benchmark: kinrig's dls / pinv / transpose against mink on the same cases, in the same run.

Characters (``--characters``, default ``armadillo,critter``): the course armadillo (handles 15 19 4 8) and the
bundled critter (its 5 handles), each on its own bundle's IK handles. Cases (issue 3): targets = the handle sites
after FK of seeded
random poses within ±25° of rest on every DOF; every solve starts at rest; tolerance 1e-4 × the mesh's
bounding-box diagonal. mink: one position-only ``FrameTask`` per handle site, ``solve_ik`` with daqp,
dt = 1 (a full Gauss–Newton step per iteration), iterated until the same tolerance.

Frames (issue 16): the same poses, each of the 4 handles with its position and its orientation (kinrig:
orientation weight 1; mink: FrameTask with position and orientation cost 1), tolerance 1e-4 × size and
1e-4 rad, both in the same run.

Collateral (issue 17): per character (critter, armadillo, hand) each handle's target is dragged by
(0.05, 0, 0.08) × size from rest with the viewer's settings; the figure is the share of joint motion outside the
dragged limb, with the default stiffness and with stiffness 1 (see ``collateral``). The same drags are timed
(``drag_cost``): with the default stiffness, with stiffness 1, and mink on the same targets (position-only
FrameTasks as above, the viewer solver's tolerance, as many steps as kinrig may take: 50 per sub-step × 2);
``stiffness_cost`` = default / stiffness-1 ms per solve, ``speedup_vs_mink`` = mink / default. Measured on
2026-12-16 (three runs, the machine shared with other agents, load average 1.1–1.5 on 2 cores), ms per solve
(median over the handles), default / stiffness 1 / mink: critter 0.47–0.54 / 0.46–0.60 / 19.1–20.3
(stiffness_cost 0.91–1.04, 35–42× mink), armadillo 0.267–0.271 / 0.233–0.236 / 1.09–1.15 (1.14–1.15,
4.1–4.3×: mink's 3 steps, no sub-steps or posture pull, against 5.5), hand 1.39–1.40 / 1.37–1.39 / 39.9–41.1
(1.00–1.01, 29×; no fingertip reaches, every solver runs to its cap of 100 steps).

Timing: each case is solved ``--repeat`` times and its fastest time kept (noise from other processes on a
shared machine only ever adds time); ms per solve is the median over cases, µs per iteration is the total
time over the total number of iterations. ``--json`` prints only the issue's summary object (one per character,
keyed by name, when there are several). The plot, of the first character (``--plot``, default
docs/ik_convergence.png without --json), shows the largest handle error against the
iteration for each method, median and quartiles over the cases.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kinrig.core.mjcf import build_model  # noqa: E402
from kinrig.core.naming import RigIndex  # noqa: E402
from kinrig.core.pose import rest_qpos  # noqa: E402
from kinrig.ik import METHODS, IKSolver  # noqa: E402
from kinrig.io.bundle import load_bundle  # noqa: E402
from kinrig.io.paths import character_bundle  # noqa: E402
from kinrig.scene.character import Character, load_character  # noqa: E402

CHARACTERS = "armadillo,critter"
SPREAD_DEG = 25.0
MAX_ITERS = 200
MINK_DAMPING = 1e-4  # mink's Levenberg–Marquardt damping; the fewest iterations among 1e-6 … 1e-2 here
PLOT_ITERS = 30
TURN_TOL = 1e-4  # radians: the frames case's orientation tolerance
LIMIT_SPAN_DEG = 30.0


def make_cases(model: mujoco.MjModel, sites: np.ndarray, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    rest = rest_qpos(model)
    cases = []
    for _ in range(count):
        data.qpos[:] = rest + np.radians(rng.uniform(-SPREAD_DEG, SPREAD_DEG, model.nv))
        mujoco.mj_kinematics(model, data)
        cases.append(data.site_xpos[sites].copy())
    return cases


def time_cases(solve: Callable[[np.ndarray], tuple[int, bool]], cases: list[np.ndarray], repeat: int) -> dict:
    """Per case: fastest time of ``repeat`` solves, iterations and convergence of the solve."""
    best = np.full(len(cases), np.inf)
    iterations = np.zeros(len(cases), dtype=int)
    converged = np.zeros(len(cases), dtype=bool)
    gc.disable()
    try:
        for _ in range(repeat):
            for c, target in enumerate(cases):
                start = time.perf_counter()
                iterations[c], converged[c] = solve(target)
                best[c] = min(best[c], time.perf_counter() - start)
    finally:
        gc.enable()
    return {
        "converged": int(converged.sum()),
        "median_iters": float(np.median(iterations)),
        "max_iters": int(iterations.max()),
        "ms_per_solve": float(np.median(best) * 1e3),
        "us_per_iter": float(best.sum() / max(iterations.sum(), 1) * 1e6),
    }


def from_rest(solver: IKSolver) -> Callable[[np.ndarray], tuple[int, bool]]:
    """A solve of ``solver`` from rest on its own data: target -> (iterations, converged)."""
    data = mujoco.MjData(solver.model)
    rest = rest_qpos(solver.model)

    def solve(target: np.ndarray) -> tuple[int, bool]:
        data.qpos[:] = rest
        result = solver.solve(data, target)
        return result.iterations, result.converged

    return solve


def kinrig_solver(model: mujoco.MjModel, method: str, tol: float, **options: float) -> tuple[IKSolver, Callable]:
    solver = IKSolver(model, None, method=method, tol=tol, max_iters=MAX_ITERS, **options)  # type: ignore[arg-type]
    return solver, from_rest(solver)


def mink_solver(model: mujoco.MjModel, sites: np.ndarray, tol: float, max_iters: int = MAX_ITERS) -> Callable:
    import mink

    configuration = mink.Configuration(model)
    tasks = [mink.FrameTask(model.site(s).name, "site", position_cost=1.0, orientation_cost=0.0) for s in sites]
    rest = rest_qpos(model)
    tol2 = tol * tol

    def solve(target: np.ndarray) -> tuple[int, bool]:
        configuration.update(rest)  # mj_kinematics + mj_comPos
        for task, point in zip(tasks, target, strict=True):
            task.set_target(mink.SE3.from_translation(point))
        for iteration in range(max_iters + 1):
            error = target - configuration.data.site_xpos[sites]
            if ((error * error).sum(axis=1) <= tol2).all():
                return iteration, True
            if iteration == max_iters:
                break
            velocity = mink.solve_ik(configuration, tasks, 1.0, "daqp", damping=MINK_DAMPING)
            configuration.integrate_inplace(velocity, 1.0)
        return max_iters, False

    return solve


def frame_cases(model: mujoco.MjModel, sites: np.ndarray, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The same seeded poses as :func:`make_cases`: (site positions, site orientations as quaternions w x y z)."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    rest = rest_qpos(model)
    bodies = model.site_bodyid[sites]
    cases = []
    for _ in range(count):
        data.qpos[:] = rest + np.radians(rng.uniform(-SPREAD_DEG, SPREAD_DEG, model.nv))
        mujoco.mj_kinematics(model, data)
        cases.append((data.site_xpos[sites].copy(), data.xquat[bodies].copy()))
    return cases


def frame_solvers(
    model: mujoco.MjModel, sites: np.ndarray, tol: float, turn_tol: float
) -> tuple[Callable[[tuple[np.ndarray, np.ndarray]], tuple[int, bool]], Callable | None]:
    """kinrig (4 handles with position and orientation, default stiffness) and mink (a FrameTask per handle,
    position and orientation cost 1), both stopping at position ≤ tol and angle ≤ turn_tol."""
    from kinrig.ik.frames import angle_between

    solver = IKSolver(model, None, tol=tol, orientation_tol=turn_tol, max_iters=MAX_ITERS)
    solver.orientation_weights = np.ones(solver.count)
    data = mujoco.MjData(model)
    rest = rest_qpos(model)

    def solve(case: tuple[np.ndarray, np.ndarray]) -> tuple[int, bool]:
        data.qpos[:] = rest
        result = solver.solve(data, case[0], case[1])
        return result.iterations, result.converged

    try:
        import mink
    except ImportError:
        return solve, None
    configuration = mink.Configuration(model)
    tasks = [mink.FrameTask(model.site(s).name, "site", position_cost=1.0, orientation_cost=1.0) for s in sites]
    bodies = model.site_bodyid[sites]
    tol2 = tol * tol

    def solve_mink(case: tuple[np.ndarray, np.ndarray]) -> tuple[int, bool]:
        positions, quats = case
        configuration.update(rest)
        for task, point, quat in zip(tasks, positions, quats, strict=True):
            task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(quat), point))
        for iteration in range(MAX_ITERS + 1):
            error = positions - configuration.data.site_xpos[sites]
            turned = angle_between(configuration.data.xquat[bodies], quats)
            if ((error * error).sum(axis=1) <= tol2).all() and (turned <= turn_tol).all():
                return iteration, True
            if iteration == MAX_ITERS:
                break
            velocity = mink.solve_ik(configuration, tasks, 1.0, "daqp", damping=MINK_DAMPING)
            configuration.integrate_inplace(velocity, 1.0)
        return MAX_ITERS, False

    return solve, solve_mink


COLLATERAL_CHARACTERS = ("critter", "armadillo", "hand")
DRAG = np.array([0.05, 0.0, 0.08])  # × the character's size, in the viewer's (upright, z-up) frame


def drag_targets(character: Character) -> list[np.ndarray]:
    """Per handle k: every handle's target at rest (held), handle k's moved by DRAG × size."""
    from kinrig.core.pose import reset_to_rest

    data = mujoco.MjData(character.model)
    reset_to_rest(character.model, data)
    cases = []
    for k in range(len(character.rig.handles)):
        targets = data.mocap_pos[character.index.mocap].copy()
        targets[k] += DRAG * character.rig.size()
        cases.append(targets)
    return cases


def viewer_solver(character: Character, **options: object) -> IKSolver:
    """An IKSolver with the viewer's settings (sub-steps, posture pull, default tolerance and iteration cap)."""
    from kinrig.scene.session import MAX_SUBSTEP, POSTURE

    size = character.rig.size()
    return IKSolver(character.model, max_substep=MAX_SUBSTEP * size, posture_weight=POSTURE, **options)  # type: ignore[arg-type]


def collateral(character: Character) -> dict[str, dict[str, object]]:
    """Per handle of the character: drag its target by DRAG × size from rest (the others held), solve once with
    the viewer's settings, and give the share of Σ|Δθ| that falls outside the dragged limb (the handle joint and
    its ancestors below the first one shared with another handle), with the default stiffness and with K = 1;
    ``own_limb``: the limb alone (everything else pinned) reaches the target."""
    from kinrig.core.pose import reset_to_rest
    from kinrig.ik.stiffness import limb

    rig, model, index = character.rig, character.model, character.index
    rest = rest_qpos(model)
    rows: dict[str, dict[str, object]] = {}
    for handle, targets in zip(rig.handles, drag_targets(character), strict=True):
        chain = limb(rig.parents, rig.handles, handle)
        outside = set(range(rig.num_joints)) - set(chain)
        row: dict[str, object] = {}
        for label, options in (("default", {}), ("stiffness_1", {"stiffness": 1.0}), ("own_limb", {"pinned": outside})):
            solver = viewer_solver(character, **options)
            data = mujoco.MjData(model)
            reset_to_rest(model, data)
            result = solver.solve(data, targets)
            moved = np.abs(data.qpos - rest)[index.qpos].sum(axis=1)
            share = float(1.0 - moved[chain].sum() / moved.sum()) if moved.sum() > 0 else 0.0
            if label == "own_limb":
                row[label] = bool(result.converged)
            else:
                row[label], row[f"{label}_converged"] = round(share, 4), bool(result.converged)
        rows[str(handle)] = row
    return rows


def drag_cost(character: Character, repeat: int) -> dict:
    """What the stiffness costs in time where it applies: the collateral drags (one per handle, from rest, the
    other handles held), timed as :func:`time_cases` does, with the default stiffness, with K = 1, and mink on
    the same targets (:func:`mink_solver`, with the viewer solver's tolerance and as many steps as it may take:
    its cap per sub-step × the drag's sub-steps; ``None`` without mink). ``stiffness_cost`` = default / K = 1
    ms per solve, ``speedup_vs_mink`` = mink / default."""
    from kinrig.ik.substeps import piece_count

    cases = drag_targets(character)
    keys = ("converged", "median_iters", "max_iters", "ms_per_solve")
    default, stiff_1 = viewer_solver(character), viewer_solver(character, stiffness=1.0)
    timed = {
        label: time_cases(from_rest(solver), cases, repeat)
        for label, solver in (("default", default), ("stiffness_1", stiff_1))
    }
    try:
        sites = character.index.site[character.rig.handles]
        assert default.max_substep is not None
        pieces = piece_count(np.zeros((1, 3)), DRAG[None] * character.rig.size(), default.max_substep)
        peer = time_cases(mink_solver(character.model, sites, default.tol, default.max_iters * pieces), cases, repeat)
    except ImportError:
        peer = None
    ms = timed["default"]["ms_per_solve"]
    return {
        "handles": len(cases),
        **{label: {k: row[k] for k in keys} for label, row in timed.items()},
        "mink": {k: peer[k] for k in keys} if peer else None,
        "stiffness_cost": ms / timed["stiffness_1"]["ms_per_solve"],
        "speedup_vs_mink": peer["ms_per_solve"] / ms if peer else None,
    }


def error_curves(solve_for: Callable[[int, np.ndarray], float], cases: list[np.ndarray], iters: int) -> np.ndarray:
    """(cases, iters + 1): the largest handle error after i iterations (a solve capped at i steps)."""
    return np.array([[solve_for(i, target) for i in range(iters + 1)] for target in cases])


def plot(curves: dict[str, np.ndarray], tol: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    for label, values in curves.items():
        x = np.arange(values.shape[1])
        low, mid, high = np.percentile(values, [25, 50, 75], axis=0)
        (line,) = axes.semilogy(x, mid, label=label, lw=2)
        axes.fill_between(x, low, high, color=line.get_color(), alpha=0.15, lw=0)
    axes.axhline(tol, color="k", ls="--", lw=1, label="tolerance")
    axes.set_xlabel("iteration")
    axes.set_ylabel("largest handle error (model units)")
    axes.set_title("IK on the armadillo: 50 random reachable targets (median, quartiles)")
    axes.set_ylim(bottom=tol * 1e-4)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py ik", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the summary object")
    parser.add_argument("--cases", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=7, help="solves per case; the fastest is kept")
    parser.add_argument(
        "--plot", type=Path, help="PNG of error against iteration (default without --json: docs/ik_convergence.png)"
    )
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument(
        "--characters", default=CHARACTERS, help=f"bundled critter or course bundles (default {CHARACTERS})"
    )
    args = parser.parse_args(argv)
    summaries = {}
    for number, name in enumerate(args.characters.split(",")):
        summaries[name] = bench_character(args, name, plot_default=number == 0)
    staged = {name: load_character(character_bundle(name), verbose=False) for name in COLLATERAL_CHARACTERS}
    shares = {name: collateral(character) for name, character in staged.items()}
    costs = {name: drag_cost(character, args.repeat) for name, character in staged.items()}
    output = summaries if len(summaries) > 1 else next(iter(summaries.values()))
    output["collateral"] = {n: {h: row["default"] for h, row in rows.items()} for n, rows in shares.items()}
    output["collateral_stiffness_1"] = {
        n: {h: row["stiffness_1"] for h, row in rows.items()} for n, rows in shares.items()
    }
    output["collateral_own_limb_reachable"] = {
        n: [h for h, row in rows.items() if row["own_limb"]] for n, rows in shares.items()
    }
    output["collateral_timing"] = costs
    if args.json:
        print(json.dumps(output))
    else:
        print(
            "\ncollateral share (joint motion outside the dragged limb), drag "
            f"({', '.join(f'{v:g}' for v in DRAG)}) × size, the viewer's settings; * = the limb alone can reach it"
        )
        for name, rows in shares.items():
            cells = "  ".join(
                f"{h}{'*' if row['own_limb'] else ''} {row['default']:.3f} ({row['stiffness_1']:.3f})"
                for h, row in rows.items()
            )
            print(f"  {name:<10} default stiffness (stiffness 1): {cells}")
        print(
            f"\nthe same drags timed, fastest of {args.repeat} each: ms per solve, median over the handles "
            "(median iterations, converged)"
        )
        print(f"  {'':<10}{'default':>20}{'stiffness 1':>20}{'mink':>20}{'default/K=1':>13}{'mink/default':>13}")
        for name, cost in costs.items():
            cells = "".join(
                f"{row['ms_per_solve']:>8.3f} ({row['median_iters']:>4g}, {row['converged']}/{cost['handles']})"
                if row
                else f"{'(not installed)':>20}"
                for row in (cost["default"], cost["stiffness_1"], cost["mink"])
            )
            speedup = f"{cost['speedup_vs_mink']:.1f}x" if cost["speedup_vs_mink"] else "-"
            print(f"  {name:<10}{cells}{cost['stiffness_cost']:>12.2f}x{speedup:>13}")
    return 0


def bench_character(args: argparse.Namespace, character: str, plot_default: bool) -> dict:
    """Run the cases on one character; print its table (unless --json) and return its summary object."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rig = load_bundle(character_bundle(character))
    model = build_model(rig)
    sites = RigIndex.from_model(model).site[rig.handles]
    tol = 1e-4 * float(np.linalg.norm(rig.vertices.max(axis=0) - rig.vertices.min(axis=0)))
    cases = make_cases(model, sites, args.cases, args.seed)

    results: dict[str, dict | None] = {}
    for method in METHODS:
        _, solve = kinrig_solver(model, method, tol)
        results[method] = time_cases(solve, cases, args.repeat)
    if not args.json:  # the general path: what weights, a posture term and joint ranges cost
        limited = build_model(rig.limited_around_rest(LIMIT_SPAN_DEG))
        for name, on, options in (
            ("dls, stiffness 1", model, {"stiffness": 1.0}),
            ("dls + weights", model, {"handle_weights": [2.0] + [1.0] * (len(rig.handles) - 1)}),
            ("dls + posture", model, {"posture_weight": 0.05}),
            (f"dls + ranges ±{LIMIT_SPAN_DEG:g}°", limited, {}),
        ):
            _, solve = kinrig_solver(on, "dls", tol, **options)
            results[name] = time_cases(solve, cases, args.repeat)
    try:
        results["mink"] = time_cases(mink_solver(model, sites, tol), cases, args.repeat)
    except ImportError:
        results["mink"] = None
    kinrig_frames, mink_frames = frame_solvers(model, sites, tol, TURN_TOL)
    framed = frame_cases(model, sites, args.cases, args.seed)
    frames = time_cases(kinrig_frames, framed, args.repeat)  # type: ignore[arg-type]
    frames_peer = time_cases(mink_frames, framed, args.repeat) if mink_frames else None  # type: ignore[arg-type]
    dls, peer = results["dls"], results["mink"]
    assert dls is not None
    speedup = peer["ms_per_solve"] / dls["ms_per_solve"] if peer else None

    summary = {
        "cases": args.cases,
        "kinrig": {k: dls[k] for k in ("converged", "ms_per_solve", "us_per_iter")},
        "mink": {k: peer[k] for k in ("converged", "ms_per_solve")} if peer else None,
        "speedup_vs_mink": speedup,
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
            f"IK benchmark: {character}, handles {rig.handles}, {args.cases} cases (±{SPREAD_DEG:g}° "
            f"of rest), tol {tol:.3g}, fastest of {args.repeat} per case"
        )
        print(
            f"{'solver':<24}{'converged':>10}{'med iters':>10}{'max iters':>10}{'ms/solve':>10}{'µs/iter':>9}"
            f"{'mink/this':>10}"
        )
        for name, row in results.items():
            if row is None:
                print(f"{name:<24}  (not installed: pip install -e '.[bench]')")
                continue
            ratio = f"{peer['ms_per_solve'] / row['ms_per_solve']:.1f}x" if peer else "-"
            label = name if name == "mink" else f"kinrig {name}"
            print(
                f"{label:<24}{row['converged']:>7}/{args.cases}{row['median_iters']:>10.1f}{row['max_iters']:>10}"
                f"{row['ms_per_solve']:>10.3f}{row['us_per_iter']:>9.1f}{ratio:>10}"
            )

    if not args.json:
        print(f"\nframes: the same cases with each handle's orientation too (angle tolerance {TURN_TOL:g} rad)")
        for name, row in (("kinrig dls (frames)", frames), ("mink (FrameTask, frames)", frames_peer)):
            if row is None:
                print(f"{name:<24}  (not installed)")
                continue
            ratio = f"{frames_peer['ms_per_solve'] / row['ms_per_solve']:.1f}x" if frames_peer else "-"
            print(
                f"{name:<24}{row['converged']:>7}/{args.cases}{row['median_iters']:>10.1f}{row['max_iters']:>10}"
                f"{row['ms_per_solve']:>10.3f}{row['us_per_iter']:>9.1f}{ratio:>10}"
            )

    default_plot = None if args.json or args.no_plot or not plot_default else ROOT / "docs" / "ik_convergence.png"
    target_path = (args.plot if plot_default else None) or default_plot
    if target_path is not None:
        curves = {}
        for label, method, options in (
            ("dls (adaptive λ, default stiffness)", "dls", {}),
            ("dls, stiffness 1", "dls", {"stiffness": 1.0}),
            ("dls, fixed α = 0.05 (the course's rule)", "dls", {"error_damping": 0.0, "alpha": 0.05}),
            ("pinv", "pinv", {}),
            ("transpose", "transpose", {}),
        ):
            solver, _ = kinrig_solver(model, method, 1e-12, **options)  # no early stop: the whole curve
            data = mujoco.MjData(model)

            def capped(iterations: int, target: np.ndarray, solver: IKSolver = solver, data=data) -> float:
                data.qpos[:] = rest_qpos(model)
                solver.max_iters = iterations
                return float(solver.solve(data, target).errors.max())

            curves[label] = error_curves(capped, cases, PLOT_ITERS)
        if peer:
            curves["mink"] = mink_curves(model, sites, cases, PLOT_ITERS)
        plot(curves, tol, target_path)
        if not args.json:
            print(f"wrote {target_path}")
    return summary


def mink_curves(model: mujoco.MjModel, sites: np.ndarray, cases: list[np.ndarray], iters: int) -> np.ndarray:
    """mink's largest handle error after each iteration, one run per case."""
    import mink

    configuration = mink.Configuration(model)
    tasks = [mink.FrameTask(model.site(s).name, "site", position_cost=1.0, orientation_cost=0.0) for s in sites]
    rows = []
    for target in cases:
        configuration.update(rest_qpos(model))
        for task, point in zip(tasks, target, strict=True):
            task.set_target(mink.SE3.from_translation(point))
        row = []
        for _ in range(iters + 1):
            row.append(float(np.linalg.norm(target - configuration.data.site_xpos[sites], axis=1).max()))
            velocity = mink.solve_ik(configuration, tasks, 1.0, "daqp", damping=MINK_DAMPING)
            configuration.integrate_inplace(velocity, 1.0)
        rows.append(row)
    return np.array(rows)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
