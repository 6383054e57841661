"""Write docs/results.md and docs/figures/*.png from the benchmarks' JSON output.

    python tools/docs_results.py            # regenerate docs/results.md and docs/figures/*.png
    python tools/docs_results.py --check    # exit 1 if docs/results.md or README.md's results block would change (CI)

Every figure on the page comes from ``benchmarks/results/*.json``, which the benchmark scripts
write by default (``python benchmarks/bench_speed.py`` writes ``benchmarks/results/bench_speed.json``
and so on); nothing is typed by hand. Whether a run was the full one or ``--quick`` (or had
other sizes) is read from the data (the sizes it holds), since the JSON does not say.

A file or a key that the page needs and the JSON lacks stops the script with exit status 2 and
a message naming the file and the key. The output is deterministic: no dates, no timestamps, the
same JSON gives the same page (and, with the same matplotlib, the same PNG bytes).
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import re
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "results.md"
FIGURES = ROOT / "docs" / "figures"
GENERATOR = "python tools/docs_results.py"


# --- reading the JSON, loudly ---------------------------------------------------------------


class ResultsError(Exception):
    """A JSON file or key the page needs is missing or has the wrong type."""


class Node:
    """A value read from one JSON file, with the path to it, so that a missing key names both."""

    def __init__(self, value, file: str, path: str = ""):
        self.value, self.file, self.path = value, file, path

    def _fail(self, what: str):
        raise ResultsError(f"{self.file}: {what}")

    def __getitem__(self, key) -> Node:
        where = f"{self.path}[{key!r}]"
        if isinstance(self.value, dict):
            if key not in self.value:
                self._fail(f"missing key {where}")
            return Node(self.value[key], self.file, where)
        if isinstance(self.value, list):
            if not isinstance(key, int) or not -len(self.value) <= key < len(self.value):
                self._fail(f"missing item {where} (a list of {len(self.value)})")
            return Node(self.value[key], self.file, where)
        self._fail(f"{self.path or 'the top level'} is not an object or a list, so it has no {key!r}")

    def has(self, key) -> bool:
        return isinstance(self.value, dict) and key in self.value

    def keys(self) -> list[str]:
        if not isinstance(self.value, dict):
            self._fail(f"{self.path or 'the top level'} is not an object")
        return list(self.value)

    def __iter__(self) -> Iterator[Node]:
        if not isinstance(self.value, list):
            self._fail(f"{self.path or 'the top level'} is not a list")
        return (Node(v, self.file, f"{self.path}[{i}]") for i, v in enumerate(self.value))

    def __len__(self) -> int:
        if not isinstance(self.value, list | dict):
            self._fail(f"{self.path or 'the top level'} is not a list or an object")
        return len(self.value)

    @property
    def f(self) -> float:
        """The value as a number (NaN allowed: JSON's NaN where a benchmark found none)."""
        if isinstance(self.value, bool) or not isinstance(self.value, int | float):
            self._fail(f"{self.path} is {self.value!r}, expected a number")
        return float(self.value)

    @property
    def i(self) -> int:
        if isinstance(self.value, bool) or not isinstance(self.value, int):
            self._fail(f"{self.path} is {self.value!r}, expected an integer")
        return self.value

    @property
    def s(self) -> str:
        if not isinstance(self.value, str):
            self._fail(f"{self.path} is {self.value!r}, expected a string")
        return self.value

    @property
    def b(self) -> bool:
        if not isinstance(self.value, bool):
            self._fail(f"{self.path} is {self.value!r}, expected true or false")
        return self.value


def shown(path: Path) -> str:
    """``path`` relative to the repository root where it is inside it."""
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


def load(name: str) -> Node:
    path = RESULTS / name
    rel = shown(path)
    if not path.exists():
        raise ResultsError(f"{rel}: missing; run `{SOURCES[name].full}` (or `--quick`) to write it")
    try:
        return Node(json.loads(path.read_text()), rel)
    except json.JSONDecodeError as e:
        raise ResultsError(f"{rel}: not valid JSON ({e})") from None


# --- formatting ------------------------------------------------------------------------------


def sig(x: float, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits, positional from 1e-3 to 1e5, else scientific."""
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    x = float(f"{x:.{digits - 1}e}")  # rounded first: 0.09999 is 0.100, not 0.1000
    e = math.floor(math.log10(abs(x)))
    if -3 <= e < 5:
        return f"{x:.{max(digits - 1 - e, 0)}f}"
    return sci(x, digits)


def sci(x: float, digits: int = 2) -> str:
    """Scientific notation without a plus sign or a leading exponent zero: 1.2e-5."""
    if math.isnan(x):
        return "n/a"
    if x == 0:
        return "0"
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return mantissa if int(exponent) == 0 else f"{mantissa}e{int(exponent)}"


def ms(seconds: float) -> str:
    return sig(1e3 * seconds)


def times(x: float) -> str:
    """A ratio: 12.3x."""
    return f"{sig(x)}x"


def pct(x: float, decimals: int = 1) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:.{decimals}f}%"


def count(n: int) -> str:
    """10^5 for a power of ten, else 100,001."""
    if n >= 1000 and 10 ** round(math.log10(n)) == n:
        return f"10^{round(math.log10(n))}"
    return f"{n:,}"


_NUMBER = r"(n/a|-?inf|-?[\d.,]+(e-?\d+)?[x%]?|10\^\d+)"
_NUMERIC = re.compile(rf"^{_NUMBER}(( / | ){_NUMBER})*$")


def table(headers: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table; columns of numbers (or empty cells) right-aligned."""
    def numeric(j: int) -> bool:
        return all(not r[j] or _NUMERIC.match(r[j]) for r in rows) and any(r[j] for r in rows)

    out = ["| " + " | ".join(headers) + " |",
           "|" + "|".join("---:" if rows and numeric(j) else "---" for j in range(len(headers))) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


# --- the sources: which JSON, which command, full or quick ----------------------------------


@dataclass(frozen=True)
class Source:
    full: str
    quick: str | None
    run: Callable[[Node], str]
    """What the data say the run was: "full", "--quick" or the sizes it had."""
    quick_means: str = ""
    """What ``--quick`` leaves out, said where the page shows a quick run."""


def _speed_run(d: Node) -> str:
    sizes = sorted({r["pairs"].i for r in d["results"]})
    totals = sorted({10 ** round(math.log10(b["pairs"].i)) for b in d["batches"]}) if len(d["batches"]) else []
    if sizes == [10**3, 10**4, 10**5, 10**6] and totals == [10**5, 10**6]:
        return "full"
    if sizes == [10**3, 10**4, 10**5] and totals == [10**5]:
        return "--quick"
    return "other sizes: --sizes " + " ".join(str(n) for n in sizes)


def _tune_run(d: Node) -> str:
    strides = [r["stride"].i for r in d["tum"]]
    motions = d["timing"]["batch"]["motions"].i
    if strides == [1, 10, 50] and motions == 1000:
        return "full"
    if strides == [10, 50] and motions == 100:
        return "--quick"
    return f"other: strides {strides}, {motions} motions batched"


def _accuracy_run(d: Node) -> str:
    strides = [int(k) for k in d["data"].keys()]
    hs = d["synthetic"].keys()
    if strides == [1, 2, 5, 10, 20] and hs == ["0.1", "0.05", "0.025"]:
        return "full"
    if strides == [5] and hs == ["0.1", "0.05"] and d["data"]["5"]["poses"].i == 21:
        return "--quick"
    return f"other: --strides {' '.join(map(str, strides))}"


def _contact_run(d: Node) -> str:
    sizes = (d["points"].i, d["planes"].i)
    return {(10**5, 100): "full", (10**4, 10): "--quick"}.get(sizes, f"other: {sizes[0]} points x {sizes[1]} planes")


def _large_file_run(d: Node) -> str:
    lines = [r["lines"].i for r in d]
    return "full" if lines == [10_001, 100_001, 1_000_001] else "other: --lines " + " ".join(map(str, lines))


def _cores_run(d: Node) -> str:
    shape = (d["pairs"].i, len(d["turns"]), d["calls"].i)
    return "full" if shape == (10**5, 20, 3) else f"other: --pairs {shape[0]} --turns {shape[1]} --calls {shape[2]}"


def _precision_run(d: Node) -> str:
    motions = {r["pairs"].i // 10 for r in d}  # 21 poses, 10 pairs a motion
    return "full" if motions == {40} else f"other: --motions {' '.join(map(str, sorted(motions)))}"


SOURCES: dict[str, Source] = {
    "bench_speed.json": Source("python benchmarks/bench_speed.py", "python benchmarks/bench_speed.py --quick",
                               _speed_run, "N up to 10^5 and batches of 10^5 pairs; the full run adds 10^6"),
    "bench_accuracy.json": Source("python benchmarks/bench_accuracy.py", "python benchmarks/bench_accuracy.py --quick",
                                  _accuracy_run, "a 201-pose excerpt at stride 5, h = 0.1 and 0.05 on one curve; the "
                                  "full run has strides 1, 2, 5, 10, 20 and h down to 0.025 on five curves"),
    "bench_tune.json": Source("python benchmarks/bench_tune.py", "python benchmarks/bench_tune.py --quick", _tune_run,
                              "TUM strides 10 and 50 and 100 motions batched; the full run adds stride 1 and "
                              "batches 1000 motions"),
    "bench_contact.json": Source("python benchmarks/bench_contact.py", "python benchmarks/bench_contact.py --quick",
                                 _contact_run, "10^4 points x 10 planes; the full run has 10^5 x 10^2"),
    "cores.json": Source("python benchmarks/cores.py", None, _cores_run),
    "precision.json": Source("python benchmarks/precision.py", None, _precision_run),
    "bench_large_file.json": Source("python benchmarks/bench_large_file.py", None, _large_file_run),
}


def provenance(name: str, d: Node) -> str:
    """Which command wrote ``name``, and what a quick run leaves out."""
    run = SOURCES[name].run(d)
    kind = {"full": "the full run" if SOURCES[name].quick else "its default options",
            "--quick": "the quick run"}.get(run, run)
    note = f": {SOURCES[name].quick_means}" if run == "--quick" and SOURCES[name].quick_means else ""
    return f"From {command(name, run)} ({kind}{note})."


def command(name: str, run: str) -> str:
    """The command that wrote ``name`` as the data say it ran, in Markdown."""
    src = SOURCES[name]
    if run == "full":
        return f"`{src.full}`"
    if run == "--quick" and src.quick:
        return f"`{src.quick}`"
    return f"`{src.full}` with other options"


# --- the sections ----------------------------------------------------------------------------


@dataclass
class Page:
    lines: list[str]
    figures: list[tuple[str, Callable]]  # (file name, draw(fig)) for the figures the page shows

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def table(self, headers: list[str], rows: list[list[str]]) -> None:
        self.lines.extend(table(headers, rows))

    def figure(self, name: str, alt: str, draw: Callable) -> None:
        self.figures.append((name, draw))
        self.add(f"![{alt}](figures/{name})", "")


def outside_legend(ax) -> None:
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)


def label_minor_ticks(ax) -> None:
    """Label 2 and 5 between the powers of ten of a log y axis that spans under two decades."""
    from matplotlib.ticker import LogFormatterSciNotation

    ax.yaxis.set_minor_formatter(LogFormatterSciNotation(labelOnlyBase=False, minor_thresholds=(2, 0.5)))


def _calls(t: Node) -> str:
    return f"{t['warmup'].i} warm-up + {t['repeat'].i} timed"


def _calls_by_size(rows: list[Node], key: str) -> str:
    """The calls each side got, ``_calls``, for every row alike or per N where they differ."""
    calls = [_calls(r["peer_timings"][key]) for r in rows]
    if len(set(calls)) == 1:
        return calls[0]
    return "; ".join(f"{c} at N = {count(r['pairs'].i)}" for c, r in zip(calls, rows))


def run_label(d: Node) -> str:
    run = _speed_run(d)
    return run.lstrip("-") if run in ("full", "--quick") else "custom"


def speed(page: Page, d: Node) -> None:
    rows = list(d["results"])
    page.add(f"Device {d['device'].s}, jax {d['jax'].s}; {d['kernel'].s}. One motion of 2N+1 poses; times are "
             "medians of interleaved calls, compile time apart. Ours runs on "
             f"{rows[0]['threads']['ours'].i} thread(s) (XLA's pool), NumPy on {rows[0]['threads']['numpy'].i} and "
             f"scipy on {rows[0]['threads']['scipy'].i}; *cores busy* is CPU seconds per wall second of a call, "
             "what each side used. The fresh copy is a jitted copy of as many bytes as the call reads and writes "
             "into a new buffer (page faults included), the warm copy into a reused, donated one (memory "
             "bandwidth alone). A ratio `/copy` below 1 is faster than copying the bytes.", "")
    for dtype in ("float64", "float32"):
        dr = [r for r in rows if r["dtype"].s == dtype]
        if not dr:
            continue
        page.add(f"### Construction, {dtype}", "")
        page.table(
            ["pairs N", "ours ms", "M pairs/s", "compile s", "fresh copy ms", "ours / copy", "warm copy ms",
             "ours / warm", "checked / copy", "tangents / copy", "pure-JAX stages / copy", "one jit / copy"],
            [[count(r["pairs"].i), ms(r["build_s"].f), sig(r["pairs"].i / r["build_s"].f / 1e6), sig(r["compile_s"].f),
              ms(r["copy_s"].f), sig(r["ratio_copy"].f), ms(r["copy_warm_s"].f), sig(r["ratio_copy_warm"].f),
              sig(r["checked_s"].f / r["copy_s"].f), sig(r["ratio_copy_tangents"].f), sig(r["ratio_copy_stages"].f),
              sig(r["ratio_copy_one_program"].f)] for r in dr])
        page.add(f"Against peers, {dtype} (ours in {dtype}; NumPy in {dr[0]['numpy_qr_dtype'].s}; scipy in "
                 f"{dr[0]['scipy_dtype'].s}, its only dtype). Each peer interleaved with ours, "
                 f"{_calls_by_size(dr, 'numpy_qr')} calls each side. *peer / ours* above 1 means "
                 "ours is faster. NumPy: the paper's QR route for the pair step (rotation parameters only, less "
                 "work than ours). scipy: `RotationSpline` on the same 2N+1 key rotations (rotations only; ours "
                 "builds full rigid motions). *row* divides by ours in the construction table above, *back to "
                 "back* by ours called alone.", "")
        page.table(
            ["pairs N", "NumPy QR ms", "ours beside NumPy ms", "NumPy / ours", "scipy ms", "ours beside scipy ms",
             "scipy / ours", "scipy / ours (row)", "scipy / ours (back to back)", "cores busy: ours / NumPy / scipy"],
            [[count(r["pairs"].i), ms(r["numpy_qr_s"].f), ms(r["build_beside_numpy_qr_s"].f),
              times(r["ratio_numpy_qr"].f), ms(r["scipy_build_s"].f), ms(r["build_beside_scipy_s"].f),
              times(r["ratio_scipy_build_per_key"].f), times(r["ratio_scipy_build_per_key_row"].f),
              times(r["ratio_scipy_build_per_key_back_to_back"].f),
              f"{r['cores_busy']['build_beside_scipy'].f:.2f} / {r['cores_busy']['numpy_qr'].f:.2f} / "
              f"{r['cores_busy']['scipy_build'].f:.2f}"] for r in dr])
        for key, title, peer, unit, per in (
                ("eval", "Evaluation (positions + quaternions, `motion.pose`)", "`RotationSpline(t)`, rotations only",
                 "M samples/s", lambda r: r["eval_samples"].i),
                ("points", f"Body-point trajectories ({dr[0]['body_points'].i} box corners, `motion.points`)",
                 "`CubicSpline` of the positions + `RotationSpline(t).as_matrix()` with `np.einsum`", "M points/s",
                 lambda r: r["eval_samples"].i * r["body_points"].i)):
            page.add(f"### {title}, {dtype}", "",
                     f"2N samples; eager, jitted and the pure-JAX program against the fresh copy of the bytes; scipy "
                     f"({peer}) in the same interleaved rounds, {_calls_by_size(dr, key)} calls each.", "")
            page.table(
                ["pairs N", "samples", "ours ms", unit, "ours / copy", "ours / warm copy", "jit / copy",
                 "JAX program / copy", "scipy ms", "scipy / ours", "cores busy: ours / scipy"],
                [[count(r["pairs"].i), count(r["eval_samples"].i), ms(r[f"{key}_s"].f),
                  sig(per(r) / r[f"{key}_s"].f / 1e6), sig(r[f"ratio_{key}_copy"].f),
                  sig(r[f"ratio_{key}_copy_warm"].f), sig(r[f"ratio_{key}_jit_copy"].f),
                  sig(r[f"ratio_{key}_programs_copy"].f), ms(r[f"scipy_{key}_s"].f), times(r[f"ratio_scipy_{key}"].f),
                  f"{r['cores_busy'][key].f:.2f} / {r['cores_busy'][f'scipy_{key}'].f:.2f}"] for r in dr])
    page.add("### Memory", "", "XLA's buffer assignment: the largest temporary of the eager construction's stages "
             "and the temporaries of the construction as one jitted program; bytes per pair should stay flat.", "")
    page.table(["dtype", "pairs N", "stage temporaries MB", "per pair B", "one program temporaries MB", "per pair B"],
               [[r["dtype"].s, count(r["pairs"].i), sig(r["stage_temp_bytes"].f / 1e6),
                 sig(r["stage_temp_bytes"].f / r["pairs"].i),
                 sig(r["one_program_memory_bytes"]["temp"].f / 1e6),
                 sig(r["one_program_memory_bytes"]["temp"].f / r["pairs"].i)] for r in rows])
    batches = list(d["batches"])
    if batches:
        page.add("### Construction on a batch of motions, float64", "",
                 "B motions of n poses each, N = B·m pairs in all (m = (n-1)/2), one eager call.", "")
        page.table(["pairs N", "motions B", "poses n", "MB", "ours ms", "M pairs/s", "ours / copy", "ours / warm copy",
                    "checked / copy", "pure-JAX stages / copy"],
                   [[count(b["pairs"].i), f"{b['motions'].i:,}", str(b["poses"].i), sig(b["bytes"].f / 1e6),
                     ms(b["build_s"].f), sig(b["pairs"].i / b["build_s"].f / 1e6), sig(b["ratio_copy"].f),
                     sig(b["ratio_copy_warm"].f), sig(b["ratio_copy_checked"].f), sig(b["ratio_copy_stages"].f)]
                    for b in batches])

    def draw_construction(fig):
        ax = fig.subplots()
        for dtype, style in (("float64", "-"), ("float32", "--")):
            dr = [r for r in rows if r["dtype"].s == dtype]
            if not dr:
                continue
            n = [r["pairs"].i for r in dr]
            ax.loglog(n, [r["pairs"].i / r["build_s"].f for r in dr], "o" + style, color="C0",
                      label=f"jaxmotion, {dtype}")
            ax.loglog(n, [r["pairs"].i / r["copy_s"].f for r in dr], style, color="0.5",
                      label=f"fresh copy of the same bytes, {dtype}")
            ax.loglog(n, [r["pairs"].i / r["numpy_qr_s"].f for r in dr], "s" + style, color="C1",
                      label=f"NumPy QR route (pair step only), {dtype}")
            if dtype == "float64":
                ax.loglog(n, [r["pairs"].i / r["scipy_build_s"].f for r in dr], "^:", color="C2",
                          label="scipy RotationSpline (rotations only, float64)")
        ax.set_xlabel("pairs N (one motion of 2N+1 poses)")
        ax.set_ylabel("pairs per second")
        ax.set_title(f"Construction, {d['device'].s}, {run_label(d)} run")
        ax.grid(True, which="major", alpha=0.3)
        outside_legend(ax)

    def draw_evaluation(fig):
        ax = fig.subplots()
        dr = [r for r in rows if r["dtype"].s == "float64"]
        n = [r["eval_samples"].i for r in dr]
        for key, label, style in (("eval_s", "jaxmotion, eager", "o-"), ("eval_jit_s", "jaxmotion, jitted", "x-"),
                                  ("eval_programs_s", "jaxmotion, pure-JAX program", "d-"),
                                  ("eval_copy_s", "fresh copy of the same bytes", "-"),
                                  ("scipy_eval_s", "scipy RotationSpline(t) (rotations only)", "^:")):
            ax.loglog(n, [r["eval_samples"].i / r[key].f for r in dr], style,
                      color="0.5" if key == "eval_copy_s" else None, label=label)
        ax.set_xlabel("samples (2N, float64)")
        ax.set_ylabel("samples per second")
        ax.set_title(f"Evaluation (positions + quaternions), {d['device'].s}, {run_label(d)} run")
        ax.grid(True, which="major", alpha=0.3)
        outside_legend(ax)

    page.figure("speed_construction.png", "construction throughput against N", draw_construction)
    page.figure("speed_evaluation.png", "evaluation throughput against the number of samples", draw_evaluation)


def cores(page: Page, d: Node) -> None:
    s = d["summary"]
    page.add(f"{count(d['pairs'].i)} pairs, {d['dtype']['ours'].s} (scipy {d['dtype']['scipy'].s}); {d['cpus'].i} "
             f"CPUs. Ours in one worker process on {d['threads']['all'].i} CPU(s), the same in a worker pinned to "
             f"{d['threads']['one'].i}; scipy on {d['threads']['scipy'].i} thread. {len(d['turns'])} turns of "
             f"{d['warmup'].i} warm-up + {d['calls'].i} timed calls per side; min / median / max over the turns. "
             "*2nd core* is the one-core time over the all-core time (2 where two cores halve it, 1 where the "
             f"second adds nothing). Cores busy (median CPU s per wall s): all {d['cores_busy']['all'].f:.2f}, "
             f"one {d['cores_busy']['one'].f:.2f}, scipy {d['cores_busy']['scipy'].f:.2f}.", "")
    rows = [("ours, all CPUs, ms", "all cores ms", sig), ("ours, one CPU, ms", "one core ms", sig),
            ("scipy ms", "scipy ms", sig), ("scipy / ours, all CPUs", "x/key, all cores", times),
            ("scipy / ours, one CPU", "x/key, one core", times), ("2nd core", "2nd core", sig)]
    page.table(["", "min", "median", "max"],
               [[label] + [f(s[key][k].f) for k in ("min", "median", "max")] for label, key, f in rows])


def contact(page: Page, d: Node) -> None:
    t = d["timings"]
    page.add(f"Device {d['device'].s}, {d['machine'].s}; {d['motion'].s}; {d['dtype'].s}. `jm.first_contact` "
             f"vmapped over planes, {d['chunk'].i} planes a chunk: {d['points'].i:,} points x {d['planes'].i} planes "
             f"in {sig(d['full_s'].f)} s ({sig(d['point_plane_queries_per_s'].f / 1e6)} M point-plane queries/s), "
             f"compile {sig(d['compile_s'].f)} s apart; {pct(d['contact_share'].f)} of the queries touch.", "",
             f"Side by side on 2 of the planes (all points), {_calls(t['ours'])} interleaved calls each. NumPy is "
             "given the points' Bézier form (ours computes it inside its time; *with Bézier* charges it to NumPy "
             f"too). The two exact routes agree on contact / no contact in {pct(d['agree_with_numpy'].f, 3)} of "
             f"queries, first contacts within {sci(d['max_diff_vs_numpy'].f)}. Dense sampling is inexact and can "
             "miss crossings between samples. *peer / ours* above 1 means ours is faster.", "")
    rows = [("jaxmotion (exact roots)", "ours", d["dtype"].s, d["threads"]["ours"].i, "1x"),
            ("NumPy companion-matrix eigvals", "numpy", d["numpy_dtype"].s, d["threads"]["numpy"].i,
             f"{times(d['speedup_vs_numpy'].f)} ({times(d['speedup_vs_numpy_with_bezier'].f)} with Bézier)"),
            ("dense sampling, 64 per segment (jitted)", "dense", d["dense64_dtype"].s, d["threads"]["dense64"].i,
             times(1 / d["ratio_vs_dense64"].f)),
            ("the points' Bézier form (part of ours)", "bezier", d["dtype"].s, d["threads"]["ours"].i, "")]
    page.table(["method", "ms (median)", "min ms", "max ms", "dtype", "threads", "cores busy", "peer / ours"],
               [[name, ms(t[k]["median_s"].f), ms(t[k]["min_s"].f), ms(t[k]["max_s"].f), dt, str(th),
                 f"{d['cores_busy'][k].f:.2f}", ratio] for name, k, dt, th, ratio in rows])


def tune(page: Page, d: Node) -> None:
    c = d["compile"]
    page.add(f"Device {d['device'].s}, float64, default options. Each time is one call, its result waited for; "
             "no peer is timed.", "",
             f"Compile: the first `tune` of the process (TUM stride 10, 41 poses) {sig(c['first_s'].f)} s (run "
             f"{sig(c['run_41_s'].f)} s); a new shape (21 poses) {sig(c['new_shape_s'].f)} s (run "
             f"{sig(c['run_21_s'].f)} s); the same call as one jitted program {sig(c['one_program_s'].f)} s.", "",
             "TUM freiburg1_xyz: share of admissible pairs with the default estimates and after `tune`; the "
             "interpolation error and the G1 defect between admissible pairs after; *time* is the first call at "
             "that stride (compile included).", "")
    page.table(["stride", "pairs", "admissible before", "after", "interpolation error", "G1 defect", "time s"],
               [[str(r["stride"].i), f"{r['pairs'].i:,}", pct(r["before"].f), pct(r["after"].f, 2),
                 sci(r["interpolation_error"].f), sci(r["g1_defect"].f), sig(r["seconds"].f)] for r in d["tum"]])
    page.add("Held-out poses: built on every second sample, median error at the others (position in the data's "
             "units, rotation angle in rad).", "")
    page.table(["data", "admissible before", "after", "position before", "after", "rotation before", "after"],
               [[r["data"].s, pct(r["admissible_before"].f), pct(r["admissible_after"].f),
                 sci(r["position_before"].f), sci(r["position_after"].f), sci(r["rotation_before"].f),
                 sci(r["rotation_after"].f)] for r in d["held_out"]])
    sm = d["smooth"]
    page.add(f"Smooth motions whose estimates are admissible ({sm['motions'].i} motions of 21 poses, h = 0.2): "
             f"acceleration objective after / before, median {sig(sm['objective_ratio_median'].f)}, max "
             f"{sig(sm['objective_ratio_max'].f)}; every pair admissible after: "
             f"{'yes' if sm['all_admissible'].b else 'no'}.", "")
    b, lg = d["timing"]["batch"], d["timing"]["long"]
    page.table(["call", "run s", "per motion ms", "per pair ms", "compile s"],
               [[f"{b['motions'].i:,} motions x {b['poses'].i} poses, one batched call", sig(b["run_s"].f),
                 sig(b["per_motion_ms"].f), sig(b["per_pair_ms"].f), sig(b["compile_s"].f)],
                [f"1 motion x {lg['poses'].i:,} poses", sig(lg["run_s"].f), "",
                 sig(lg["per_pair_ms"].f), sig(lg["compile_s"].f)]])


PEERS = ("scipy", "lerp+slerp")
OURS = ("interpolate+retime", "tune+retime")


def accuracy(page: Page, d: Node) -> None:
    data = d["data"]
    strides = data.keys()
    page.add("float64. Every k-th pose of TUM freiburg1_xyz (stride k); the motion is built on the even-indexed "
             "ones and predicts the odd-indexed ones at their timestamps. Position error in the data's units (m), "
             "rotation error as an angle (rad); median / p95 / max over the held-out poses. *÷ scipy* is the "
             "median error over scipy's (`CubicSpline` + `RotationSpline`): below 1 is more accurate than scipy. "
             "*path* is the distance from the held-out pose to the nearest point of its segment (the shape, not "
             "the timing along it).", "")
    for k in strides:
        r = data[k]
        m = r["methods"]
        page.add(f"### Stride {k}: built on {r['poses'].i:,} poses (median step {sig(r['step'].f)} s), "
                 f"{r['held_out'].i:,} held out", "")
        rows = []
        for name in m.keys():
            row = m[name]
            p, q = row["position"], row["rotation"]
            ours = row.has("path_position")
            rows.append([f"`{name}`" if ours else name,
                         " / ".join(sci(p[s].f) for s in ("median", "p95", "max")),
                         " / ".join(sci(q[s].f) for s in ("median", "p95", "max")),
                         sig(p["median"].f / m["scipy"]["position"]["median"].f),
                         sig(q["median"].f / m["scipy"]["rotation"]["median"].f),
                         f"{sci(row['path_position']['median'].f)} / {sci(row['path_rotation']['median'].f)}"
                         if ours else "",
                         pct(row["admissible"].f) if ours else "", pct(row["c1_between_admissible"].f) if ours else ""])
        page.table(["method", "position median / p95 / max", "rotation median / p95 / max", "position ÷ scipy",
                    "rotation ÷ scipy", "path: position / rotation", "admissible", "C1 between admissible"], rows)
    syn = d["synthetic"]
    hs = syn.keys()
    methods = syn[hs[0]].keys()
    page.add("### Synthetic smooth motions", "",
             "Known truth, uniform times h apart (tests/helpers.py's `SmoothMotion`); median error at the time "
             "midpoints over the seeds, and the order per halving of h (log2 of the ratio of successive errors).",
             "")
    rows = []
    for name in methods:
        for what in ("position", "rotation"):
            e = [syn[h][name][what].f for h in hs]
            orders = [math.log2(a / b) if a > 0 and b > 0 else float("nan") for a, b in zip(e[:-1], e[1:])]
            rows.append([name, what] + [sci(x) for x in e] + [" ".join(f"{o:.2f}" for o in orders)])
    page.table(["method", "error"] + [f"h = {h}" for h in hs] + ["orders"], rows)

    def draw(fig):
        from matplotlib.ticker import NullLocator

        axes = fig.subplots(1, 2)
        ks = [int(k) for k in strides]
        for ax, what in zip(axes, ("position", "rotation")):
            for name, style in zip((*PEERS, *OURS), ("^:", "s:", "o-", "d-")):
                ax.loglog(ks, [data[k]["methods"][name][what]["median"].f for k in strides], style, label=name)
            ax.set_xlabel("stride k (every k-th pose, 100 Hz)")
            ax.set_ylabel("median held-out error (m)" if what == "position" else "median held-out error (rad)")
            ax.set_title(f"{what}, TUM freiburg1_xyz")
            ax.set_xticks(ks, [str(k) for k in ks])
            ax.xaxis.set_minor_locator(NullLocator())
            ax.grid(True, which="major", alpha=0.3)
        axes[0].legend(fontsize="small")
        for ax in axes:
            label_minor_ticks(ax)

    page.figure("accuracy_tum.png", "held-out error against stride, ours and the peers", draw)


PRECISION_COLS = [
    ("h", "h", lambda x: f"{x:g}"), ("h_q", "h_q", lambda x: sig(x, 2)),
    ("admissible (exact)", "admissible_exact", pct),
    ("float64 param. error median / p95", ("param_err_f64_median", "param_err_f64_p95"), sci),
    ("float64 predicted", "predicted_f64", sci), ("float64 end to end, median", "param_err_f64_data_median", sci),
    ("float32 param. error median / p95", ("param_err_f32_median", "param_err_f32_p95"), sci),
    ("float32 predicted", "predicted_f32", sci),
    ("admissibility wrong f32 / f64", ("admissible_differs_f32", "admissible_differs_f64"), pct),
    ("G1 defect f32 / f64", ("g1_defect_f32_median", "g1_defect_f64_median"), sci),
    ("f32 motion − f64, median / p95", ("motion_f32_vs_f64_median", "motion_f32_vs_f64_p95"), sci),
]


def precision(page: Page, d: Node) -> None:
    rows = list(d)
    page.add(f"{rows[0]['pairs'].i // 10} smooth random motions of 21 poses per row, sampled with step h; inputs "
             "rounded to float32 so that both precisions see the same numbers. Relative error of the worst pair "
             "parameter (ρ1, σ0, σ2, λ1) per pair against a 50-digit solution, over pairs admissible in exact "
             "arithmetic; *predicted* is `jm.precision_estimate(h_q, dtype)`; *end to end* is float64 against "
             "the 50-digit solution of the 50-digit default estimates. h_q is the median quaternion chord per "
             "knot. The motion distance is relative to the motion's extent.", "")
    body = []
    for r in rows:
        cells = []
        for _, key, f in PRECISION_COLS:
            cells.append(" / ".join(f(r[k].f) for k in key) if isinstance(key, tuple) else f(r[key].f))
        body.append(cells)
    page.table([c[0] for c in PRECISION_COLS], body)

    def draw(fig):
        ax = fig.subplots()
        hq = [r["h_q"].f for r in rows]
        for dtype, color in (("f64", "C0"), ("f32", "C1")):
            name = "float64" if dtype == "f64" else "float32"
            ax.loglog(hq, [r[f"param_err_{dtype}_median"].f for r in rows], "o-", color=color,
                      label=f"{name}, median")
            ax.loglog(hq, [r[f"param_err_{dtype}_p95"].f for r in rows], "x:", color=color, label=f"{name}, p95")
            ax.loglog(hq, [r[f"predicted_{dtype}"].f for r in rows], "--", color=color, alpha=0.6,
                      label=f"{name}, precision_estimate")
        ax.set_xlabel("h_q (median quaternion chord per knot)")
        ax.set_ylabel("relative error of the worst pair parameter")
        ax.set_title("Pair parameters against a 50-digit solution")
        ax.grid(True, which="major", alpha=0.3)
        outside_legend(ax)

    page.figure("precision.png", "parameter error against the step, float32 and float64", draw)


def large_file(page: Page, d: Node) -> None:
    rows = list(d)
    page.add("`jaxmotion interpolate FILE -o OUT.npz --trim` on a synthetic TUM file (100 Hz, retimed, float64), "
             "each in a fresh process that compiles from scratch (persistent cache off); peak resident memory "
             "(VmHWM). *per pose* is the peak above `jaxmotion --help`'s, per line.", "")
    page.table(["lines", "file MB", "wall s", "peak MB", "per pose KB", "output MB", "exit status"],
               [[f"{r['lines'].i:,}", sig(r["file_mb"].f), sig(r["wall_s"].f), sig(r["peak_mb"].f),
                 sig(r["kb_per_pose"].f), sig(r["out_mb"].f), str(r["rc"].i)] for r in rows])


SECTIONS = [  # (JSON, heading, body)
    ("bench_speed.json", "Construction and evaluation speed (`bench_speed`)", speed),
    ("cores.json", "Per key beside scipy: one core against all (`cores.py`)", cores),
    ("bench_contact.json", "Collision queries (`bench_contact`)", contact),
    ("bench_tune.json", "Tuning (`bench_tune`)", tune),
    ("bench_accuracy.json", "Accuracy between the samples (`bench_accuracy`)", accuracy),
    ("precision.json", "Precision, float32 and float64 (`precision.py`)", precision),
    ("bench_large_file.json", "The command line on large pose files (`bench_large_file`)", large_file),
]


def device_of(name: str, d: Node) -> str:
    """The device, dtype and thread fields a JSON holds, in a few words."""
    if name == "bench_speed.json":
        r = d["results"][0]
        return (f"{d['device'].s}; dtypes {', '.join(sorted({x['dtype'].s for x in d['results']}, reverse=True))}; "
                f"threads: ours {r['threads']['ours'].i}, NumPy {r['threads']['numpy'].i}, scipy "
                f"{r['threads']['scipy'].i}")
    if name == "bench_contact.json":
        return (f"{d['device'].s}; {d['dtype'].s}; threads: ours {d['threads']['ours'].i}, "
                f"NumPy {d['threads']['numpy'].i}")
    if name == "bench_tune.json":
        return f"{d['device'].s}; dtype not recorded in the JSON"
    if name == "cores.json":
        return (f"{d['cpus'].i} CPUs; {d['dtype']['ours'].s}; threads: ours {d['threads']['all'].i} and "
                f"{d['threads']['one'].i}, scipy {d['threads']['scipy'].i}")
    return "not recorded in the JSON"


def build() -> tuple[str, list[tuple[str, Callable]]]:
    loaded = {name: load(name) for name, *_ in SECTIONS}
    page = Page([], [])
    page.add("# Benchmark results", "",
             f"<!-- Generated by `{GENERATOR}` from benchmarks/results/*.json; do not edit by hand. -->", "",
             f"This page is generated by `{GENERATOR}` from `benchmarks/results/*.json`; do not edit it by hand. "
             "Each JSON is written by the command beside it (run from the repository root); rerun the command, "
             f"then `{GENERATOR}`. `{GENERATOR} --check` fails when the page is out of date.", "",
             "The figures come from whatever machine ran the commands; compare ratios within one run (each "
             "peer is timed beside ours in the same run), not times across runs.", "")
    rows = []
    for name, *_ in SECTIONS:
        run = SOURCES[name].run(loaded[name])
        shown_run = "default" if run == "full" and not SOURCES[name].quick else run.lstrip("-")
        rows.append([f"`benchmarks/results/{name}`", command(name, run), shown_run,
                     device_of(name, loaded[name])])
    page.table(["JSON", "written by", "run", "device, dtype, threads"], rows)
    for name, heading, body in SECTIONS:
        page.add(f"## {heading}", "", provenance(name, loaded[name]), "")
        body(page, loaded[name])
    text = "\n".join(page.lines).rstrip("\n") + "\n"
    return text, page.figures


README = ROOT / "README.md"
README_BEGIN = "<!-- results: generated by tools/docs_results.py from benchmarks/results/*.json -->"
README_END = "<!-- results: end -->"


def readme_block(accuracy: Node, speed: Node) -> str:
    """The README's comparison figures: held-out accuracy at strides 1, 5, 10 beside scipy and
    lerp + slerp, and the speed ratios against scipy at the largest size measured."""
    data = accuracy["data"]
    lines = [README_BEGIN, "",
             "Held-out accuracy, from `python benchmarks/bench_accuracy.py` (build on every second pose of",
             "the bundled TUM freiburg1_xyz ground truth, predict the others at their timestamps; median",
             "errors, float64):", "",
             "| stride | scipy CubicSpline + RotationSpline | lerp + slerp | `retime(tune(..., times))` |",
             "|---|---|---|---|"]
    for stride in ("1", "5", "10"):
        row = data[stride]["methods"]
        cells = [f"{sci(row[k]['position']['median'].f)} m, {sci(row[k]['rotation']['median'].f)} rad"
                 for k in ("scipy", "lerp+slerp", "tune+retime")]
        label = "1 (100 Hz)" if stride == "1" else stride
        lines.append(f"| {label}: position, rotation | " + " | ".join(cells) + " |")
    rows = [r for r in speed["results"] if r["dtype"].s == "float64"]
    big = max(rows, key=lambda r: r["pairs"].i)
    lines += ["", f"Speed, from `python benchmarks/bench_speed.py` (float64, {count(big['pairs'].i)} pairs, "
              "each peer timed beside ours in the same run): the construction "
              f"{times(big['ratio_scipy_build_per_key'].f)} "
              f"faster per key than scipy's `RotationSpline` (rotations only), evaluation "
              f"{times(big['ratio_scipy_eval'].f)} faster than evaluating it; all the tables are in the "
              "documentation's results page.", "", README_END]
    return "\n".join(lines)


def with_readme_block(text: str, block: str) -> str:
    if text.count(README_BEGIN) != 1 or text.count(README_END) != 1:
        raise ResultsError(f"README.md: needs one {README_BEGIN!r} ... {README_END!r} block")
    head, rest = text.split(README_BEGIN)
    _, tail = rest.split(README_END)
    return head + block + tail


def draw_figures(figures: list[tuple[str, Callable]]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    matplotlib.rcdefaults()  # the same figures whatever the user's matplotlibrc says
    matplotlib.use("Agg")
    FIGURES.mkdir(parents=True, exist_ok=True)
    written = []
    for name, draw in figures:
        fig = plt.figure(figsize=(10, 4.2) if name == "accuracy_tum.png" else (9.5, 4.5), layout="constrained")
        draw(fig)
        path = FIGURES / name
        # no Software key: the bytes depend on the data, not on the matplotlib version's name
        fig.savefig(path, dpi=100, metadata={"Software": None})
        plt.close(fig)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if docs/results.md would change (or a figure is missing); write nothing")
    args = parser.parse_args(argv)
    try:
        text, figures = build()
        readme_old = README.read_text()
        readme = with_readme_block(readme_old, readme_block(load("bench_accuracy.json"), load("bench_speed.json")))
    except ResultsError as e:
        print(f"docs_results: {e}", file=sys.stderr)
        return 2
    unknown = sorted(p.name for p in RESULTS.glob("*.json") if p.name not in SOURCES)
    for name in unknown:
        print(f"docs_results: benchmarks/results/{name} is not used (not one of {', '.join(SOURCES)})",
              file=sys.stderr)
    rel = PAGE.relative_to(ROOT).as_posix()
    if args.check:
        old = PAGE.read_text() if PAGE.exists() else ""
        missing = [name for name, _ in figures if not (FIGURES / name).exists()]
        if old != text:
            sys.stderr.writelines(difflib.unified_diff(old.splitlines(True), text.splitlines(True), rel,
                                                       f"{rel} (regenerated)", n=1))
            print(f"docs_results: {rel} is out of date; run `{GENERATOR}`", file=sys.stderr)
            return 1
        if readme != readme_old:
            sys.stderr.writelines(difflib.unified_diff(readme_old.splitlines(True), readme.splitlines(True),
                                                       "README.md", "README.md (regenerated)", n=1))
            print(f"docs_results: README.md's results block is out of date; run `{GENERATOR}`", file=sys.stderr)
            return 1
        if missing:
            print(f"docs_results: missing figures {', '.join(missing)} in docs/figures; run `{GENERATOR}`",
                  file=sys.stderr)
            return 1
        print(f"{rel} is up to date")
        return 0
    PAGE.parent.mkdir(parents=True, exist_ok=True)
    PAGE.write_text(text)
    README.write_text(readme)
    written = draw_figures(figures)
    print(f"wrote {rel}, " + ", ".join(p.relative_to(ROOT).as_posix() for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
