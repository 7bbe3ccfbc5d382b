"""The IK convergence plot (docs/ik_convergence.png): the largest handle error against the iteration.

Per method, median and quartiles over the cases; kinrig's solvers are run capped at i iterations for each i
(with no early stop), mink is stepped once per point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bench.peers import MinkPeer
from kinrig.core.pose import rest_qpos
from kinrig.ik import IKSolver

ITERATIONS = 30
METHODS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("dls (adaptive λ, default stiffness)", "dls", {}),
    ("dls, stiffness 1", "dls", {"stiffness": 1.0}),
    ("dls, fixed α = 0.05 (the course's rule)", "dls", {"error_damping": 0.0, "alpha": 0.05}),
    ("pinv", "pinv", {}),
    ("transpose", "transpose", {}),
)


def kinrig_curves(solver: IKSolver, cases: list[np.ndarray]) -> np.ndarray:
    """(cases, ITERATIONS + 1): the largest handle error after i iterations."""
    data = mujoco.MjData(solver.model)
    rest = rest_qpos(solver.model)
    rows = []
    for target in cases:
        row = []
        for iterations in range(ITERATIONS + 1):
            data.qpos[:] = rest
            solver.max_iters = iterations
            row.append(float(solver.solve(data, target).errors.max()))
        rows.append(row)
    return np.array(rows)


def mink_curves(model: mujoco.MjModel, sites: np.ndarray, cases: list[np.ndarray]) -> np.ndarray:
    peer = MinkPeer(model, sites)
    rows = []
    for target in cases:
        peer.start(rest_qpos(model))
        peer.aim(target)
        row = []
        for _ in range(ITERATIONS + 1):
            row.append(float(peer.errors(target).max()))
            peer.step()
        rows.append(row)
    return np.array(rows)


def plot_convergence(
    name: str, model: mujoco.MjModel, sites: np.ndarray, cases: list[np.ndarray], tol: float, path: Path, mink: bool
) -> None:
    """The plot of character ``name``'s ``cases`` (with mink's curve if ``mink``) written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = {
        label: kinrig_curves(IKSolver(model, None, method=method, tol=1e-12, **options), cases)
        for label, method, options in METHODS
    }
    if mink:
        curves["mink"] = mink_curves(model, sites, cases)
    figure, axes = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    for label, values in curves.items():
        x = np.arange(values.shape[1])
        low, mid, high = np.percentile(values, [25, 50, 75], axis=0)
        (line,) = axes.semilogy(x, mid, label=label, lw=2)
        axes.fill_between(x, low, high, color=line.get_color(), alpha=0.15, lw=0)
    axes.axhline(tol, color="k", ls="--", lw=1, label="tolerance")
    axes.set_xlabel("iteration")
    axes.set_ylabel("largest handle error (model units)")
    axes.set_title(f"IK on the {name}: {len(cases)} random reachable targets (median, quartiles)")
    axes.set_ylim(bottom=tol * 1e-4)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
