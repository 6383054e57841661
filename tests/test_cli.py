"""The jaxmotion command end to end: real files in, motion files, samples and figures out;
every malformed-input case gives one line naming file and line, exit 1, and no output."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

import jaxmotion as jm
from jaxmotion._cli import detect_format, main
from jaxmotion._examples import cube_poses, example_path, load_example
from jaxmotion._storage import read_motion

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tum_excerpt(tmp_path_factory):
    """The first 101 data lines of the bundled TUM file at stride 10 (same shape as the demo)."""
    with open(example_path()) as fh:
        lines = fh.read().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    data = [ln for ln in lines if ln and not ln.startswith("#")][::10][:101]
    path = tmp_path_factory.mktemp("tum") / "excerpt.txt"
    path.write_text("\n".join(header + data) + "\n")
    return path


def summary_rows(text):
    """The (poses, pairs, admissible, share %) rows of the command's summary tables."""
    rows = re.findall(r"^\s+(\d+)\s+(\d+)\s+(\d+) \(\s*([\d.]+)%\)", text, flags=re.MULTILINE)
    return [(int(a), int(b), int(c), float(d)) for a, b, c, d in rows]


def all_admissible(poses: int):
    """The summary row of a motion through ``poses`` poses whose pairs are all admissible."""
    pairs = (poses - 1) // 2
    return (poses, pairs, pairs, 100.0)


def _euroc_file(path, poses):
    with open(path, "w") as fh:
        fh.write("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
                 "v_x\n")
        for t, p, q in zip(poses.times, poses.positions, poses.quaternions):
            fh.write(f"{int(1403636579758555392 + t * 5e6)}," + ",".join(repr(float(x)) for x in (*p, *q)) + ",0.1\n")


def _eval(motion, t):
    return np.asarray(motion.position(t)), np.asarray(motion.quaternion(t))


def test_interpolate_tum_file_end_to_end(tum_excerpt, tmp_path, capsys):
    out, samples, fig = tmp_path / "m.npz", tmp_path / "s.csv", tmp_path / "f.png"
    rc = main(["interpolate", str(tum_excerpt), "-o", str(out), "--samples", "33", "--samples-out", str(samples),
               "--plot", str(fig)])
    assert rc == 0
    text = capsys.readouterr().out
    stored = read_motion(out)
    poses = jm.read_tum(tum_excerpt)
    ref = jm.interpolate(poses.positions, poses.quaternions)
    n, admissible = len(poses.times), int(np.asarray(ref.admissible).sum())
    assert summary_rows(text) == [(n, (n - 1) // 2, admissible, round(100 * admissible / ((n - 1) // 2), 1))]
    assert "status:" in text
    t = np.linspace(0, 100, 257)
    for a, b in zip(_eval(stored.motion, t), _eval(ref, t)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(stored.poses.positions, poses.positions)
    np.testing.assert_array_equal(stored.poses.times, poses.times)
    assert "time: C1 at" in text  # TUM has timestamps: retimed by default
    back = jm.read_csv(samples)  # samples over the time span, C1 in time
    ts = np.linspace(poses.times[0], poses.times[-1], 33)
    np.testing.assert_array_equal(back.times, ts)
    timed = jm.retime(ref, poses.times, warn=False)
    np.testing.assert_allclose(back.positions, np.asarray(timed.position(ts)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.quaternions, np.asarray(timed.quaternion(ts)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.positions[[0, -1]], poses.positions[[0, -1]], atol=1e-12)
    assert fig.read_bytes()[:8] == PNG
    assert sorted(os.listdir(tmp_path)) == ["f.png", "m.npz", "s.csv"]  # no temporary files left


def test_interpolate_in_time_at_a_fixed_rate_and_without_time(tum_excerpt, tmp_path, capsys):
    poses = jm.read_tum(tum_excerpt)
    ref = jm.interpolate(poses.positions, poses.quaternions)
    samples = tmp_path / "s.csv"
    assert main(["interpolate", str(tum_excerpt), "-o", str(tmp_path / "m.npz"), "--sample-dt", "0.05",
                 "--samples-out", str(samples)]) == 0
    back = jm.read_csv(samples)
    np.testing.assert_allclose(np.diff(back.times), 0.05, atol=1e-6)
    assert back.times[0] == poses.times[0] and back.times[-1] <= poses.times[-1] < back.times[-1] + 0.05
    # at the timestamps of the poses the retimed motion is at the poses
    timed = jm.retime(ref, poses.times, warn=False)
    np.testing.assert_allclose(np.asarray(timed.position(poses.times)), poses.positions, atol=1e-12)
    np.testing.assert_allclose(back.positions, np.asarray(timed.position(back.times)), atol=1e-15)
    capsys.readouterr()
    # --no-time: the knot parameter, as for CSV files without time
    assert main(["interpolate", str(tum_excerpt), "--no-time", "-o", str(tmp_path / "m.npz"), "--samples", "33",
                 "--samples-out", str(samples)]) == 0
    assert "time:" not in capsys.readouterr().out
    back = jm.read_csv(samples)
    ts = np.linspace(0, 100, 33)
    np.testing.assert_array_equal(back.times, ts)
    np.testing.assert_allclose(back.positions, np.asarray(ref.position(ts)), rtol=0, atol=1e-15)
    assert main(["interpolate", str(tum_excerpt), "--no-time", "-o", str(tmp_path / "m.npz"), "--sample-dt", "0.1",
                 "--samples-out", str(samples)]) == 1
    assert "--sample-dt samples in time" in capsys.readouterr().err


def test_repeated_timestamps_are_a_one_line_error(tmp_path, capsys):
    lines = _tum_lines(5)
    lines[3] = "2.0" + lines[3][3:]  # same timestamp as line 3
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["interpolate", str(bad), "-o", str(tmp_path / "m.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "strictly increasing" in err and "--no-time" in err and "bad.txt" in err
    assert sorted(os.listdir(tmp_path)) == ["bad.txt"]
    assert main(["interpolate", str(bad), "--no-time", "-o", str(tmp_path / "m.npz")]) == 0


def test_interpolate_euroc_and_scalar_last_csv(tmp_path):
    poses = cube_poses(3)
    euroc = tmp_path / "data.csv"
    _euroc_file(euroc, poses)
    assert detect_format(str(euroc)) == "euroc"
    assert main(["interpolate", str(euroc), "-o", str(tmp_path / "e.json")]) == 0
    csv = tmp_path / "poses.csv"
    rows = [",".join(repr(float(x)) for x in (*p, *q[1:], q[0])) for p, q in zip(poses.positions, poses.quaternions)]
    csv.write_text("x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n")
    assert detect_format(str(csv)) == "csv"
    assert main(["interpolate", str(csv), "-o", str(tmp_path / "c.npz")]) == 0
    ref = jm.interpolate(poses.positions, poses.quaternions)
    t = np.linspace(0, 6, 61)
    for name in ("e.json", "c.npz"):
        got = read_motion(tmp_path / name).motion
        for a, b in zip(_eval(got, t), _eval(ref, t)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(read_motion(tmp_path / "e.json").poses.times - 1403636579.758555392,
                               poses.times * 5e-3, atol=1e-6)


def test_interpolate_kitti_with_and_without_a_times_file(tmp_path, capsys):
    poses = cube_poses(3)
    kitti, times = tmp_path / "poses.txt", tmp_path / "times.txt"
    jm.write_kitti(kitti, poses)
    times.write_text("".join(f"{0.1 * t!r}\n" for t in poses.times.tolist()))
    assert detect_format(str(kitti)) == "kitti"
    assert main(["interpolate", str(kitti), "--times", str(times), "-o", str(tmp_path / "k.npz")]) == 0
    stored = read_motion(tmp_path / "k.npz")
    np.testing.assert_array_equal(stored.poses.times, 0.1 * poses.times)  # the times file's, retimed by default
    assert main(["interpolate", str(kitti), "-o", str(tmp_path / "i.npz")]) == 0  # no times: the indices
    np.testing.assert_array_equal(read_motion(tmp_path / "i.npz").poses.times, np.arange(len(poses.times)))
    ref = jm.interpolate(poses.positions, poses.quaternions)
    t = np.linspace(0, 6, 61)
    for a, b in zip(_eval(stored.motion, t), _eval(ref, t)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
    capsys.readouterr()
    jm.write_tum(tmp_path / "tum.txt", poses)
    assert main(["check", str(tmp_path / "tum.txt"), "--times", str(times)]) == 1
    assert "--times: only for KITTI files" in capsys.readouterr().err


def test_time_summary_names_why_a_knot_is_only_c0(tum_excerpt, capsys):
    from helpers import SmoothMotion

    from jaxmotion._cli import c0_causes, print_time_summary

    # every pair admissible, one time step 1000x shorter than its neighbours (the G1 factors
    # differ from the step ratios by more than 64x there): C0, and the summary must not blame
    # inadmissible pairs (or --tune)
    pos, quat, _, _ = SmoothMotion(np.random.default_rng(0)).samples(0.15, 13)
    motion = jm.interpolate(pos, quat)
    assert bool(np.all(motion.admissible))
    times = np.cumsum(np.where(np.arange(13) == 6, 1e-4, 0.1))
    timed = jm.retime(motion, times, warn=False)
    c0 = int((~np.asarray(timed.c1)).sum())
    assert c0 > 0 and c0_causes(timed) == (0, c0)
    print_time_summary(timed)
    line = capsys.readouterr().out
    assert "differs from the ratio of the time steps" in line and "inadmissible" not in line, line
    # real data, default estimates: C0 knots beside inadmissible pairs, counted as such
    poses = jm.read_tum(tum_excerpt)
    timed = jm.retime(jm.interpolate(poses.positions, poses.quaternions), poses.times, warn=False)
    near, elsewhere = c0_causes(timed)
    c1, admissible = np.asarray(timed.c1), np.asarray(timed.motion.admissible)
    pairs_of_knot = [{(j - 1) // 2, j // 2} for j in range(1, c1.size + 1)]  # the pair(s) a knot touches
    beside = [j for j, pairs in enumerate(pairs_of_knot) if not c1[j] and not all(admissible[p] for p in pairs)]
    assert near == len(beside) > 0 and near + elsewhere == (~c1).sum()


def test_check_exit_codes_and_tuning(tum_excerpt, capsys):
    assert main(["check", str(tum_excerpt)]) == 3  # default estimates leave inadmissible pairs on real data
    report = capsys.readouterr().out
    assert "LAMBDA_NONPOSITIVE" in report or "SIGMA_NONPOSITIVE" in report
    assert main(["check", str(tum_excerpt), "--tune"]) == 0
    assert summary_rows(capsys.readouterr().out) == [all_admissible(len(jm.read_tum(tum_excerpt).times))]


def test_demo_writes_the_figures(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path)]) == 0
    rows = summary_rows(capsys.readouterr().out)
    cube = [all_admissible(len(cube_poses(f).times)) for f in (2, 3)]  # both cube motions: all pairs admissible
    n = min(101, len(load_example(10).times))  # the demo's TUM excerpt: estimates, then tuned
    assert len(rows) == 4 and rows[:2] == cube and rows[2][:2] == (n, (n - 1) // 2)
    assert rows[2][2] < rows[2][1] and rows[3] == all_admissible(n)
    for name in ("cube_fig2.png", "cube_fig3.png", "tum_default.png", "tum_tuned.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG


def _tum_lines(n):
    half = 0.05 * np.arange(n)
    return [f"{i}.0 {i * 0.1} 0 {0.01 * i * i} 0 0 {float(np.sin(a))!r} {float(np.cos(a))!r}"
            for i, a in enumerate(half)]


BAD_FILES = {
    "truncated line": ("\n".join(_tum_lines(3)) + "\n4.0 0.4 0 0.1\n", r"bad.txt:4: expected 8 columns"),
    "text in a number": ("\n".join(_tum_lines(2) + ["2.0 0.2 zero 0 0 0 0 1"]) + "\n", r"bad.txt:3: expected numbers"),
    "NaN": ("\n".join(_tum_lines(2) + ["2.0 0.2 nan 0 0 0 0 1"]) + "\n", r"bad.txt:3: expected finite numbers"),
    "zero quaternion": ("# c\n" + "\n".join(_tum_lines(2) + ["2.0 0.2 0 0 0 0 0 0"]) + "\n",
                        r"bad.txt:4: zero quaternion"),
    "too few poses": ("\n".join(_tum_lines(2)) + "\n", r"bad.txt: 2 poses; expected at least 3"),
    "even count": ("\n".join(_tum_lines(4)) + "\n", r"bad.txt: 4 poses; expected an odd number .* --trim"),
    "empty file": ("", r"bad.txt: 0 poses; expected at least 3"),
    "one pose": (_tum_lines(1)[0] + "\n", r"bad.txt: 1 pose; expected at least 3"),
    "a byte that is not UTF-8 in a number": (
        ("\n".join(_tum_lines(2)) + "\n2.0 0.2 0 0 0 0 0 1\xfc\n").encode("latin-1"), r"bad.txt:3: expected numbers"),
    "a binary file": (b"\x7fELF\x02\x01\x01\x00\xff\xfe\x00\x03\n\x00\x91\xe2 \x00", r"bad.txt:1: expected 8 columns"),
    "too many columns": ("\n".join(_tum_lines(2)) + "\n2.0 0.2 0 0 0 0 0 1 7\n", r"bad.txt:3: expected 8 columns"),
    "quaternion not unit": ("\n".join(_tum_lines(2) + ["2.0 0.2 0 0 0 0 0 1.5"]) + "\n",
                            r"bad.txt:3: quaternion norm 1\.5, expected a unit quaternion"),
    "repeated pose": ("# c\n" + "\n".join(_tum_lines(3) + [_tum_lines(3)[-1].replace("2.0", "3.0", 1)]
                                          + _tum_lines(6)[4:]) + "\n",
                      r"bad.txt:5: the pose repeats the one on line 4 .* --drop-repeats"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_malformed_input_one_line_exit_1_no_output(case, tmp_path, capsys):
    content, message = BAD_FILES[case]
    bad = tmp_path / "bad.txt"
    bad.write_bytes(content) if isinstance(content, bytes) else bad.write_text(content)
    out = tmp_path / "out.npz"
    assert main(["interpolate", str(bad), "--format", "tum", "-o", str(out), "--samples", "5",
                 "--samples-out", str(tmp_path / "s.csv")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("jaxmotion: error: ")
    assert re.search(message, err), err
    assert sorted(os.listdir(tmp_path)) == ["bad.txt"]


def test_format_detection_reads_past_a_latin1_comment_and_names_a_binary_file(tmp_path, capsys):
    f = tmp_path / "poses.txt"
    f.write_bytes("# Aufnahme München\n".encode("latin-1") + ("\n".join(_tum_lines(5)) + "\n").encode())
    assert detect_format(str(f)) == "tum"
    assert main(["check", str(f)]) in (0, 3)  # read (0: every pair admissible, 3: not)
    capsys.readouterr()
    f.write_bytes(b"\x7fELF\x02\x01\x01\x00\xff\xfe\x00\x03\n\x00\x91\xe2 \x00")
    assert main(["check", str(f)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"jaxmotion: error: {f}:1: "), err


def test_even_count_with_trim_and_option_errors(tmp_path, capsys):
    f = tmp_path / "four.txt"
    f.write_text("\n".join(_tum_lines(4)) + "\n")
    assert main(["check", str(f), "--trim"]) in (0, 3)
    assert "3 poses" not in capsys.readouterr().err
    assert main(["interpolate", str(f), "-o", str(tmp_path / "m.txt")]) == 1
    assert "expected a file name ending in .npz or .json" in capsys.readouterr().err
    assert main(["interpolate", str(f), "--trim", "-o", str(tmp_path / "m.npz"), "--samples", "3"]) == 1
    assert "--samples N and --samples-out" in capsys.readouterr().err
    assert main(["check", str(tmp_path / "missing.txt")]) == 1
    assert "missing.txt: no such file" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["four.txt"]


def test_user_error_is_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    run = subprocess.run([sys.executable, "-m", "jaxmotion", "check", str(bad)], capture_output=True, text=True)
    assert run.returncode == 1
    assert "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines() == [f"jaxmotion: error: {bad}:1: expected 8 columns "
                                               "'timestamp tx ty tz qx qy qz qw', got 3"]
    usage = subprocess.run([sys.executable, "-m", "jaxmotion", "check", str(bad), "--stride", "0"],
                           capture_output=True, text=True)
    assert usage.returncode == 2 and "expected a positive integer" in usage.stderr


def test_drop_repeats_keeps_the_first_of_each_run(tmp_path, capsys):
    lines = _tum_lines(6)
    f = tmp_path / "rest.txt"  # poses 2, 3 and 4 are one pose held for two more timestamps
    held = [lines[2].replace("2.0", f"{t}", 1) for t in ("2.5", "2.7")]
    f.write_text("\n".join(lines[:3] + held + lines[3:]) + "\n")
    out = tmp_path / "m.npz"
    assert main(["interpolate", str(f), "--drop-repeats", "--trim", "-o", str(out)]) == 0
    assert "dropped 2 repeated poses" in capsys.readouterr().err
    stored = read_motion(out)
    np.testing.assert_array_equal(stored.poses.times, [0.0, 1.0, 2.0, 3.0, 4.0])


def test_million_line_file_with_a_bad_last_line(tmp_path):
    """10^6 valid lines and a broken one at the end: the error names the line, nothing is
    written, and the reader's memory stays a small multiple of the 64 MB of poses."""
    n = 1_000_000
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    data = np.column_stack([np.arange(n) * 0.01, rng.normal(size=(n, 3)), q])
    big = tmp_path / "big.txt"
    with open(big, "w") as fh:
        fh.write("# header line\n")
        np.savetxt(fh, data, fmt="%.6f")
        fh.write("10000.0 1 2 3 0 0 oops 1\n")
    out = tmp_path / "out.npz"
    # VmHWM is this process' own peak (ru_maxrss would include the parent's, inherited through fork)
    code = ("import sys\nfrom jaxmotion._cli import main\nrc = main(sys.argv[1:])\n"
            "print(next(ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmHWM')))\n"
            "sys.exit(rc)")
    run = subprocess.run([sys.executable, "-c", code, "interpolate", str(big), "-o", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 1, run.stderr
    assert run.stderr.strip() == f"jaxmotion: error: {big}:{n + 2}: expected numbers, got '10000.0 1 2 3 0 0 oops 1'"
    assert sorted(os.listdir(tmp_path)) == ["big.txt"]
    peak_mb = int(run.stdout.strip()) / 1024  # kB
    assert peak_mb < 600, peak_mb  # measured 245 MB, of which importing jax takes 220 MB


def test_compiled_programs_are_cached_between_runs_unless_turned_off(tmp_path):
    """The command keeps JAX's persistent compilation cache in $XDG_CACHE_HOME/jaxmotion/xla
    (every program cached here: minimum compile time 0); a second run reads it and prints
    the same report; JAXMOTION_COMPILE_CACHE=0 turns it off."""
    src = tmp_path / "poses.txt"
    src.write_text("\n".join(_tum_lines(9)) + "\n")
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")

    def check(**extra):
        run = subprocess.run([sys.executable, "-m", "jaxmotion", "check", str(src)], capture_output=True, text=True,
                             env={**env, **extra})
        assert run.returncode in (0, 3), run.stderr
        return run.stdout

    first = check()
    cache = tmp_path / "xdg" / "jaxmotion" / "xla"
    entries = set(os.listdir(cache))
    assert entries
    assert check() == first
    assert set(os.listdir(cache)) == entries  # the second run compiled nothing new
    env["XDG_CACHE_HOME"] = str(tmp_path / "off")
    assert check(JAXMOTION_COMPILE_CACHE="0") == first
    assert not (tmp_path / "off").exists()
