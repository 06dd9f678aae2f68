"""scikit-surgery's calibration layout: written by `render --export sksurgery`, read when alone."""

import hashlib
import json

import numpy as np
import pytest

import tracksynth as ts
from tracksynth.render.imageset import ImageSetError, read_calibration
from tracksynth.render.sksurgery import read_sksurgery, sksurgery_files
from tracksynth.scene import Camera, Pose, StereoRig


def distorted_rig():
    c1 = Camera(640, 480, 500.0, 505.0, 320.5, 240.25, -0.1, 0.02, 0.001, -0.002, 0.003)
    c2 = Camera(640, 480, 510.0, 508.0, 318.0, 242.0, 0.05, -0.01, 0.0, 0.001, 0.0)
    return StereoRig(c1, c2, Pose((0.01, -0.3, 0.02), (-480.0, 3.0, 70.0)), Pose())


def test_the_files_hold_the_rig_and_read_back_to_it(tmp_path):
    rig = distorted_rig()
    for name, data in sksurgery_files(rig).items():
        (tmp_path / name).write_bytes(data)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"calib.{k}.txt" for k in ("left.intrinsics", "left.distortion", "right.intrinsics", "right.distortion",
                                   "l2r", "essential", "fundamental"))
    back = read_sksurgery(tmp_path, 640, 480)
    for a, b in ((back.camera1, rig.camera1), (back.camera2, rig.camera2)):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.D, b.D)
    np.testing.assert_allclose(back.R, rig.R, atol=1e-15)
    np.testing.assert_allclose(back.T, rig.T, atol=1e-12)
    # the fundamental matrix is the epipolar constraint of the two cameras (ideal pixels)
    F = np.loadtxt(tmp_path / "calib.fundamental.txt")
    X = np.array([[10.0, -20.0, 1500.0], [-300.0, 100.0, 1100.0], [250.0, 200.0, 2200.0]])
    x1 = X @ rig.camera1.K.T
    X2 = X @ rig.R.T + rig.T
    x2 = X2 @ rig.camera2.K.T
    x1, x2 = x1 / x1[:, 2:], x2 / x2[:, 2:]
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", x2, F, x1), 0.0, atol=1e-9)


def test_a_skewed_camera_matrix_is_refused(tmp_path):
    for name, data in sksurgery_files(distorted_rig()).items():
        (tmp_path / name).write_bytes(data)
    K = np.loadtxt(tmp_path / "calib.left.intrinsics.txt")
    K[0, 1] = 3.0
    np.savetxt(tmp_path / "calib.left.intrinsics.txt", K)
    with pytest.raises(ImageSetError, match="calib.left.intrinsics.txt: OpenCV's camera matrix has no skew"):
        read_sksurgery(tmp_path, 640, 480)


@pytest.mark.gl
def test_render_exports_it_and_a_set_with_only_that_layout_is_read_and_tracked(tmp_path):
    from tracksynth.scenarios.cli import main

    assert main(["render", "default", "--out", str(tmp_path / "s"), "--frames", "3", "--export", "sksurgery"]) == 0
    s = tmp_path / "s"
    man = json.loads((s / "manifest.json").read_text())
    for name in sksurgery_files(read_calibration(s / "calibration.yaml")):
        assert man["files"][name] == hashlib.sha256((s / name).read_bytes()).hexdigest()
    rig = read_calibration(s / "calibration.yaml")
    (s / "calibration.yaml").unlink()
    iset = ts.read_image_set(s)
    np.testing.assert_array_equal(iset.rig.camera1.K, rig.camera1.K)
    np.testing.assert_allclose(iset.rig.T, rig.T, atol=1e-12)
    assert iset.rig.camera1.width_px == 1280 and iset.rig.camera1.height_px == 1024
    assert main(["detect", str(s)]) == 0
    assert main(["track", str(s), "--init-from-truth"]) == 0
    assert (s / "tracks.csv").read_text().count("\n") == 4
