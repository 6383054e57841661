"""The README's benchmark commands run (each at a small size, in a subprocess), print their
tables and write what they say they write. Nothing is timed here: the figures themselves
come from full runs on a quiet machine (docs/guides/speed.md). bench_tune is left out (its
--quick run takes minutes); the tuning it times is tested in test_tune."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxmotion import _native

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(tmp_path, script, *args, env=None):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=900, env=None if env is None else {**os.environ, **env})
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


@pytest.mark.parametrize("native", ["1", "0"])
def test_bench_speed_prints_its_tables_and_writes_json_and_a_plot(tmp_path, native):
    """With the compiled kernel, and without it (the path a GPU takes: pure-JAX stages)."""
    if native == "1" and not _native.available():
        pytest.skip("kernel not built")
    out = _run(tmp_path, "bench_speed.py", "--sizes", "100", "--batch-poses", "3", "201", "--out", "speed.json",
               "--plot", "speed.png", env={"JAXMOTION_NATIVE": native})
    assert out.startswith("device: cpu (cpu)") and "pairs N" in out and "trajectories of 8 body points" in out
    assert "evaluation: positions + quaternions (motion.pose)" in out and "PrecisionWarning:" not in out
    data = json.loads((tmp_path / "speed.json").read_text())
    assert data["device"] == "cpu (cpu)"
    assert data["kernel"].startswith("compiled CPU kernel used" if native == "1" else
                                     "compiled CPU kernel not used here (JAXMOTION_NATIVE=0")
    assert data["kernel"] in out.splitlines()[0]
    rows = data["results"]
    assert [(r["dtype"], r["pairs"]) for r in rows] == [("float64", 100), ("float32", 100)]
    for r in rows:
        for key in ("build_s", "copy_s", "copy_warm_s", "checked_s", "tangents_s", "stages_s", "one_program_s",
                    "numpy_qr_s", "scipy_build_s", "build_beside_scipy_s", "eval_s", "eval_jit_s", "eval_programs_s",
                    "eval_copy_s", "eval_copy_warm_s", "scipy_eval_s", "points_s", "points_jit_s", "points_programs_s",
                    "scipy_points_s", "ratio_copy", "ratio_scipy_build_per_key", "ratio_scipy_eval", "ratio_eval_copy"):
            assert np.isfinite(r[key]) and r[key] > 0, (r["dtype"], key, r[key])
        assert r["eval_samples"] == 200 and r["body_points"] == 8
        # the peers in ours' dtype where they have it (NumPy), scipy in its only one; threads stated and measured
        assert r["numpy_qr_dtype"] == r["dtype"] and r["scipy_dtype"] == "float64"
        assert r["threads"] == {"ours": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                else os.cpu_count(), "numpy": 1, "scipy": 1}
        assert all(v > 0 for v in r["cores_busy"].values()) and r["build_beside_numpy_qr_s"] > 0
        for key in ("numpy_qr", "build_beside_numpy_qr", "scipy_build", "build_beside_scipy"):  # the same calls
            assert (r["peer_timings"][key]["warmup"], r["peer_timings"][key]["repeat"]) == (1, 5), key
        for key in ("eval", "scipy_eval", "points", "scipy_points"):
            assert (r["peer_timings"][key]["warmup"], r["peer_timings"][key]["repeat"]) == (1, 15), key
        # the copy baseline's bytes: 2N+1 poses of 7 numbers in; per pair 2 segments of 12 + 15
        # control points and a 3-vector origin, 4 parameters, a flag and a status byte out
        size = np.dtype(r["dtype"]).itemsize
        assert r["bytes"] == size * (7 * 201 + (24 + 30 + 6 + 4) * 100) + 2 * 100
        assert r["eval_bytes"] == size * (1 + 3 + 4) * 200  # parameters in, positions and quaternions out
    assert "construction on a batch of motions" in out
    batches = data["batches"]  # B motions of n poses, B·m = 100 pairs in all
    assert [(b["motions"], b["poses"], b["pairs"]) for b in batches] == [(100, 3, 100), (1, 201, 100)]
    for b in batches:
        assert b["dtype"] == "float64"
        for key in ("build_s", "copy_s", "copy_warm_s", "checked_s", "stages_s", "ratio_copy", "ratio_copy_checked"):
            assert np.isfinite(b[key]) and b[key] > 0, (b["poses"], key, b[key])
        assert b["bytes"] == 8 * (7 * b["motions"] * b["poses"] + (24 + 30 + 6 + 4) * 100) + 2 * 100
    assert (tmp_path / "speed.png").stat().st_size > 10_000


def test_bench_contact_agrees_with_numpy_roots(tmp_path):
    _run(tmp_path, "bench_contact.py", "--quick", "--json", "contact.json")
    data = json.loads((tmp_path / "contact.json").read_text())
    assert (data["points"], data["planes"]) == (10_000, 10)
    assert data["agree_with_numpy"] == 1.0 and data["max_diff_vs_numpy"] < 1e-9
    assert 0 < data["contact_share"] <= 1 and data["point_plane_queries_per_s"] > 0
    assert data["dtype"] == data["numpy_dtype"] == data["dense64_dtype"] == "float64"
    assert data["threads"]["numpy"] == 1 and data["ours_includes_point_bezier"] and data["point_bezier_s"] > 0
    timings = data["timings"]  # ours and both peers: one warm-up, the same interleaved calls
    assert {(timings[k]["warmup"], timings[k]["repeat"]) for k in ("ours", "numpy", "dense")} == {(1, 3)}


def test_bench_large_file_runs_the_cli_on_a_written_file(tmp_path):
    _run(tmp_path, "bench_large_file.py", "--lines", "1001", "--json", "large.json")
    (row,) = json.loads((tmp_path / "large.json").read_text())
    assert row["lines"] == 1001 and row["rc"] == 0 and row["out_mb"] > 0 and row["peak_mb"] > 0


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="cores.py pins a worker (Linux only)")
def test_cores_benchmark_pins_one_worker_and_times_both_and_scipy(tmp_path):
    out = _run(tmp_path, "cores.py", "--pairs", "100", "--turns", "2", "--json", "cores.json")
    data = json.loads((tmp_path / "cores.json").read_text())
    assert data["worker_cpus"] == {"all": data["cpus"], "one": 1}
    assert len(data["turns"]) == 2 and all(v > 0 for t in data["turns"] for v in t.values())
    # scipy gets the same warm-up and calls a turn as ours, in float64 like ours, on one thread
    assert (data["calls"], data["warmup"], data["dtype"]) == (3, 1, {"ours": "float64", "scipy": "float64"})
    assert data["threads"] == {"all": data["cpus"], "one": 1, "scipy": 1}
    summary = data["summary"]
    assert summary["2nd core"]["median"] == pytest.approx(
        np.median([t["one"] / t["all"] for t in data["turns"]]))
    assert "over the turns" in out


def test_precision_benchmark_measures_both_dtypes(tmp_path):
    _run(tmp_path, "precision.py", "--motions", "2", "--json", "precision.json")
    rows = json.loads((tmp_path / "precision.json").read_text())
    assert len(rows) >= 3 and all(r["pairs"] == 20 for r in rows)
    for r in rows:  # float64 close to its prediction's scale, float32 far coarser, both finite
        # measured need: median at most 2.1e-9 (h = 0.005; 1.3e-12 at h = 0.4), --motions 2, seed 0
        assert 0 <= r["param_err_f64_median"] < 2e-8 and np.isfinite(r["param_err_f32_median"])
        assert r["g1_defect_f64_median"] < 1e-10


def test_bench_accuracy_prints_its_tables_and_writes_json(tmp_path):
    out = _run(tmp_path, "bench_accuracy.py", "--quick", "--out", "acc.json")
    assert "TUM freiburg1_xyz, stride 5" in out and "synthetic smooth motions" in out
    data = json.loads((tmp_path / "acc.json").read_text())
    rows = data["data"]["5"]["methods"]
    assert set(rows) == {"scipy", "lerp+slerp", "interpolate+retime", "tune+retime"}
    for key in ("position", "rotation"):
        assert 0 < rows["scipy"][key]["median"] <= rows["scipy"][key]["p95"] <= rows["scipy"][key]["max"]
    assert rows["tune+retime"]["admissible"] == 1.0 and "path_rotation" in rows["tune+retime"]
    assert set(data["synthetic"]) == {"0.1", "0.05"}


def _timer():
    """benchmarks/timer.py, the benchmarks' one timing helper, imported from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_timer", BENCHMARKS / "timer.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def test_timer_gives_each_side_the_same_warm_up_calls_and_blocking():
    """Ours and a peer timed side by side: the same warm-up and timed calls, interleaved
    (order reversed every other round), every result passed to ``block`` inside the timed
    region; ``time_calls`` the same back to back."""
    import time

    timer = _timer()
    log, blocked = [], []

    def fake(name):
        def fn():
            log.append(name)
            return name
        return fn

    def slow_block(x):  # inside the timed region: each call takes at least this sleep
        blocked.append(x)
        time.sleep(0.002)
        return x

    t = timer.compare({"ours": fake("ours"), "peer": fake("peer")}, rounds=3, repeat=2, warmup=1, block=slow_block)
    assert log.count("ours") == log.count("peer") == 1 + 3 * 2
    assert log == ["ours", "peer"] + ["ours"] * 2 + ["peer"] * 4 + ["ours"] * 4 + ["peer"] * 2
    assert blocked == log  # every call, warm-ups included, waited for
    for timing in t.values():
        assert (timing.warmup, timing.repeat) == (1, 6)
        assert timing.min >= 0.002 and timing.min <= timing.median <= timing.max and timing.cores_busy >= 0
        assert set(timing.as_dict()) == {"median_s", "min_s", "max_s", "repeat", "warmup", "cores_busy"}
    assert timer.side_by_side({"a": fake("a")}, rounds=2, repeat=1)["a"] > 0
    log.clear()
    blocked.clear()
    one = timer.time_calls(fake("x"), repeat=4, warmup=2, block=slow_block)
    assert log == ["x"] * 6 and blocked == log and (one.warmup, one.repeat) == (2, 4) and one.min >= 0.002
    assert timer.median_time(lambda a, b: a + b, 1, 2, repeat=3) > 0


def test_timer_block_waits_for_jax_results_and_passes_numpy_through():
    import jax
    import jax.numpy as jnp

    timer = _timer()
    host = np.ones(3)
    assert timer.block(host) is host and timer.block(("a", host)) == ("a", host)
    waited = []
    out = timer.block({"x": jnp.arange(3.0) * 2})
    assert isinstance(out["x"], jax.Array) and out["x"].is_ready()
    original = jax.block_until_ready
    try:
        jax.block_until_ready = lambda x: waited.append(x) or x
        tree = (jnp.ones(2), host)
        assert timer.block(tree) is tree and waited == [tree]
        timer.block(host)
        assert waited == [tree]  # NumPy: not waited for
    finally:
        jax.block_until_ready = original
    result, seconds = timer.call_timed(lambda: jnp.ones(4) + 1)
    assert seconds > 0 and result.is_ready()
