"""The CLI on large pose files: wall time and peak memory against the number of lines.

Writes synthetic TUM files (a smooth motion at 100 Hz, 4-6 decimals as in real files) of
10^4 ... 10^6 lines and runs ``jaxmotion interpolate FILE -o OUT.npz`` (retimed, float64)
in a fresh process each, which reports its own peak resident memory (VmHWM). Each run
compiles from scratch: the command's persistent compilation cache is turned off
(JAXMOTION_COMPILE_CACHE=0, and JAX_COMPILATION_CACHE_DIR is not passed on).

    python benchmarks/bench_large_file.py [--lines 10000 100000 1000000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import SmoothMotion  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def write_tum(path: Path, n: int) -> None:
    motion = SmoothMotion(np.random.default_rng(0))
    s = 0.01 * np.arange(n)
    q = motion.quaternion(s)
    data = np.column_stack([1.3e9 + s, motion.position(s), q[:, 1:], q[:, :1]])
    np.savetxt(path, data, fmt="%.6f %.4f %.4f %.4f %.6f %.6f %.6f %.6f", header="synthetic TUM", comments="# ")


PEAK = ("import sys\nfrom jaxmotion._cli import main\ntry:\n    rc = main(sys.argv[1:])\nexcept SystemExit as e:\n"
        "    rc = e.code\nprint(next(ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmHWM')))\n"
        "sys.exit(rc)")


def run_cli(args: list[str]) -> tuple[int, float, float]:
    """(exit code, wall seconds, peak RSS in MB) of the jaxmotion command with ``args``, in a
    fresh process that reports its own peak (VmHWM; ru_maxrss would include this process')."""
    start = time.perf_counter()
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAXMOTION_COMPILE_CACHE"] = "0"
    run = subprocess.run([sys.executable, "-c", PEAK, *args], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    return run.returncode, wall, int(run.stdout.strip().splitlines()[-1]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, nargs="+", default=[10_001, 100_001, 1_000_001])
    parser.add_argument("--json", default=str(RESULTS / "bench_large_file.json"))
    args = parser.parse_args()
    _, _, baseline = run_cli(["--help"])
    print(f"python -m jaxmotion --help alone: peak {baseline:.0f} MB")
    print(f"{'lines':>9} {'file MB':>8} {'wall s':>7} {'peak MB':>8} {'KB/pose':>8} {'out MB':>7} {'rc':>3}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.lines:
            src, out = Path(tmp) / f"poses_{n}.txt", Path(tmp) / f"motion_{n}.npz"
            write_tum(src, n)
            rc, wall, peak = run_cli(["interpolate", str(src), "-o", str(out), "--trim", "--no-progress"])
            size_in, size_out = src.stat().st_size / 1e6, (out.stat().st_size / 1e6 if out.exists() else 0.0)
            per_pose = (peak - baseline) * 1024 / n
            rows.append(dict(lines=n, file_mb=size_in, wall_s=wall, peak_mb=peak, kb_per_pose=per_pose,
                             out_mb=size_out, rc=rc))
            print(f"{n:>9} {size_in:>8.1f} {wall:>7.1f} {peak:>8.0f} {per_pose:>8.2f} {size_out:>7.1f} {rc:>3}",
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
