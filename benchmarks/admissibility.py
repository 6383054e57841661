"""Admissible share of pairs with the default estimates, by estimator, on real and smooth data.

    python benchmarks/admissibility.py

Prints the tables of docs/guides/estimates.md. Smooth data: 200 random
motions of 21 poses (tests/helpers.py's SmoothMotion) at several sampling steps h.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxmotion as jm  # noqa: E402
from jaxmotion._examples import load_example  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import SmoothMotion  # noqa: E402

ESTIMATORS = {"ProjectedBessel (default)": jm.ProjectedBessel(), "LogBessel": jm.LogBessel()}


def main() -> None:
    print("TUM freiburg1_xyz, share of admissible pairs")
    print(f"{'stride':>6} {'pairs':>6} " + " ".join(f"{k:>26}" for k in ESTIMATORS))
    for stride in (1, 2, 5, 10, 20, 50, 100):
        poses = load_example(stride)
        row = []
        for est in ESTIMATORS.values():
            mo = jm.interpolate(poses.positions, poses.quaternions, quaternion_estimator=est)
            row.append(float(np.mean(np.asarray(mo.admissible))))
        print(f"{stride:>6} {len(poses.times) // 2:>6} " + " ".join(f"{100 * r:>25.1f}%" for r in row))

    print("\nsmooth random motions (200 x 21 poses): admissible share, all pairs / first pair")
    rng = np.random.default_rng(1)
    motions = [SmoothMotion(rng) for _ in range(200)]
    for h in (0.2, 0.1, 0.05, 0.025):
        data = [m.samples(h, 21) for m in motions]
        p = np.stack([d[0] for d in data])
        q = np.stack([d[1] for d in data])
        cells = []
        for est in ESTIMATORS.values():
            adm = np.asarray(jm.interpolate(p, q, quaternion_estimator=est).admissible)
            cells.append(f"{100 * adm.mean():6.1f}% / {100 * adm[:, 0].mean():5.1f}%")
        print(f"  h = {h:<6} " + "   ".join(f"{k}: {c}" for k, c in zip(ESTIMATORS, cells)))


if __name__ == "__main__":
    main()
