"""Image sets as users bring them: no frames.csv, a missing image, a calibration OpenCV's model
cannot hold. Run through the real commands."""

import json

import cv2
import numpy as np
import pytest

from tracksynth.render.imageset import ImageSet, ImageSetError, pair_by_name, read_calibration, read_csv

pytestmark = pytest.mark.gl


def one_line(p) -> str:
    err = p.stderr.strip()
    assert "Traceback" not in err and err.count("\n") == 0, p
    return err


def test_evaluate_without_frames_csv_takes_the_times_from_the_scenario(cli, copy_set):
    """Defect 4: a traceback (zero-norm quaternions: the truth times were NaN)."""
    full, bare = copy_set("full"), copy_set("bare")
    (bare / "frames.csv").unlink()
    for d in (full, bare):
        for args in (["detect", d], ["track", d, "--init-from-truth"], ["evaluate", d]):
            p = cli.run(*args)
            assert p.returncode == 0, p
    a, b = read_csv(full / "evaluation.csv"), read_csv(bare / "evaluation.csv")
    np.testing.assert_array_equal(a["t_truth_s"], b["t_truth_s"])  # the same instants, exactly
    np.testing.assert_array_equal(a["tip_err_mm"], b["tip_err_mm"])


def test_a_missing_image_shifts_nothing_and_is_named(cli, copy_set):
    """Defect 5: with cam1/000004.png gone, cam0/000004 was paired with cam1/000005 and so on to
    the end; poses 32 mm off, flagged with the wrong cause."""
    whole, d = copy_set("whole"), copy_set("holed")
    for s in (whole, d):
        (s / "frames.csv").unlink()
    (d / "cam1" / "000004.png").unlink()
    p = cli.run("detect", d)
    assert p.returncode == 0, p
    assert "cam1/ has no image of frame 4: only cam0/000004.png" in p.stdout
    status = read_csv(d / "detections_status.csv")
    rows = {(f, c): (im, st) for f, c, im, st in zip(status["frame"], status["camera"], status["image"],
                                                     status["status"])}
    assert rows[(4, 1)] == ("", "missing") and rows[(4, 0)] == ("cam0/000004.png", "ok")
    assert all(rows[(f, 1)] == (f"cam1/{f:06d}.png", "ok") for f in range(9) if f != 4)  # the pairing, recorded
    assert json.loads((d / "detections.json").read_text())["pairing"] == "frame number in the file name"
    for s in (whole, d):
        for args in (["detect", s, "--overwrite"], ["track", s, "--init-from-truth"], ["evaluate", s]):
            assert cli.run(*args).returncode == 0
    a, b = read_csv(whole / "evaluation.csv"), read_csv(d / "evaluation.csv")
    assert b["found"][4] == 0 and a["found"][4] == 1
    others = np.arange(9) != 4
    np.testing.assert_array_equal(b["found"][others], a["found"][others])
    # the same pixels paired the same way: the same poses, to the tracker's rounding (1e-6 mm in tracks.csv)
    np.testing.assert_allclose(b["tip_err_mm"][others], a["tip_err_mm"][others], rtol=0, atol=1e-5)


def test_pairing_by_name_without_numbers_is_natural(tmp_path):
    for cam, names in ((0, ["shot_b", "shot_a", "extra"]), (1, ["shot_a", "shot_b"])):
        (tmp_path / f"cam{cam}").mkdir()
        for n in names:
            (tmp_path / f"cam{cam}" / f"{n}.png").write_bytes(b"")
    entries, how = pair_by_name(tmp_path)
    assert how == "file name"
    got = sorted((e.frame, e.camera, e.image.name) for e in entries)
    assert got == [(0, 0, "extra.png"), (1, 0, "shot_a.png"), (1, 1, "shot_a.png"), (2, 0, "shot_b.png"),
                   (2, 1, "shot_b.png")]
    # numbers in every name: the number is the frame, whatever the prefix (shot_2 before shot_10)
    for cam, prefix in ((0, "left"), (1, "right")):
        for p in (tmp_path / f"cam{cam}").iterdir():
            p.unlink()
        for k in (2, 10, 1):
            (tmp_path / f"cam{cam}" / f"{prefix}_{k}.png").write_bytes(b"")
    entries, how = pair_by_name(tmp_path)
    assert how == "frame number in the file name"
    assert sorted((e.frame, e.camera, e.image.name) for e in entries)[:4] == [
        (1, 0, "left_1.png"), (1, 1, "right_1.png"), (2, 0, "left_2.png"), (2, 1, "right_2.png")]
    (tmp_path / "cam0" / "left_2.tif").write_bytes(b"")
    with pytest.raises(ImageSetError, match="left_2.png and left_2.tif are two images of one name"):
        pair_by_name(tmp_path)


@pytest.mark.parametrize("entry, value, message", [
    ((0, 1), 1e9, r"K1\[0\]\[1\] \(skew\) must be 0, got 1e\+09"),
    ((2, 2), 0.0, r"K1\[2\]\[2\] must be 1, got 0"),
    ((2, 0), 0.5, r"K1\[2\]\[0\] must be 0, got 0.5"),
    ((1, 0), 3.0, r"K1\[1\]\[0\] must be 0, got 3"),
])
def test_a_camera_matrix_opencv_cannot_represent_is_refused(cli, copy_set, entry, value, message):
    """Defect 6: skew, K[2][2] = 0 or a non-zero bottom row passed silently (only fx, fy, cx,
    cy were used)."""
    d = copy_set()
    fs = cv2.FileStorage(str(d / "calibration.yaml"), cv2.FILE_STORAGE_READ)
    data = {k: fs.getNode(k).mat() for k in ("K1", "D1", "K2", "D2", "R", "T")}
    w, h = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
    fs.release()
    data["K1"][entry] = value
    out = cv2.FileStorage(str(d / "calibration.yaml"), cv2.FILE_STORAGE_WRITE)
    out.write("image_width", w)
    out.write("image_height", h)
    for k, v in data.items():
        out.write(k, v)
    out.release()
    with pytest.raises(ImageSetError, match=message):
        read_calibration(d / "calibration.yaml")
    p = cli.run("detect", d)
    assert p.returncode == 2 and "OpenCV's camera model is [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]" in one_line(p)
    assert not (d / "detections.csv").exists()


def test_a_calibration_written_by_tracksynth_reads_back(rendered_set):
    assert ImageSet.open(rendered_set).rig.camera1.k1 == pytest.approx(-0.08, abs=0)
