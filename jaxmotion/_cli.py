"""The ``jaxmotion`` command: ``demo``, ``interpolate``, ``check``.

User errors (bad files, bad options) print one line ``jaxmotion: error: ...`` naming the
file, the line where there is one, and what was expected, and exit with status 1 (2 for a
malformed command line); outputs are written atomically, so a failed run leaves none.
``check`` exits 3 when some pair is inadmissible.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from contextlib import contextmanager

import numpy as np

EXIT_ERROR, EXIT_USAGE, EXIT_INADMISSIBLE = 1, 2, 3
FORMATS = ("tum", "euroc", "kitti", "csv")


class UserError(Exception):
    """A problem with the user's input or options: reported in one line, no traceback."""


# --- reporting --------------------------------------------------------------------------
class Reporter:
    """Progress on stderr (only when it is a terminal, or forced): a bar for reading files,
    one line per stage with its time."""

    def __init__(self, enabled: bool):
        self.enabled = enabled

    def bar(self, label: str):
        if not self.enabled:
            return None

        def update(fraction: float) -> None:
            filled = int(30 * fraction)
            sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:5.1f}%")
            if fraction >= 1.0:
                sys.stderr.write("\n")
            sys.stderr.flush()

        return update

    @contextmanager
    def stage(self, label: str):
        start = time.perf_counter()
        if self.enabled:
            sys.stderr.write(f"{label} ...")
            sys.stderr.flush()
        yield
        if self.enabled:
            sys.stderr.write(f" {time.perf_counter() - start:.1f} s\n")


def summary(motion, positions, quaternions) -> dict:
    """Pairs, admissible count, status counts, interpolation error, G1 defect of ``motion``
    (one motion) built through ``positions``/``quaternions``."""
    from ._diagnostics import g1_check, interpolation_error
    from ._status import PairStatus

    pos_err, rot_err = interpolation_error(motion, positions, quaternions)
    admissible = np.asarray(motion.admissible)
    status = np.asarray(motion.status)
    # G1 defect over the knots whose neighbouring pairs are both admissible.
    ok_pair = np.repeat(admissible, 2)
    knot_ok = ok_pair[:-1] & ok_pair[1:]
    defect = np.asarray(g1_check(motion).defect)
    return {
        "poses": int(len(positions)),
        "pairs": int(admissible.size),
        "admissible": int(admissible.sum()),
        "status_counts": {PairStatus(c).name: int((status == c).sum()) for c in np.unique(status)},
        "max_position_error": float(np.max(pos_err)),
        "max_rotation_error_rad": float(np.max(rot_err)),
        "max_g1_defect_admissible": float(defect[knot_ok].max()) if knot_ok.any() else float("nan"),
        "dtype": str(motion.quat_control.dtype),
    }


def print_summary(title: str, s: dict) -> None:
    share = 100.0 * s["admissible"] / max(s["pairs"], 1)
    print(title)
    # G1 defect: max over knots between admissible pairs; errors: max over the poses (file units, rad)
    print(f"  {'poses':>7} {'pairs':>7} {'admissible':>16} {'G1 defect':>10} {'pos. error':>10} {'rot. error':>10}")
    print(f"  {s['poses']:>7} {s['pairs']:>7} {s['admissible']:>7} ({share:5.1f}%) "
          f"{s['max_g1_defect_admissible']:>10.2e} {s['max_position_error']:>10.2e} "
          f"{s['max_rotation_error_rad']:>10.2e}")
    print("  status: " + ", ".join(f"{k} {v}" for k, v in s["status_counts"].items()))


def print_pairs(motion, limit: int | None) -> None:
    """One line per pair: poses, status and ρ1, σ0, σ2, λ1 (the first ``limit`` inadmissible
    pairs when ``limit`` is given, else all pairs)."""
    from ._status import PairStatus

    status = np.asarray(motion.status)
    params = np.stack([np.asarray(getattr(motion, k)) for k in ("rho1", "sigma0", "sigma2", "lam1")], -1)
    rows = np.arange(status.size) if limit is None else np.flatnonzero(~np.asarray(motion.admissible))
    print(f"  {'pair':>6} {'poses':>13} {'status':<20} {'rho1':>10} {'sigma0':>10} {'sigma2':>10} {'lam1':>10}")
    for k in rows[: limit if limit is not None else None]:
        p = params[k]
        print(f"  {k:>6} {f'{2 * k}-{2 * k + 2}':>13} {PairStatus(int(status[k])).name:<20} "
              f"{p[0]:>10.4g} {p[1]:>10.4g} {p[2]:>10.4g} {p[3]:>10.4g}")
    if limit is not None and rows.size > limit:
        print(f"  ... {rows.size - limit} more inadmissible pairs (--all lists every pair)")


# --- reading ----------------------------------------------------------------------------
def detect_format(path: str) -> str:
    """tum, euroc, kitti or csv from the first data line of ``path``: a header naming x,y,z →
    csv; 12 whitespace-separated numbers → kitti; else whitespace-separated → tum;
    comma-separated numbers → euroc."""
    from ._formats import _data_lines  # read as the readers read (comments, a byte-order mark, bytes not UTF-8)

    for _, text in _data_lines(path):
        first = text.replace(",", " ").split()[0]
        try:
            float(first)
        except ValueError:
            return "csv"
        if "," in text and len(text.split(",")) >= 8:
            return "euroc"
        return "kitti" if len(text.split()) == 12 else "tum"
    return "tum"


def _line_of(path: str, fmt: str, index: int) -> int:
    """The file line that holds pose ``index`` (re-read; only for error messages)."""
    from ._formats import _data_lines

    lines = _data_lines(path)
    if fmt == "csv":
        next(lines, None)  # the header
    for i, (lineno, _) in enumerate(lines):
        if i == index:
            return lineno
    return -1


def read_poses(path: str, fmt: str | None, stride: int, trim: bool, reporter: Reporter, drop_repeats: bool = False,
               times: str | None = None, check_count: bool = True):
    """Poses of ``path`` (stride, repeats, trim and count checked) and the format read;
    ``times``: a KITTI times file; ``check_count=False`` (a reference whose timestamps alone
    are used): any number of poses, repeats kept."""
    from ._formats import read_csv, read_euroc, read_kitti, read_tum
    from ._validate import repeated_poses

    if not os.path.isfile(path):
        raise UserError(f"{path}: no such file")
    fmt = fmt or detect_format(path)
    if times is not None and fmt != "kitti":
        raise UserError(f"--times: only for KITTI files (they hold no timestamps); {path} is {fmt}")
    if times is not None and not os.path.isfile(times):
        raise UserError(f"{times}: no such file (--times)")
    reader = {"tum": read_tum, "euroc": read_euroc, "csv": read_csv,
              "kitti": lambda p, progress: read_kitti(p, times, progress=progress)}[fmt]
    try:
        poses = reader(path, progress=reporter.bar(f"reading {os.path.basename(path)} ({fmt})"))
    except ValueError as err:
        raise UserError(str(err)) from None
    sel = slice(None, None, stride)
    poses = type(poses)(*(a[sel] for a in poses))
    if not check_count:
        return poses, fmt
    repeats = np.asarray(repeated_poses(poses.positions, poses.quaternions))
    if repeats.any():
        if not drop_repeats:
            j = int(np.flatnonzero(repeats)[0])
            lines = [_line_of(path, fmt, k * stride) for k in (j - 1, j)]
            raise UserError(f"{path}:{lines[1]}: the pose repeats the one on line {lines[0]} ({int(repeats.sum())} "
                            "repeated poses in all); a spline through both would have to stop there: pass "
                            "--drop-repeats to keep the first of each run")
        poses = type(poses)(*(a[~repeats] for a in poses))
        sys.stderr.write(f"jaxmotion: dropped {int(repeats.sum())} repeated poses (--drop-repeats)\n")
    n = len(poses.times)
    where = f"{path}: {n} pose{'' if n == 1 else 's'}" + (f" after --stride {stride}" if stride > 1 else "")
    if n < 3:
        raise UserError(f"{where}; expected at least 3 (an odd number 2m+1 of poses)")
    if n % 2 == 0:
        if not trim:
            raise UserError(f"{where}; expected an odd number 2m+1 of poses: pass --trim to drop the last one, "
                            "or change --stride")
        poses = type(poses)(*(a[:-1] for a in poses))
    return poses, fmt


def use_time(args, fmt: str) -> bool:
    """--time / --no-time; by default on for TUM, EuRoC and KITTI with --times (files with
    real timestamps)."""
    if args.time is not None:
        return args.time
    return fmt in ("tum", "euroc") or (fmt == "kitti" and args.times is not None)


def retime_or_explain(motion, poses, path: str, reporter: Reporter):
    """jm.retime through the file's timestamps; bad timestamps become a one-line UserError.
    Returns the TimedMotion."""
    import warnings

    import jaxmotion as jm

    with reporter.stage("retiming (C1 in time)"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                timed = jm.retime(motion, poses.times)
        except ValueError as err:
            raise UserError(f"{path}: {err}; or pass --no-time to keep the knot parameter") from None
    return timed


def c0_causes(timed) -> tuple[int, int]:
    """Knots that are only C0, (next to an inadmissible pair, elsewhere): the second are
    where a G1 factor is unusable or too far from the ratio of the time steps."""
    c1 = np.asarray(timed.c1)
    seg = np.repeat(np.asarray(timed.motion.admissible), 2, axis=-1)  # the pair of each segment, as _retime does
    near = ~(seg[..., :-1] & seg[..., 1:])  # interior knot j joins segments j-1 and j
    return int((~c1 & near).sum()), int((~c1 & ~near).sum())


def print_time_summary(timed) -> None:
    knots = np.asarray(timed.c1).size
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    c1 = np.asarray(timed.c1)
    scale = np.maximum(np.linalg.norm(right, axis=-1), 1e-300)
    jump = np.linalg.norm(left - right, axis=-1) / scale
    worst = f"{jump[c1].max():.1e}" if c1.any() else "n/a"
    near, elsewhere = c0_causes(timed)
    c0 = near + elsewhere
    causes = [f"{near} next to inadmissible pairs (--tune makes them admissible)"] if near else []
    if elsewhere:
        causes.append(f"{elsewhere} where a G1 factor is unusable or differs from the ratio of the time steps by "
                      "more than 64x (docs/guides/time.md)")
    print(f"  time: C1 at {knots - c0} of {knots} knots (max relative velocity jump {worst})"
          + (f"; C0 only at {c0} knots: {', '.join(causes)}" if c0 else ""))


def build(poses, tune: bool, reporter: Reporter, path: str, timed: bool = False):
    """The motion of the poses: tuned (with their timestamps when ``timed``) or with the
    default estimates."""
    import jaxmotion as jm

    try:
        if tune:
            with reporter.stage(f"tuning {len(poses.times) // 2} pairs (compiles first, about half a minute)"):
                return jm.tune(poses.positions, poses.quaternions, times=poses.times if timed else None)
        with reporter.stage(f"interpolating {len(poses.times) // 2} pairs"):
            return jm.interpolate(poses.positions, poses.quaternions)
    except ValueError as err:  # what the readers do not check (they check lines, repeats and norms)
        raise UserError(f"{path}: {err}") from None


def _output_kind(path: str, allowed: tuple[str, ...], option: str) -> None:
    ext = os.path.splitext(path)[1].lower()
    if ext not in allowed:
        raise UserError(f"{option} {path}: expected a file name ending in {' or '.join(allowed)}")
    _output_directory(path, option)


def _output_directory(path: str, option: str) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise UserError(f"{option} {path}: directory {directory} does not exist")


# --- commands ---------------------------------------------------------------------------
def cmd_check(args, reporter: Reporter) -> int:
    poses, fmt = read_poses(args.input, args.format, args.stride, args.trim, reporter, args.drop_repeats, args.times)
    motion = build(poses, args.tune, reporter, args.input, timed=use_time(args, fmt))
    timed = retime_or_explain(motion, poses, args.input, reporter) if use_time(args, fmt) else None
    s = summary(motion, poses.positions, poses.quaternions)
    print_summary(f"{args.input}: {'tuned' if args.tune else 'default estimates'}", s)
    if timed is not None:
        print_time_summary(timed)
    print_pairs(motion, None if args.all or s["pairs"] <= 50 else 20)
    return 0 if s["admissible"] == s["pairs"] else EXIT_INADMISSIBLE


def cmd_interpolate(args, reporter: Reporter) -> int:
    from ._formats import Poses, write_csv
    from ._storage import write_motion

    _output_kind(args.output, (".npz", ".json"), "-o")
    if args.samples > 0 and args.sample_dt is not None:
        raise UserError("--samples N and --sample-dt SECONDS exclude each other: give one")
    if (args.samples > 0 or args.sample_dt is not None) != (args.samples_out is not None):
        raise UserError("--samples N and --samples-out POSES.csv go together (or --sample-dt SECONDS and "
                        "--samples-out): give both or neither")
    if args.sample_dt is not None and args.time is False:
        raise UserError("--sample-dt samples in time: it needs the timestamps (drop --no-time)")
    if args.sample_dt is not None and not args.sample_dt > 0:
        raise UserError(f"--sample-dt {args.sample_dt}: expected a positive number of seconds")
    if args.samples_out is not None:
        _output_kind(args.samples_out, (".csv",), "--samples-out")
    if args.plot is not None:
        _output_kind(args.plot, (".png", ".pdf", ".svg"), "--plot")
    poses, fmt = read_poses(args.input, args.format, args.stride, args.trim, reporter, args.drop_repeats, args.times)
    timed_on = use_time(args, fmt) or args.sample_dt is not None
    motion = build(poses, args.tune, reporter, args.input, timed=timed_on)
    timed = retime_or_explain(motion, poses, args.input, reporter) if timed_on else None
    with reporter.stage(f"writing {args.output}"):
        write_motion(args.output, motion, poses)
    if args.samples_out is not None:
        if timed is not None:  # t in the file's time unit (seconds), C1 in time
            t0, t1 = float(poses.times[0]), float(poses.times[-1])
            if args.sample_dt is not None:
                t = t0 + args.sample_dt * np.arange(int(np.floor((t1 - t0) / args.sample_dt + 1e-9)) + 1)
            else:
                t = np.linspace(t0, t1, args.samples)
            source = timed
        else:
            t = np.linspace(0.0, motion.num_segments, args.samples)
            source = motion
        position, quaternion = source.pose(t)
        write_csv(args.samples_out, Poses(t, np.asarray(position), np.asarray(quaternion)))
    if args.plot is not None:
        with reporter.stage(f"plotting {args.plot}"):
            plot_overview(motion, poses, args.plot, title=os.path.basename(args.input),
                          timed=timed)
    print_summary(f"{args.input} -> {args.output}: {'tuned' if args.tune else 'default estimates'}",
                  summary(motion, poses.positions, poses.quaternions))
    if timed is not None:
        print_time_summary(timed)
    return 0


def plot_overview(motion, poses, path: str, title: str, timed=None) -> None:
    """Path coloured by admissibility, per-pair status, speed profiles; saved atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plot
    from ._atomic import atomic_write

    fig = plt.figure(figsize=(11, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 1])
    plot.plot_admissibility(fig.add_subplot(grid[0, 0], projection="3d"), motion, poses=poses.positions)
    if timed is not None:
        plot.plot_speeds(fig.add_subplot(grid[0, 1]), timed)
    else:
        plot.plot_speeds(fig.add_subplot(grid[0, 1]), motion, times=poses.times)
    plot.plot_status(fig.add_subplot(grid[1, :]), motion)
    fig.suptitle(title)
    _save(fig, path, atomic_write)
    plt.close(fig)


def _save(fig, path: str, atomic_write) -> None:
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=os.path.splitext(path)[1][1:].lower(), dpi=110)


def cmd_demo(args, reporter: Reporter) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxmotion as jm

    from . import plot
    from ._atomic import atomic_write
    from ._examples import CUBE_TOP_FACE, CUBE_VERTICES, cube_poses, load_example

    os.makedirs(args.output, exist_ok=True)
    written = []
    for figure in (2, 3):
        poses = cube_poses(figure)
        motion = jm.interpolate(poses.positions, poses.quaternions)
        print_summary(f"cube, seven poses (paper Fig. {figure}), default estimates",
                      summary(motion, poses.positions, poses.quaternions))
        print_pairs(motion, None)
        fig = plt.figure(figsize=(7, 6), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        plot.plot_bodies(ax, motion, np.linspace(0, 6, 19) if figure == 2 else np.arange(7.0))
        if figure == 3:
            plot.plot_point_paths(ax, motion, CUBE_VERTICES[CUBE_TOP_FACE], color="k", linewidth=0.8)
        ax.set_title(f"Fig. {figure}: cube through seven poses" + (", top-face corners" if figure == 3 else ""))
        path = os.path.join(args.output, f"cube_fig{figure}.png")
        _save(fig, path, atomic_write)
        plt.close(fig)
        written.append(path)

    excerpt = load_example(10)
    excerpt = type(excerpt)(*(a[:101] for a in excerpt))
    for tuned in (False, True):
        with reporter.stage("tuning (compiles first, about half a minute)" if tuned else "interpolating"):
            motion = (jm.tune if tuned else jm.interpolate)(excerpt.positions, excerpt.quaternions)
        label = "tuned" if tuned else "default estimates"
        print_summary(f"TUM freiburg1_xyz ground truth, every 10th pose, first 101 poses, {label}",
                      summary(motion, excerpt.positions, excerpt.quaternions))
        path = os.path.join(args.output, f"tum_{'tuned' if tuned else 'default'}.png")
        plot_overview(motion, excerpt, path, title=f"TUM freiburg1_xyz excerpt, {label}")
        written.append(path)
    print("wrote " + ", ".join(written))
    return 0


def _output_format(path: str, ref_fmt: str) -> str:
    """By the extension (.tum: TUM, .kitti: KITTI, .csv: EuRoC if the reference is, else
    CSV), else the reference's format."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        return "euroc" if ref_fmt == "euroc" else "csv"
    return {".tum": "tum", ".kitti": "kitti"}.get(ext, ref_fmt)


def cmd_resample(args, reporter: Reporter) -> int:
    """EST's motion (tuned and retimed through its timestamps) at REF's timestamps or a rate."""
    from ._formats import read_euroc, write_csv, write_euroc, write_kitti, write_tum
    from ._resample import resample

    if (args.at is None) == (args.rate is None):
        raise UserError("give the timestamps to resample at: --at REF (a pose file) or --rate HZ, not both")
    if args.rate is not None and not args.rate > 0:
        raise UserError(f"--rate {args.rate}: expected a positive number of poses per second")
    _output_directory(args.output, "-o")
    poses, fmt = read_poses(args.input, args.format, 1, args.trim, reporter, args.drop_repeats, args.times)
    if args.at is not None:
        ref, ref_fmt = read_poses(args.at, args.at_format, 1, True, reporter, False, args.at_times, check_count=False)
        at = ref.times
    else:
        ref_fmt = fmt
        count = int(np.floor((poses.times[-1] - poses.times[0]) * args.rate + 1e-9)) + 1
        at = poses.times[0] + np.arange(count) / args.rate
    out_fmt = args.output_format or _output_format(args.output, ref_fmt)
    try:
        what = "tuning" if args.tune else "interpolating"
        with reporter.stage(f"{what} {len(poses.times) // 2} pairs and resampling"):
            out = resample(poses.positions, poses.quaternions, poses.times, at, tune=args.tune, outside=args.outside)
    except ValueError as err:
        raise UserError(f"{args.input}: {err}") from None
    writer = {"tum": write_tum, "euroc": write_euroc, "kitti": write_kitti, "csv": write_csv}[out_fmt]
    if out_fmt == "euroc" and args.at is not None and ref_fmt == "euroc":  # REF's integer stamps, exactly
        try:
            _, stamps = read_euroc(args.at, return_nanoseconds=True)
        except ValueError as err:
            raise UserError(str(err)) from None
        kept = np.isin(at, out.times)  # --outside drop leaves some out, in order
        writer = functools.partial(write_euroc, nanoseconds=stamps[kept])
    with reporter.stage(f"writing {args.output} ({out_fmt})"):
        writer(args.output, out)
    print(f"wrote {len(out.times)} poses to {args.output} ({out_fmt})")
    return 0


# --- entry point ------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxmotion",
        description="G1 quartic rational spline motions through poses (Jüttler, Krajnc, Žagar).",
        epilog="Poses: TUM 'timestamp tx ty tz qx qy qz qw', EuRoC CSV (ns, scalar-first) or CSV with a header "
               "x,y,z,qw,qx,qy,qz (any order). Outputs are written atomically.")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress on stderr (default: when stderr is a terminal)")
    sub = parser.add_subparsers(dest="command", metavar="{demo,interpolate,check,resample}")

    demo = sub.add_parser("demo", parents=[common], help="the paper's cube experiment and a real trajectory, as PNGs")
    demo.add_argument("-o", "--output", default="jaxmotion-demo", metavar="DIR",
                      help="folder for the PNGs (default ./jaxmotion-demo)")

    def pose_input(p):
        p.add_argument("input", metavar="INPUT", help="pose file")
        p.add_argument("--format", choices=FORMATS, help="file format (default: detected from the content)")
        p.add_argument("--times", metavar="FILE", help="KITTI: the times file (one timestamp a line, seconds); "
                                                       "without it the times are the pose indices")
        p.add_argument("--stride", type=_positive, default=1, metavar="K", help="use every K-th pose")
        p.add_argument("--trim", action="store_true", help="drop the last pose if the count is even")
        p.add_argument("--drop-repeats", action="store_true",
                       help="drop poses that repeat the one before (equal position and rotation; default: error)")
        p.add_argument("--tune", action="store_true", help="tune the tangents (jaxmotion.tune) for admissibility")
        p.add_argument("--time", action=argparse.BooleanOptionalAction, default=None,
                       help="retime through the file's timestamps, C1 in time (jaxmotion.retime); "
                            "default: on for TUM, EuRoC and KITTI with --times, off for CSV")

    interp = sub.add_parser("interpolate", parents=[common], help="build the motion through a pose file and write it")
    pose_input(interp)
    interp.add_argument("-o", "--output", required=True, metavar="OUT", help="motion file, .npz or .json")
    interp.add_argument("--samples", type=_positive, default=0, metavar="N",
                        help="sample N poses evenly over the time span (with --time) or over [0, 2m]")
    interp.add_argument("--sample-dt", type=float, default=None, metavar="SECONDS",
                        help="sample at a fixed rate in time instead, every SECONDS from the first timestamp")
    interp.add_argument("--samples-out", metavar="POSES.csv",
                        help="CSV for the samples: t,x,y,z,qw,qx,qy,qz, scalar first; t is the time "
                             "(with --time) or the knot parameter")
    interp.add_argument("--plot", metavar="FIG.png", help="overview figure (.png, .pdf or .svg)")

    check = sub.add_parser("check", parents=[common],
                           help="per-pair admissibility report; writes nothing (exit 3 if inadmissible)")
    pose_input(check)
    check.add_argument("--all", action="store_true", help="list every pair (default: all if <= 50, else "
                                                          "the first 20 inadmissible)")
    res = sub.add_parser("resample", parents=[common],
                         help="EST's motion at the timestamps of REF (or at a rate), written as a pose file")
    res.add_argument("input", metavar="EST", help="pose file whose motion is resampled")
    res.add_argument("--format", choices=FORMATS, help="EST's format (default: detected from the content)")
    res.add_argument("--times", metavar="FILE", help="KITTI: EST's times file")
    res.add_argument("--at", metavar="REF", help="pose file whose timestamps are wanted")
    res.add_argument("--at-format", choices=FORMATS, help="REF's format (default: detected)")
    res.add_argument("--at-times", metavar="FILE", help="KITTI: REF's times file")
    res.add_argument("--rate", type=float, metavar="HZ", help="instead of --at: poses at HZ from EST's first timestamp")
    res.add_argument("-o", "--output", required=True, metavar="OUT",
                     help="pose file to write (.tum: TUM, .kitti: KITTI, .csv: EuRoC or CSV as REF; else REF's format)")
    res.add_argument("--output-format", choices=FORMATS, help="the output's format (default: by extension, else REF's)")
    res.add_argument("--outside", choices=("error", "drop", "hold"), default="error",
                     help="timestamps outside EST's span: an error (default, nothing written), dropped, or held at "
                          "the nearer end pose")
    res.add_argument("--no-tune", dest="tune", action="store_false",
                     help="interpolate with the default estimates instead of tuning (faster, less admissible)")
    res.add_argument("--trim", action="store_true", help="drop EST's last pose if the count is even")
    res.add_argument("--drop-repeats", action="store_true", help="drop poses of EST that repeat the one before")
    return parser


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


COMPILE_CACHE_SIZE = 512 * 2**20


def use_compile_cache(jax) -> str | None:
    """Keep compiled XLA programs between runs (``tune`` compiles for ~30 s): JAX's persistent
    cache in ``$JAXMOTION_COMPILE_CACHE``, else ``$XDG_CACHE_HOME/jaxmotion/xla`` (default
    ``~/.cache/jaxmotion/xla``; about 1 MB per tuned motion shape). Where the ``filelock``
    package is installed, JAX locks the cache for concurrent runs and keeps it under 512 MB
    (least recently used entries go first); without it the cache is unbounded (delete the
    directory to clear it). ``JAXMOTION_COMPILE_CACHE=0`` turns it off; a cache the user set for JAX
    (``JAX_COMPILATION_CACHE_DIR``) is used as it is. Returns the directory, or None."""
    setting = os.environ.get("JAXMOTION_COMPILE_CACHE", "")
    if setting == "0" or jax.config.jax_compilation_cache_dir:
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = setting or os.path.join(base, "jaxmotion", "xla")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:  # e.g. a read-only home: run without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    try:
        import filelock  # noqa: F401  (JAX's cache uses it for its lock and its size limit)
    except ImportError:
        return path
    jax.config.update("jax_compilation_cache_max_size", COMPILE_CACHE_SIZE)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    import jax

    jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose float64
    use_compile_cache(jax)
    reporter = Reporter(sys.stderr.isatty() if args.progress is None else args.progress)
    commands = {"demo": cmd_demo, "interpolate": cmd_interpolate, "check": cmd_check, "resample": cmd_resample}
    command = commands[args.command]
    try:
        return command(args, reporter)
    except UserError as err:
        print(f"jaxmotion: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as err:
        print(f"jaxmotion: error: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return EXIT_ERROR
