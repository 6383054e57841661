"""Pose-file readers against hand-checked rows, and their error messages."""

from fractions import Fraction

import numpy as np
import pytest

import jaxmotion as jm
import jaxmotion._examples  # noqa: F401  (jm._examples.example_path)


def test_tum_reader_converts_scalar_last_to_scalar_first():
    poses = jm.read_tum(jm._examples.example_path())
    # first data row of the bundled file, checked by hand:
    # 1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986
    # (the numbers as Python parses them: a time off by one ulp, 2.4e-7 s, fails)
    np.testing.assert_array_equal(poses.times[0], 1305031098.6659)
    np.testing.assert_array_equal(poses.positions[0], [1.3563, 0.6305, 1.6380])
    np.testing.assert_array_equal(poses.quaternions[0], [-0.3986, 0.6132, 0.5962, -0.3311])


def test_euroc_reader(tmp_path):
    f = tmp_path / "data.csv"
    f.write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_x\n"
        "1403636579758555392,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,0.1\n"
        "1403636579763555584,4.688177,-1.786770,0.787350,0.534640,-0.152990,-0.826976,-0.082863,0.1\n"
    )
    poses = jm.read_euroc(f)
    # the float64 nearest to ns / 10^9 (the test below), the other numbers as Python parses them
    np.testing.assert_array_equal(poses.times, [float(Fraction(1403636579758555392, 10**9)),
                                                float(Fraction(1403636579763555584, 10**9))])
    np.testing.assert_array_equal(poses.positions[1], [4.688177, -1.786770, 0.787350])
    np.testing.assert_array_equal(poses.quaternions[0], [0.534108, -0.153029, -0.827383, -0.082152])
    f.write_text("1403636579758555392,4.688319,-1.786938\n")
    with pytest.raises(ValueError, match=r"data.csv:1: expected at least 8"):
        jm.read_euroc(f)


def test_euroc_nanoseconds_become_the_nearest_seconds(tmp_path):
    """Integer nanoseconds are read as the float64 nearest to ns / 10^9 (exact rational
    arithmetic as the oracle): 1403637463866551263 ns was 1 ulp (0.24 us) off when parsed as
    a float and scaled by 1e-9, as were 4 in 10 random epoch times; a non-integer stamp is
    scaled as before."""
    rng = np.random.default_rng(0)
    stamps = [1403637463866551263] + [int(x) for x in 1403636579758555392 + rng.integers(0, 10**12, 200)]
    f = tmp_path / "data.csv"
    f.write_text("".join(f"{ns},0,0,0,1,0,0,0\n" for ns in stamps) + "1.5e18,0,0,0,1,0,0,0\n")
    times = jm.read_euroc(f).times
    assert [float(t) for t in times[:-1]] == [float(Fraction(ns, 10**9)) for ns in stamps]
    assert times[-1] == 1.5e18 * 1e-9


@pytest.mark.parametrize("header,row", [
    ("t,x,y,z,qw,qx,qy,qz", "2.5,1,2,3,0.9,0.1,-0.3,0.3"),
    ("x,y,z,qx,qy,qz,qw,time", "1,2,3,0.1,-0.3,0.3,0.9,2.5"),
])
def test_csv_reader_by_header(tmp_path, header, row):
    # every number distinct up to sign: a column taken from the wrong place fails
    f = tmp_path / "poses.csv"
    f.write_text(header + "\n" + row + "\n")
    poses = jm.read_csv(f)
    np.testing.assert_array_equal(poses.times, [2.5])
    np.testing.assert_array_equal(poses.positions, [[1, 2, 3]])
    np.testing.assert_array_equal(poses.quaternions, [[0.9, 0.1, -0.3, 0.3]])


def test_csv_reader_reads_spreadsheet_and_ros_exports(tmp_path):
    # a byte-order mark before the header (spreadsheets write one), quoted names and
    # numbers, and text in a column it does not read (a frame name): read, not an error
    f = tmp_path / "export.csv"
    f.write_bytes(b'\xef\xbb\xbf"Time","frame","X","Y","Z","qx","qy","qz","qw"\r\n'
                  b'"5.5",world,"1","2","3",0,0,0,1\r\n6.5,"world",4,5,6,0.5,0.5,-0.5,0.5\r\n')
    poses = jm.read_csv(f)
    np.testing.assert_array_equal(poses.times, [5.5, 6.5])  # not 0, 1: the time column is found
    np.testing.assert_array_equal(poses.positions, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(poses.quaternions, [[1, 0, 0, 0], [0.5, 0.5, 0.5, -0.5]])
    f.write_text("t,x,y,z,qw,qx,qy,qz,frame\n0,1,2,3,1,0,0,zero,world\n")
    with pytest.raises(ValueError, match=r"export.csv:2: expected numbers"):  # a column it reads
        jm.read_csv(f)
    # a quoted field may hold commas and doubled quotes, in the header and in the rows
    f.write_text('"frame, parent",t,x,y,z,qw,qx,qy,qz,"note ""raw"""\n'
                 '"base,link",7.25,1,2,3,1,0,0,0,"ok, ""as is"""\n'
                 'odom, 8.25 ,4,5,6,0,1,0,0,\n')
    poses = jm.read_csv(f)
    np.testing.assert_array_equal(poses.times, [7.25, 8.25])
    np.testing.assert_array_equal(poses.positions, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(poses.quaternions, [[1, 0, 0, 0], [0, 1, 0, 0]])
    f.write_text('t,x,y,z,qw,qx,qy,qz,frame\n0,1,2,3,1,0,0,0,"a,b",c\n')
    with pytest.raises(ValueError, match=r"export.csv:2: expected 9 columns as in the header, got 10"):
        jm.read_csv(f)


def test_tum_file_with_a_byte_order_mark(tmp_path):
    from jaxmotion._cli import detect_format

    f = tmp_path / "poses.txt"
    f.write_bytes(b"\xef\xbb\xbf1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986\n")
    assert detect_format(str(f)) == "tum"
    np.testing.assert_array_equal(jm.read_tum(f).times, [1305031098.6659])


def test_csv_reader_errors(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("x,y,z,qx,qy,qz\n1,2,3,0,0,0\n")
    with pytest.raises(ValueError, match=r"bad.csv:1: .*lacks column\(s\) qw"):
        jm.read_csv(f)
    f.write_text("x,y,z,qw,qx,qy,qz\n1,2,3,1,0,0,0\n1,2,3,1,0,zero,0\n")
    with pytest.raises(ValueError, match=r"bad.csv:3: expected numbers"):
        jm.read_csv(f)
    f.write_text("x,y,z,qw,qx,qy,qz\n1,2,3,1,0,0\n")
    with pytest.raises(ValueError, match=r"bad.csv:2: expected 7 columns"):
        jm.read_csv(f)


def test_readers_reject_nonfinite_and_zero_quaternions_by_line(tmp_path):
    f = tmp_path / "t.txt"
    f.write_text("# c\n0 1 2 3 0 0 0 1\n1 1 2 inf 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"t.txt:3: expected finite numbers"):
        jm.read_tum(f)
    f.write_text("0 1 2 3 0 0 0 1\n\n1 1 2 3 0 0 0 1e-9\n")
    with pytest.raises(ValueError, match=r"t.txt:3: zero quaternion"):
        jm.read_tum(f)
    f = tmp_path / "e.csv"
    f.write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n1,0,0,0,1,0,0,0\n2,0,0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match=r"e.csv:3: zero quaternion"):
        jm.read_euroc(f)


def test_csv_writer_rejects_arrays_of_the_wrong_shape_and_writes_nothing(tmp_path):
    """Positions of 4 columns (which np.hstack wrote as 9-column rows) and times that do not
    match: a ValueError naming the field, and no file."""
    good = jm.Poses(np.arange(3.0), np.zeros((3, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    for field, value, shape in (("positions", np.zeros((3, 4)), r"\(3, 3\)"), ("times", np.arange(4.0), r"\(3,\)"),
                                ("quaternions", np.zeros((3, 3)), r"\(3, 4\)")):
        if field == "times":  # the times set n: the others are then the wrong size
            field, shape = "positions", r"\(4, 3\)"
            bad = good._replace(times=value)
        else:
            bad = good._replace(**{field: value})
        with pytest.raises(ValueError, match=rf"^poses.{field}: expected shape {shape}"):
            jm.write_csv(tmp_path / "out.csv", bad)
        assert not (tmp_path / "out.csv").exists()


def test_csv_writer_round_trips_exactly(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(9, 4))
    poses = jm.Poses(np.cumsum(rng.uniform(0.01, 1, 9)), rng.normal(size=(9, 3)) * 1e3,
                     q / np.linalg.norm(q, axis=-1, keepdims=True))
    f = tmp_path / "p.csv"
    jm.write_csv(f, poses)
    assert f.read_text().splitlines()[0] == "t,x,y,z,qw,qx,qy,qz"
    back = jm.read_csv(f)
    for a, b in zip(back, poses):
        np.testing.assert_array_equal(a, b)


def _numbers_of_every_kind(rng, count):
    """float64 (count, 2): random bit patterns (every exponent, subnormals, NaN payloads),
    values at repr's notation boundaries (decimal point position -4 and 16), integers near
    2^53 and the special values."""
    bits = rng.integers(0, 2**64, size=count, dtype=np.uint64).view(np.float64)
    scaled = rng.normal(size=count) * 10.0 ** rng.integers(-8, 20, size=count)
    edges = np.array([0.0, -0.0, 1.0, 0.1, 1e15, 1e16, 9999999999999998.0, 2e16 + 8, 1e-4, 1e-5, 0.00012345,
                      1.2345e-5, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, np.nan, -np.nan,
                      np.inf, -np.inf, 1234567890123456.7, 2.0**53, 2.0**53 + 2, 1e22, 1e23, -0.5])
    ints = rng.integers(-(2**54), 2**54, size=count).astype(np.float64)
    return np.concatenate([bits, scaled, np.tile(edges, 2), ints]).reshape(-1, 2)


def test_csv_numbers_are_pythons_repr_with_or_without_the_compiled_formatter(tmp_path, monkeypatch):
    from jaxmotion import _formats

    data = _numbers_of_every_kind(np.random.default_rng(5), 50_000)
    by_python = "".join(",".join(map(repr, row)) + "\n" for row in data.tolist())
    if _formats._host is None:
        pytest.skip("the compiled formatter is not built")
    assert _formats.csv_rows(data) == by_python
    assert _formats.csv_rows(np.asfortranarray(data[:7])) == "".join(by_python.splitlines(True)[:7])
    assert _formats.csv_rows(data[:0]) == ""
    with pytest.raises(TypeError, match="float64 array of shape"):
        _formats._host.format_rows(np.zeros(3))
    # the whole file is the same text either way, across the writer's chunks of rows
    rng = np.random.default_rng(6)
    n = _formats._CSV_CHUNK + 3
    q = rng.normal(size=(n, 4))
    poses = jm.Poses(np.arange(n) * 0.01, rng.normal(size=(n, 3)), q / np.linalg.norm(q, axis=-1, keepdims=True))
    jm.write_csv(tmp_path / "c.csv", poses)
    # JAXMOTION_NATIVE=0 switches the formatter off, as it does the kernel and the scan
    monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    monkeypatch.setattr(_formats._host, "format_rows", lambda data: pytest.fail("the formatter was used"))
    jm.write_csv(tmp_path / "p.csv", poses)
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "p.csv").read_bytes()
    assert len((tmp_path / "c.csv").read_text().splitlines()) == n + 1


def test_progress_reaches_one(tmp_path):
    seen = []
    jm.read_tum(jm._examples.example_path(), progress=seen.append)
    assert seen and seen[-1] == 1.0 and all(0 <= x <= 1 for x in seen)


def test_atomic_write_leaves_no_partial_file(tmp_path):
    from jaxmotion._atomic import atomic_write

    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    with atomic_write(target, "w") as fh:
        fh.write("new")
    assert target.read_text() == "new" and oct(target.stat().st_mode & 0o777) != oct(0o600)


def _random_poses(n, seed=0, t0=1305031102.175304):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=seed).as_quat()[:, [3, 0, 1, 2]]
    q[0] = [0.0, 1.0, 0.0, 0.0]  # a half turn (w = 0), the hard case of matrix -> quaternion
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return jm.Poses(times=t0 + np.cumsum(rng.uniform(0.01, 0.05, n)), positions=rng.normal(size=(n, 3)) * 10,
                    quaternions=q)


def test_tum_writer_reads_back_bit_for_bit(tmp_path):
    poses = _random_poses(50)
    jm.write_tum(tmp_path / "out.txt", poses)
    back = jm.read_tum(tmp_path / "out.txt")
    for a, b in zip(back, poses):
        np.testing.assert_array_equal(a, b)
    # epoch timestamps as written by TUM's tools come back as they were written
    first = (tmp_path / "out.txt").read_text().splitlines()[1].split()
    assert float(first[0]) == poses.times[0] and first[0] == repr(float(poses.times[0]))


def test_euroc_writer_gives_integer_nanoseconds_that_read_back(tmp_path):
    rng = np.random.default_rng(1)
    ns = np.cumsum(rng.integers(1, 10_000_000, size=30)) + 1_000_000  # times below 9e6 s: exact in float64
    path = tmp_path / "in.csv"
    positions = rng.normal(size=(30, 3)).tolist()
    path.write_text("#timestamp [ns],x,y,z,w,x,y,z\n" + "".join(
        f"{k},{p[0]!r},{p[1]!r},{p[2]!r},1.0,0.0,0.0,0.0\n" for k, p in zip(ns.tolist(), positions)))
    poses = jm.read_euroc(path)
    jm.write_euroc(tmp_path / "out.csv", poses)
    text = (tmp_path / "out.csv").read_text().splitlines()
    assert text[0].startswith("#timestamp [ns]")
    assert [int(line.split(",")[0]) for line in text[1:]] == ns.tolist()  # the integers as they were
    back = jm.read_euroc(tmp_path / "out.csv")
    for a, b in zip(back, poses):
        np.testing.assert_array_equal(a, b)
    # epoch nanoseconds: the nearest integer to the exact float64 second, within its spacing
    late = jm.Poses(times=np.array([1.4e9 + 0.123456789]), positions=np.zeros((1, 3)),
                    quaternions=np.array([[1.0, 0, 0, 0]]))
    jm.write_euroc(tmp_path / "late.csv", late)
    k = int((tmp_path / "late.csv").read_text().splitlines()[1].split(",")[0])
    assert k == round(Fraction(float(late.times[0])) * 10**9)


def test_euroc_epoch_nanoseconds_are_kept_exactly_through_a_read_and_a_write(tmp_path):
    """Epoch stamps (~1.4e18 ns) that float64 seconds cannot hold (they resolve ~240 ns):
    read with ``return_nanoseconds`` and written with ``nanoseconds``, the file's integers
    come back as they were; without them, they move (by up to half the float64 spacing).
    Wrong stamps are an error naming the argument and the first index, with no file."""
    rng = np.random.default_rng(3)
    ns = 1_403_636_579_758_555_392 + np.cumsum(rng.integers(4_000_000, 6_000_000, size=40))
    path = tmp_path / "in.csv"
    positions = rng.normal(size=(40, 3)).tolist()
    path.write_text("#timestamp [ns],x,y,z,w,x,y,z\n" + "".join(
        f"{k},{p[0]!r},{p[1]!r},{p[2]!r},1.0,0.0,0.0,0.0\n" for k, p in zip(ns.tolist(), positions)))
    poses, stamps = jm.read_euroc(path, return_nanoseconds=True)
    assert stamps.dtype == np.int64 and stamps.tolist() == ns.tolist()
    for a, b in zip(poses, jm.read_euroc(path)):  # the same poses as without the flag
        np.testing.assert_array_equal(a, b)
    jm.write_euroc(tmp_path / "out.csv", poses, nanoseconds=stamps)
    assert (tmp_path / "out.csv").read_text() == path.read_text().replace("#timestamp [ns],x,y,z,w,x,y,z",
                                                                        jm._formats.EUROC_HEADER)
    jm.write_euroc(tmp_path / "rounded.csv", poses)  # float64 seconds alone: not the file's integers
    rounded = [int(line.split(",")[0]) for line in (tmp_path / "rounded.csv").read_text().splitlines()[1:]]
    moved = np.abs(np.array(rounded) - ns)
    assert moved.max() > 0 and moved.max() <= np.spacing(1.4e9) * 1e9 / 2 + 1, moved.max()
    jm.write_euroc(tmp_path / "small.csv", jm.Poses(np.arange(3) * 1e-9, poses.positions[:3], poses.quaternions[:3]),
                   nanoseconds=np.arange(3, dtype=np.int16))  # small integer types: no overflow in the check
    assert [int(x.split(",")[0]) for x in (tmp_path / "small.csv").read_text().splitlines()[1:]] == [0, 1, 2]
    for bad, message in ((stamps[:3], r"nanoseconds: expected integers of shape \(40,\)"),
                         (stamps.astype(float), "nanoseconds: expected integers"),
                         (stamps + np.where(np.arange(40) == 7, 5_000, 0),
                          r"nanoseconds\[7\] = .* s from poses.times\[7\]")):
        with pytest.raises(ValueError, match=message):
            jm.write_euroc(tmp_path / "bad.csv", poses, nanoseconds=bad)
        assert not (tmp_path / "bad.csv").exists()


def test_kitti_round_trip_and_times(tmp_path):
    poses = _random_poses(40, seed=2)
    jm.write_kitti(tmp_path / "poses.txt", poses)
    lines = (tmp_path / "poses.txt").read_text().splitlines()
    assert len(lines) == 40 and all(len(line.split()) == 12 for line in lines)
    (tmp_path / "times.txt").write_text("".join(f"{t!r}\n" for t in poses.times.tolist()))
    for times in (tmp_path / "times.txt", poses.times):
        back = jm.read_kitti(tmp_path / "poses.txt", times=times)
        np.testing.assert_array_equal(back.times, poses.times)  # times exact
        np.testing.assert_array_equal(back.positions, poses.positions)
        np.testing.assert_allclose(back.quaternions, poses.quaternions, rtol=0, atol=1e-15)  # target 1e-9
    np.testing.assert_array_equal(jm.read_kitti(tmp_path / "poses.txt").times, np.arange(40.0))
    # the rotation matrices against scipy's, and quaternions against scipy's from_matrix
    from scipy.spatial.transform import Rotation

    mats = np.array([[float(v) for v in line.split()] for line in lines]).reshape(-1, 3, 4)[:, :, :3]
    np.testing.assert_allclose(mats, Rotation.from_quat(poses.quaternions[:, [1, 2, 3, 0]]).as_matrix(), atol=1e-15)
    mine = jm.read_kitti(tmp_path / "poses.txt").quaternions
    theirs = Rotation.from_matrix(mats).as_quat()[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(np.abs(np.sum(mine * theirs, -1)), 1.0, rtol=0, atol=1e-15)


def test_kitti_reader_projects_near_rotations_and_names_bad_lines(tmp_path):
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    row = lambda r: " ".join(repr(float(v)) for v in np.concatenate([r, [[1.0], [2.0], [3.0]]], 1).ravel()) + "\n"  # noqa: E731
    path = tmp_path / "p.txt"
    path.write_text(row(rot * (1 + 2e-7)) + row(rot))  # 9-digit files are this far off
    q = jm.read_kitti(path).quaternions
    np.testing.assert_allclose(q, [[np.sqrt(0.5), 0, 0, np.sqrt(0.5)]] * 2, atol=1e-15)
    for bad, message in ((rot * 1.01, r"p.txt:2: the 3x3 part is not orthonormal"),
                         (-rot, r"p.txt:2: the 3x3 part is a reflection")):
        path.write_text(row(rot) + row(bad))
        with pytest.raises(ValueError, match=message):
            jm.read_kitti(path)
    path.write_text(row(rot) + "1 2 3\n")
    with pytest.raises(ValueError, match=r"p.txt:2: expected 12 numbers"):
        jm.read_kitti(path)
    path.write_text(row(rot) * 3)
    with pytest.raises(ValueError, match=r"times: 2 timestamps for the 3 poses"):
        jm.read_kitti(path, times=[0.0, 1.0])


def test_writers_refuse_what_the_readers_reject_and_leave_no_file(tmp_path):
    poses = _random_poses(5)
    bad = poses._replace(positions=np.where(np.arange(5)[:, None] == 3, np.nan, poses.positions))
    for write in (jm.write_tum, jm.write_euroc, jm.write_kitti):
        with pytest.raises(ValueError, match=r"poses.positions: not finite at index \(3, 0\)"):
            write(tmp_path / "x.txt", bad)
        with pytest.raises(ValueError, match=r"poses.quaternions: expected shape \(5, 4\)"):
            write(tmp_path / "x.txt", poses._replace(quaternions=poses.quaternions[:, :3]))
        assert not (tmp_path / "x.txt").exists()
