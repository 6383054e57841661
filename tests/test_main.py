import subprocess
import sys

import numpy as np

import jaxmotion as jm
from jaxmotion._formats import example_path, load_example, read_tum


def test_read_tum_against_hand_checked_rows():
    poses = read_tum(example_path())
    assert poses.positions.shape == (3000, 3)
    # first data row: 1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986
    np.testing.assert_allclose(poses.times[0], 1305031098.6659)
    np.testing.assert_allclose(poses.positions[0], [1.3563, 0.6305, 1.6380])
    np.testing.assert_allclose(poses.quaternions[0], [-0.3986, 0.6132, 0.5962, -0.3311])  # scalar first
    assert len(load_example(10).times) % 2 == 1


def test_read_tum_reports_file_and_line(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("# header\n1 2 3 4 0 0 0 1\n1 2 3\n")
    import pytest

    with pytest.raises(ValueError, match=r"bad.txt:3: expected 8 columns"):
        read_tum(bad)


def test_main_job_on_the_bundled_trajectory():
    out = subprocess.run([sys.executable, "-m", "jaxmotion", "--stride", "10"], capture_output=True, text=True,
                         check=True)
    assert "poses 299, pairs 149, admissible" in out.stdout
    assert "interpolation error" in out.stdout and "G1 defect" in out.stdout


def test_summary_on_real_data_interpolates_and_is_g1():
    from jaxmotion.__main__ import summary

    poses = load_example(10)
    s = summary(poses.positions, poses.quaternions)
    assert s["max_position_error"] <= 1e-12 and s["max_rotation_error_rad"] <= 1e-12
    assert s["max_g1_defect_admissible"] <= 1e-8
    # default estimates on real data: a share of the pairs is inadmissible (NOTES), flagged
    assert 0 < s["admissible"] < s["pairs"]
    motion = jm.interpolate(poses.positions, poses.quaternions)
    assert np.isfinite(np.asarray(motion.quat_control)).all()
