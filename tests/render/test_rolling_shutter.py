"""A rolling shutter: every row integrates the scene over its own window, and each marker's truth
is taken at the instant its row sees it."""

import hashlib

import numpy as np
import pytest

from tracksynth.detect import DetectorParams, detect_blobs
from tracksynth.render.frames import frame_timing, render_camera_frame
from tracksynth.render.renderer import Renderer, Spheres, instants
from tracksynth.scene import (Camera, ExposureTiming, Linear, MarkerTool, Pose, RenderSettings, Scenario, Sensor,
                              StereoRig, StereoTiming, ToolInstance, builtin_tool, default_scenario)
from tracksynth.scene.exposure import rolling_capture_times
from tracksynth.scene.tolerances import TOL

pytestmark = pytest.mark.gl

CAM = Camera(640, 512, 620.0, 620.0, 319.5, 255.5)
RIG = StereoRig.toed_in(CAM, 500.0, 1500.0)
#: linear 16-bit sensor without noise, as in test_exposure.py: the moments are the coverage's
LINEAR = Sensor(bit_depth=16, full_well_e=1e7, gain_dn_per_e=0.006, dark_level_dn=0.0, read_noise_e=0.0,
                shot_noise=False, marker_flux_e_per_s=1e9)
EXPOSURE_S = 1e-3
ROW_DELAY = lambda readout_s: readout_s / (CAM.height_px - 1)  # s per row


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def _scenario(motion, readout_s, tool=None, supersampling=8, camera2_readout_s=0.0):
    return Scenario(name="rs", frames=2, frame_rate_hz=50.0, rig=RIG, noise=False, sensor=LINEAR,
                    render=RenderSettings(supersampling=supersampling),
                    timing=StereoTiming(ExposureTiming(0.0, EXPOSURE_S, readout_s=readout_s),
                                        ExposureTiming(0.0, EXPOSURE_S, readout_s=camera2_readout_s)),
                    tools=(ToolInstance(tool or builtin_tool("tool1"), motion),))


def _detected(cf, camera=CAM):
    """Detections in the order of cf.markers (each truth's nearest blob), and the truths."""
    uv = detect_blobs(cf.image, DetectorParams(), camera=camera).uv
    truth = np.array([[m[6], m[7]] for m in cf.markers])
    d = np.linalg.norm(uv[None] - truth[:, None], axis=-1)
    assert np.all(d.min(axis=1) < 1.0), "every marker detected"
    return uv[d.argmin(axis=1)], truth


def test_global_shutter_renders_are_byte_identical_to_before_the_rolling_shutter():
    """readout_s = 0 takes the global-shutter path: the images of the default scenario plus a tool
    with a body and a stray, two frames, both cameras, with noise, hash to what the coverage
    shader with one atan per pixel edge rendered on this platform (OSMesa, llvmpipe). History:
    from 25a3fd0 on, supersampled coverage gave 2fc04ec7...; analytic coverage (4ad325ae...)
    moved the centroids of the 32 visible markers by 0.0054 px on average, 0.016 px at most,
    noise off; the one-atan shader changed the float32 coverage by at most 8.4e-6 (16-tool page), which
    with noise off changed one pixel by 1 DN (centroids moved 2.8e-5 px on average, 9.1e-4 at
    most: that pixel's marker), and with noise on redrew the shot noise of 461 pixels (whose
    draws follow the exact float values; centroids 0.0028 px on average, 0.0076 at most). The
    pointer's body reaching its own markers' groups made them analytic too (render.occlusion, in
    place of 4x4 supersampling at 8 offsets): noise off, those 16 marker images (4 markers, 2
    frames, 2 cameras) moved by 0.0032 px RMS, 0.0051 px at most, 282 pixels by up to 5 DN, the
    other 16 not at all; noise on, the changed values redraw the shot noise after them, and all 32
    moved, 0.0045 px RMS, 0.0093 px at most. The instants chosen where a body's image comes near
    the markers' (frames.OCCLUDING_SLOPE_FACTOR: V three times a bare silhouette's, 31 -> 53 and
    29 -> 50 instants), against the markers' own instants: noise off 4 pixels by 1 DN, the 36
    blobs moved 0.0003 px RMS, 0.0011 at most; noise on 319 pixels by up to 4 DN (the shot noise
    redrawn after them), 0.0028 px RMS, 0.0083 at most."""
    extra = Scenario.from_toml('''
[[tools]]
name = "pointer"
markers_mm = [[0, 0, 0], [50, 0, 0], [0, 80, 0], [30, 40, 10]]
radius_mm = 5.75
tip_mm = [0.0, -120.0, 0.0]
body = { kind = "box", extents_mm = [60, 100, 8], T_tool_body = { t_mm = [20, 40, -15] } }
[tools.motion]
kind = "linear"
pose = { rotvec_rad = [3.0, 0.2, 0.0], t_mm = [300.0, 50.0, 1400.0] }
velocity_mm_s = [-300.0, 200.0, 0.0]
[[strays]]
position_mm = [-200.0, 100.0, 1300.0]
radius_mm = 3.0
''')
    sc = default_scenario(frames=2)
    sc = sc.replace(tools=sc.tools + extra.tools, strays=extra.strays)
    r = Renderer()
    try:
        h = hashlib.sha256()
        for f in range(2):
            for c in (0, 1):
                cf = render_camera_frame(r, sc, f, c)
                h.update(cf.image.tobytes())
                assert all(m[-1] == cf.timing.t_capture_s for m in cf.markers)  # global: the frame's instant
    finally:
        r.close()
    assert h.hexdigest() == "38217c648edf7923519140927b167ca5b96011a2c6fcd9f139bfb37b998a6b32"


def test_each_row_is_the_global_shutter_image_of_its_own_window(renderer):
    """The rolling render equals, row by row, a global-shutter render of the scene at that row's
    own instants (same instants, same sub-pixel grid offsets): the rolling shutter adds no
    approximation of its own, so its accuracy is the global-shutter renderer's (README table:
    0.004-0.010 px at 4x4)."""
    sc = _scenario(Linear(Pose((np.pi, 0.0, 0.0), (250.0, 0.0, 1500.0)), (900.0, 700.0, -300.0), (0.5, 1.0, 2.0)),
                   readout_s=20e-3, supersampling=4)
    cam = RIG.camera1
    timing = frame_timing(sc, 1, 0)
    n = 8
    t = instants(timing.t_exposure_start_s, timing.exposure_s, n)
    t_rows = t[None, :] + ROW_DELAY(20e-3) * np.arange(cam.height_px)[:, None]
    R, p = sc.tools[0].motion.poses(t_rows)
    C = np.einsum("...ij,nj->...ni", R, sc.tools[0].tool.markers) + p[..., None, :]  # (H, n, 4, 3)
    radius, bright = np.full(4, 5.75), np.ones(4)
    rolling, drawn = renderer.coverage(cam, Spheres(C, radius, bright), supersampling=4)
    assert drawn.all()
    rows = np.nonzero(rolling.sum(axis=1))[0]
    assert len(rows) > 10
    reference = np.zeros_like(rolling)
    for r in range(rows.min() - 2, rows.max() + 3):
        reference[r] = renderer.coverage(cam, Spheres(C[r], radius, bright), supersampling=4)[0][r]
    # float32 sums of the same samples, added in another order
    np.testing.assert_allclose(rolling, reference, rtol=0, atol=1e-6)
    assert rolling.sum() == pytest.approx(reference.sum(), rel=1e-6)


def test_each_analytic_row_is_the_exact_global_image_of_its_own_window(renderer):
    """With analytic coverage, row by row the rolling image is the exact global-shutter coverage
    of that row's own instants (to float32 rounding): the rolling shutter stays exact, and two
    markers sharing rows are added as they are in a global frame."""
    sc = _scenario(Linear(Pose((np.pi, 0.0, 0.0), (250.0, 0.0, 1500.0)), (900.0, 700.0, -300.0), (0.5, 1.0, 2.0)),
                   readout_s=20e-3)
    cam = RIG.camera1
    timing = frame_timing(sc, 1, 0)
    n = 5
    t = instants(timing.t_exposure_start_s, timing.exposure_s, n)
    t_rows = t[None, :] + ROW_DELAY(20e-3) * np.arange(cam.height_px)[:, None]
    R, p = sc.tools[0].motion.poses(t_rows)
    C = np.einsum("...ij,nj->...ni", R, sc.tools[0].tool.markers) + p[..., None, :]  # (H, n, 4, 3)
    radius, bright = np.full(4, 5.75), np.ones(4)
    rolling, drawn = renderer.coverage(cam, Spheres(C, radius, bright), method="analytic")
    assert drawn.all()
    rows = np.nonzero(rolling.sum(axis=1))[0]
    assert len(rows) > 10
    from tracksynth.render.coverage import coverage_image

    reference = np.zeros_like(rolling)
    for r in range(rows.min() - 2, rows.max() + 3):  # the exact global image of row r's window, row r of it
        reference[r] = coverage_image(cam, C[r], radius, bright, 0, r, cam.width_px, 1)[0][0]
    np.testing.assert_allclose(rolling, reference, rtol=0, atol=1e-6)  # float32


def test_rows_with_an_occluding_body_are_the_global_shutter_rows_too(renderer):
    """The same with a tool body in front of half a marker (bodies are drawn per row, at the row's
    own instants, as occluders) and a stray spot that does not move."""
    from tracksynth.render.frames import _poses_cam
    from tracksynth.render.renderer import Bodies
    from tracksynth.scene import Stray, ToolBody

    body = ToolBody("box", (12.0, 70.0, 2.0), Pose(t_mm=(38.0, 0.0, 20.0)))  # over the +x markers' edge
    tool = MarkerTool("shaded", builtin_tool("tool1").markers_mm, tip_mm=(0.0, -85.0, 0.0), body=body)
    sc = _scenario(Linear(Pose((np.pi, 0.0, 0.0), (150.0, 40.0, 1300.0)), (-700.0, 900.0, 0.0), (0.4, 0.0, 1.5)),
                   readout_s=15e-3, tool=tool, supersampling=4).replace(strays=(Stray((-150.0, 60.0, 1200.0), 3.0),))
    cam = RIG.camera1
    timing = frame_timing(sc, 0, 0)
    t = instants(timing.t_exposure_start_s, timing.exposure_s, 8)
    t_rows = t[None, :] + ROW_DELAY(15e-3) * np.arange(cam.height_px)[:, None]
    (R, p), = _poses_cam(sc, 0, t_rows)
    C = np.einsum("...ij,nj->...ni", R, tool.markers) + p[..., None, :]
    C = np.concatenate([C, np.broadcast_to(np.array(sc.strays[0].position_mm), t_rows.shape + (1, 3))], axis=-2)
    mesh = body.trimesh()
    V = np.einsum("...ij,nj->...ni", R, np.asarray(mesh.vertices)) + p[..., None, :]
    radius, bright = np.array([5.75] * 4 + [3.0]), np.ones(5)
    rolling, _ = renderer.coverage(cam, Spheres(C, radius, bright), Bodies(((V, np.asarray(mesh.faces)),)),
                                   supersampling=4)
    rows = np.nonzero(rolling.sum(axis=1))[0]
    reference = np.zeros_like(rolling)
    for r in range(rows.min() - 2, rows.max() + 3):
        reference[r] = renderer.coverage(cam, Spheres(C[r], radius, bright), Bodies(((V[r], np.asarray(mesh.faces)),)),
                                         supersampling=4)[0][r]
    # Bodies are clipped to each tile's box, and the box of a row-by-row render differs from the
    # rolling render's: a supersample lying exactly on an edge the clipping made may fall on
    # either side of it. So: equal to rounding but for single supersamples of single instants,
    # 1 / (s^2 n) each, in a handful of pixels.
    diff = np.abs(rolling - reference)
    one_sample = 1.0 / (4 * 4 * 8)
    assert diff.max() <= one_sample + 1e-6
    assert np.count_nonzero(diff > 1e-6) <= 3
    # and the body does hide part of a marker: less light than without it
    bare, _ = renderer.coverage(cam, Spheres(C, radius, bright), supersampling=4)
    assert rolling.sum() < bare.sum() - 5.0


@pytest.mark.parametrize("velocity_mm_s, readout_s", [
    ((1200.0, 0.0, 0.0), 10e-3),      # across the rows
    ((0.0, 1000.0, 0.0), 15e-3),      # along the readout: the fixed point matters (rows move while read)
    ((0.0, -1000.0, 300.0), 15e-3),   # against it, and in depth
    ((800.0, 600.0, -400.0), 25e-3),
])
def test_a_marker_at_constant_velocity_is_detected_at_its_truth(renderer, velocity_mm_s, readout_s):
    """u_px, v_px of markers.csv is the projection at t_capture_s, the mid-exposure of the row
    through the projected centre: the centroid of a rolling-shutter blob (a sheared disc, for
    constant image velocity exactly an affine image of the global-shutter blob, whose centroid is
    that fixed point) lies there within the blurred-centroid tolerance, while the frame's own
    instant is millimetres away."""
    sc = _scenario(Linear(Pose((np.pi, 0.0, 0.0), (250.0, -100.0, 1500.0)), velocity_mm_s, (0.0, 0.0, 0.0)), readout_s)
    errors, shifts = [], []
    for frame in range(2):
        cf = render_camera_frame(renderer, sc, frame, 0)
        uv, truth = _detected(cf)
        errors.append(uv - truth)
        t_cap = np.array([m[-1] for m in cf.markers])
        # t_capture_s is the mid-exposure of the row through the marker's centre, consistently
        np.testing.assert_allclose(t_cap, cf.timing.t_capture_s + ROW_DELAY(readout_s) * truth[:, 1],
                                   rtol=0, atol=1e-12)
        R, p = sc.tools[0].motion.poses(np.array([cf.timing.t_capture_s]))
        uv_frame = CAM.project(sc.tools[0].tool.markers @ R[0].T + p[0])
        shifts.append(np.linalg.norm(uv_frame - truth, axis=1))
    errors = np.concatenate(errors)
    rms = np.sqrt(np.mean(np.sum(errors ** 2, axis=1)))
    assert rms <= TOL.blur_centroid_px
    assert np.min(shifts) > 50 * TOL.blur_centroid_px  # the rolling shutter really moved them


def test_the_shift_against_a_global_shutter_is_the_image_velocity_times_the_row_delay(renderer):
    """A tool moving along camera 1's x at constant depth: every marker keeps its row and moves
    at a constant w = fx vx / z px/s, so a rolling camera sees it w a v later, a the row delay."""
    vx, z, readout = 1500.0, 1500.0, 12e-3
    motion = Linear(Pose((np.pi, 0.0, 0.0), (200.0, -60.0, z)), (vx, 0.0, 0.0), (0.0, 0.0, 0.0))
    w = CAM.fx_px * vx / z  # px/s
    for frame in range(2):
        glob, _ = _detected(render_camera_frame(renderer, _scenario(motion, 0.0), frame, 0))
        roll, _ = _detected(render_camera_frame(renderer, _scenario(motion, readout), frame, 0))
        expected = np.stack([w * ROW_DELAY(readout) * glob[:, 1], np.zeros(len(glob))], axis=1)
        # two centroids' pixelisation biases (TOL.pixelisation_px each) at different phases
        np.testing.assert_allclose(roll - glob, expected, atol=2 * TOL.pixelisation_px)
        assert expected[:, 0].min() > 3.0  # px: a real shift


def test_a_vertical_bar_is_skewed(renderer):
    """A column of markers moving sideways: a global shutter sees it vertical, a rolling one sees
    it lean by the image velocity times the row delay, w a px per row (the classic skew)."""
    ys = np.arange(-160.0, 161.0, 40.0)
    bar = MarkerTool("bar", tuple((0.0, y, 0.0) for y in ys) + ((60.0, 0.0, 0.0),), radius_mm=4.0)
    vx, z, readout = -1000.0, 1400.0, 20e-3
    motion = Linear(Pose((0.0, 0.0, 0.0), (100.0, 0.0, z)), (vx, 0.0, 0.0), (0.0, 0.0, 0.0))
    w = CAM.fx_px * vx / z
    slopes = {}
    for ro in (0.0, readout):
        cf = render_camera_frame(renderer, _scenario(motion, ro, tool=bar), 0, 0)
        uv, truth = _detected(cf)
        column = uv[:len(ys)]
        slopes[ro] = np.polyfit(column[:, 1], column[:, 0], 1)[0]  # du/dv
        np.testing.assert_allclose(uv, truth, atol=2 * TOL.blur_centroid_px)
    # the slope of a least-squares line through 9 centroids over ~140 rows: its error is the
    # centroid error (<= 0.02 px) over the rows' spread, ~1e-4 px per row
    assert slopes[0.0] == pytest.approx(0.0, abs=5e-4)
    assert slopes[readout] == pytest.approx(w * ROW_DELAY(readout), abs=5e-4)
    assert abs(w * ROW_DELAY(readout)) > 0.01  # px per row: 2.4 px over the bar


def test_rolling_capture_times_solve_the_fixed_point():
    timing = ExposureTiming(exposure_s=2e-3, readout_s=30e-3)
    H = 1024
    v = lambda t: 400.0 + 5000.0 * (t - 0.1)  # a marker crossing 5000 rows/s (a fast one)
    t = rolling_capture_times(timing, 0.1, H, lambda tk: v(tk), 1)[0]
    assert t == pytest.approx(0.1 + 1e-3 + timing.row_delay_s(v(t), H), abs=1e-12)
    # global shutter: the frame's mid-exposure for every marker
    np.testing.assert_array_equal(rolling_capture_times(ExposureTiming(exposure_s=2e-3), 0.1, H, None, 3),
                                  np.full(3, 0.1 + 1e-3))


def test_markers_csv_carries_t_capture_s_and_sets_without_it_still_read(renderer, tmp_path):
    """The image set holds each marker's capture instant; a set written before the column
    existed (markers.csv without it) reads as before."""
    from tracksynth.render.imageset import ImageSet
    from tracksynth.render.stream import render_frames, write_image_set

    sc = _scenario(Linear(Pose((np.pi, 0.0, 0.0), (250.0, 0.0, 1500.0)), (0.0, 800.0, 0.0), (0.0, 0.0, 0.0)),
                   readout_s=10e-3, camera2_readout_s=5e-3)
    frames = list(render_frames(sc, renderer=renderer))
    out = write_image_set(frames, sc, tmp_path / "set")
    m = ImageSet.open(out).ground_truth("markers")
    expected = [row[-1] for f in frames for cf in f.cameras for row in cf.markers]
    np.testing.assert_array_equal(np.sort(m["t_capture_s"]), np.sort(expected))
    t0 = {(f.frame, cf.camera): cf.timing.t_capture_s for f in frames for cf in f.cameras}
    late = m["t_capture_s"] - np.array([t0[k] for k in zip(m["frame"].tolist(), m["camera"].tolist())])
    assert np.all(late > 0) and np.all(late < 10e-3)  # rows below row 0, read within the readout
    assert Scenario.load(out / "scenario.toml").timing.camera1.readout_s == 10e-3  # it reproduces
    lines = (out / "markers.csv").read_text().splitlines()
    (out / "markers.csv").write_text("\n".join(line.rsplit(",", 1)[0] for line in lines) + "\n")
    old = ImageSet.open(out).ground_truth("markers")
    assert "t_capture_s" not in old
    np.testing.assert_array_equal(old["u_px"], m["u_px"])


def test_readout_s_is_validated_and_read_from_toml():
    sc = Scenario.from_toml("[timing.camera2]\nreadout_s = 0.012\n")
    assert sc.timing.camera2.readout_s == 0.012 and not sc.timing.camera1.rolling
    assert Scenario.from_toml(sc.to_toml()) == sc
    from tracksynth.scene import ScenarioError

    with pytest.raises(ScenarioError, match=r"timing.camera1.readout_s must be in \[0, 1\] s, got -0.001"):
        Scenario.from_toml("[timing.camera1]\nreadout_s = -0.001\n")
