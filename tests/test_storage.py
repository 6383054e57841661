"""Motion files: NPZ and JSON round trips rebuild the same motion; bad files are named."""

import io
import json
import warnings

import jax
import numpy as np
import pytest

import jaxmotion as jm
from jaxmotion._examples import cube_poses


@pytest.fixture(scope="module")
def cube():
    poses = cube_poses(2)
    return poses, jm.interpolate(poses.positions, poses.quaternions)


@pytest.mark.parametrize("ext", ["npz", "json"])
def test_round_trip_same_evaluation(cube, tmp_path, ext):
    poses, motion = cube
    path = tmp_path / f"m.{ext}"
    jm.write_motion(path, motion, poses)
    stored = jm.read_motion(path)
    t = np.linspace(-0.5, 6.5, 141)
    for name in ("position", "quaternion", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(np.asarray(getattr(stored.motion, name)(t)), np.asarray(getattr(motion, name)(t)))
    for name in ("rho1", "sigma0", "sigma2", "lam1", "admissible", "status"):
        np.testing.assert_array_equal(np.asarray(getattr(stored.motion, name)), np.asarray(getattr(motion, name)))
    for a, b in zip(stored.poses, poses):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("ext", ["npz", "json"])
def test_batched_float32_motion_keeps_shape_and_dtype(tmp_path, ext):
    poses = [cube_poses(2), cube_poses(3)]
    pos = np.stack([p.positions for p in poses]).astype(np.float32)
    quat = np.stack([p.quaternions for p in poses]).astype(np.float32)
    motion = jm.interpolate(pos, quat)
    jm.write_motion(tmp_path / f"b.{ext}", motion)
    stored = jm.read_motion(tmp_path / f"b.{ext}")
    assert stored.poses is None and stored.motion.batch_shape == (2,)
    assert stored.motion.quat_control.dtype == np.float32
    t = np.linspace(0, 6, 13)
    np.testing.assert_array_equal(np.asarray(stored.motion.points(t, np.eye(3))),
                                  np.asarray(motion.points(t, np.eye(3))))


@pytest.mark.parametrize("ext", ["npz", "json"])
def test_float64_file_read_without_x64_says_it_is_float32(cube, tmp_path, ext):
    poses, motion = cube
    path = tmp_path / f"m.{ext}"
    jm.write_motion(path, motion, poses)
    with jax.enable_x64(False):
        with pytest.warns(jm.PrecisionWarning, match="read as float32"):
            stored = jm.read_motion(path)
        assert stored.motion.quat_control.dtype == np.float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # with x64 on: float64, no warning
        assert jm.read_motion(path).motion.quat_control.dtype == np.float64


def test_schema_errors_name_file_and_key(cube, tmp_path):
    poses, motion = cube
    path = tmp_path / "m.json"
    jm.write_motion(path, motion, poses)
    doc = json.loads(path.read_text())
    assert set(doc) >= {"quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1",
                        "admissible", "positions", "quaternions", "times", "format", "version"}
    assert np.asarray(doc["quat_control"]).shape == (6, 3, 4)
    assert np.asarray(doc["numerator_control"]).shape == (6, 5, 3) and np.asarray(doc["origins"]).shape == (6, 3)
    bad = dict(doc, format="other")
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"m.json: expected format 'jaxmotion.motion'"):
        jm.read_motion(path)
    bad = dict(doc, rho1=doc["rho1"][:2])
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"m.json: key 'rho1': expected shape \(3,\)"):
        jm.read_motion(path)
    bad = {k: v for k, v in doc.items() if k != "lam1"}
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"m.json: missing key\(s\) lam1"):
        jm.read_motion(path)
    path.write_text(json.dumps({k: v for k, v in doc.items() if k != "origins"}))  # version 2 needs them
    with pytest.raises(ValueError, match=r"m.json: missing key\(s\) origins"):
        jm.read_motion(path)
    for key, value, message in (("version", "x", r"m.json: expected schema version 2 \(or 1\), got 'x'"),
                                ("dtype", "foo", r"m.json: key 'dtype': expected a float dtype name, got 'foo'"),
                                ("dtype", "int32", r"m.json: key 'dtype': expected a float dtype name")):
        path.write_text(json.dumps(dict(doc, **{key: value})))
        with pytest.raises(ValueError, match=message):
            jm.read_motion(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"m.json: not valid JSON"):
        jm.read_motion(path)
    with pytest.raises(ValueError, match=r"expected a file name ending in .npz or .json"):
        jm.write_motion(tmp_path / "m.txt", motion)
    with pytest.raises(ValueError, match=r"poses.positions: expected shape \(7, 3\)"):
        jm.write_motion(tmp_path / "m.npz", motion, poses._replace(positions=poses.positions[:5]))
    assert not (tmp_path / "m.npz").exists()


def test_garbage_and_truncated_motion_files_are_named_errors(tmp_path):
    p, q = cube_poses(2).positions, cube_poses(2).quaternions
    good = tmp_path / "m.npz"
    jm.write_motion(good, jm.interpolate(p, q))
    raw = good.read_bytes()
    buf = io.BytesIO()
    np.save(buf, np.zeros(3))
    for name, content in (("garbage.npz", b"garbage"), ("truncated.npz", raw[: len(raw) // 2]),
                          ("array.npz", buf.getvalue())):
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(ValueError, match=rf"{name}: not a readable .npz motion file"):
            jm.read_motion(bad)


def test_a_version_1_file_reads_as_the_same_motion(cube, tmp_path):
    """Version 1 files stored the numerators in world coordinates (w = r O + ŵ) and no
    origins; read, they give the motion they stored (origins zero), to rounding."""
    poses, motion = cube
    path = tmp_path / "m.json"
    jm.write_motion(path, motion, poses)
    doc = json.loads(path.read_text())
    weights = np.asarray(motion.weight_control())[..., None]  # (2m, 5, 1): r's coefficients
    world = np.asarray(motion.numerator_control) + weights * np.asarray(motion.origins)[:, None, :]
    old = {k: v for k, v in doc.items() if k != "origins"}
    old.update(version=1, numerator_control=world.tolist())
    path.write_text(json.dumps(old))
    stored = jm.read_motion(path)
    np.testing.assert_array_equal(np.asarray(stored.motion.origins), 0.0)
    t = np.linspace(-0.5, 6.5, 141)
    for name in ("position", "velocity"):
        a, b = np.asarray(getattr(stored.motion, name)(t)), np.asarray(getattr(motion, name)(t))
        # need 1.3e-15 (positions) and 1.5e-14 (velocities: world numerators lose digits there)
        np.testing.assert_allclose(a, b, rtol=0, atol={"position": 1e-14, "velocity": 1e-13}[name] * np.abs(b).max(),
                                   err_msg=name)
    np.testing.assert_array_equal(np.asarray(stored.motion.quaternion(t)), np.asarray(motion.quaternion(t)))


def test_json_cannot_hold_nan_and_says_which_key_npz_can(tmp_path):
    """A NONFINITE_INPUT pair's control points are NaN: JSON refuses them, naming the key and
    index, and leaves no file; NPZ stores and reads them back."""
    poses = cube_poses(2)
    positions = poses.positions.copy()
    positions[3, 1] = np.nan
    motion = jm.interpolate(positions, poses.quaternions, throw=False)
    assert not bool(np.all(np.asarray(motion.admissible)))
    with pytest.raises(ValueError, match=r"m.json: key 'quat_control': nan at index \(2, 0, 0\)|"
                                         r"m.json: key '\w+': (nan|inf|-inf) at index"):
        jm.write_motion(tmp_path / "m.json", motion)
    assert not (tmp_path / "m.json").exists()
    jm.write_motion(tmp_path / "m.npz", motion)
    np.testing.assert_array_equal(np.asarray(jm.read_motion(tmp_path / "m.npz").motion.origins),
                                  np.asarray(motion.origins))
