"""``python -m jaxmotion``: interpolate the bundled real trajectory and print a summary."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def summary(positions, quaternions, **kwargs) -> dict:
    """Interpolate and measure: pairs, admissible count, interpolation error, G1 defect."""
    import jax.numpy as jnp

    from ._diagnostics import g1_check, interpolation_error
    from ._interpolate import interpolate
    from ._status import PairStatus

    motion = interpolate(positions, quaternions, **kwargs)
    pos_err, rot_err = interpolation_error(motion, positions, quaternions)
    g1 = g1_check(motion)
    admissible = np.asarray(motion.admissible)
    status = np.asarray(motion.status)
    # G1 defect over the knots whose neighbouring pairs are admissible.
    ok_pair = np.repeat(admissible, 2)[: 2 * len(admissible)]
    knot_ok = ok_pair[:-1] & ok_pair[1:]
    defect = np.asarray(g1.defect)
    return {
        "poses": int(len(positions)),
        "pairs": int(admissible.size),
        "admissible": int(admissible.sum()),
        "status_counts": {PairStatus(c).name: int((status == c).sum()) for c in np.unique(status)},
        "max_position_error": float(jnp.max(pos_err)),
        "max_rotation_error_rad": float(jnp.max(rot_err)),
        "max_g1_defect_admissible": float(defect[knot_ok].max()) if knot_ok.any() else float("nan"),
        "dtype": str(motion.quat_control.dtype),
    }


def _print_summary(title: str, s: dict) -> None:
    print(title)
    print(f"  poses {s['poses']}, pairs {s['pairs']}, admissible {s['admissible']} "
          f"({100.0 * s['admissible'] / max(s['pairs'], 1):.1f}%)")
    print("  status: " + ", ".join(f"{k} {v}" for k, v in s["status_counts"].items()))
    print(f"  interpolation error: position {s['max_position_error']:.2e}, "
          f"rotation {s['max_rotation_error_rad']:.2e} rad")
    print(f"  G1 defect (max over knots between admissible pairs): {s['max_g1_defect_admissible']:.2e}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxmotion", description=__doc__)
    parser.add_argument("--stride", type=int, default=1, help="use every K-th pose (default 1)")
    args = parser.parse_args(argv)
    if args.stride < 1:
        parser.error("--stride: expected a positive integer")

    import jax

    jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose float64
    from ._formats import load_example

    poses = load_example(args.stride)
    _print_summary(f"TUM freiburg1_xyz ground truth (bundled), stride {args.stride}, default estimates",
                   summary(poses.positions, poses.quaternions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
