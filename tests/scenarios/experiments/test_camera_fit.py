"""The fit of the camera presets' free parameters: the calibration error's rule (each parameter's
standard deviation moves the image by the stated pixels), the units' figures on exact
detections, the misfit, and the sweep spec the search runs on."""

import numpy as np
import pytest

from tracksynth.scene import camera_preset
from tracksynth.scenarios.experiments import camera_fit as cf
from tracksynth.triangulate.calibration_error import CalibrationError, perturb_rig


@pytest.mark.parametrize("name", ["vicra", "fusiontrack500"])
def test_each_parameter_moves_the_image_by_the_stated_pixels(name):
    c = camera_preset(name)
    rig, s = c.rig, 0.02
    sigma = cf.calibration_sigma(c, s).as_vector()
    f, half = rig.camera1.fx_px, rig.camera1.width_px / 2
    z0, z1 = c.volume.depth_range_mm
    z = 0.5 * (z0 + z1)
    # the points each rule is stated at: on camera 2's axis at the middle depth (rotation about
    # x, y; translation across), at the image's edge (rotation about z, focal length, k1) and at
    # its edge and middle depth (translation along the axis); principal point anywhere
    axis2 = np.linalg.solve(rig.R, np.array([0.0, 0.0, z]) - rig.T)  # camera 1 point on camera 2's axis
    edge2 = np.linalg.solve(rig.R, np.array([half / f * z, 0.0, z]) - rig.T)
    edge1 = np.array([half / f * z, 0.0, z])
    for j, where in enumerate([axis2, axis2, edge2, axis2, axis2, edge2, edge1, edge2, edge1, edge1, edge2, edge2,
                               edge1, edge2]):
        e = np.zeros(14)
        e[j] = sigma[j]
        est = perturb_rig(rig, CalibrationError.from_vector(e))
        cam, X = (0, where) if j in (6, 8, 9, 12) else (1, where @ rig.R.T + rig.T)
        if cam == 0:
            shift = est.camera1.project(where[None]) - rig.camera1.project(where[None])
        else:
            X_est = where @ est.R.T + est.T
            shift = est.camera2.project(X_est[None]) - rig.camera2.project(X[None])
        if j < 3:
            # camera 2's rotation: perturb_rig turns camera 2's frame about camera 1's centre (T in
            # camera 2's frame), so the point moves by d = dtheta x (p2 - T), which the rule's
            # "f dtheta" leaves out; the image moves by f (d_xy z - xy d_z) / z^2 (first order)
            p2 = where @ rig.R.T + rig.T
            d = np.cross(np.eye(3)[j] * sigma[j], p2 - rig.T)
            want = rig.camera2.fx_px * (d[:2] * p2[2] - p2[:2] * d[2]) / p2[2] ** 2
            np.testing.assert_allclose(shift[0], want, rtol=0.01, atol=1e-3 * s)  # second order: (s / f)^2 scale
            # ... which is the stated s within the baseline's lever (docs/cameras.md)
            assert 0.85 * s < np.linalg.norm(shift) < 1.7 * s
        else:
            # the sd moves the image by s px, to within the second-order term (the steps are
            # 1e-4 of the image scale, so 1 % is generous)
            assert np.linalg.norm(shift) == pytest.approx(s, rel=0.01), (j, shift)


def test_units_on_exact_detections_measure_the_calibration_alone():
    c = camera_preset("vicra")
    rig = c.rig
    T = rig.T_cam1_rig
    st_rig = c.volume.stations(300.0, margin_mm=cf.RADIUS_MM)
    st = st_rig @ T.R.T + T.t
    uv1 = [rig.camera1.project(p[None]).repeat(2, 0) for p in st]
    uv2 = [rig.camera2.project((p @ rig.R.T + rig.T)[None]).repeat(2, 0) for p in st]
    det = cf.Detections(st, c.volume.regions(st_rig), uv1, uv2, 0, [])
    exact = cf.unit_figures("vicra", det, [CalibrationError()])
    assert exact["rms_mm"] < 1e-9 and exact["calibration_rms_mm"] < 1e-9
    f = cf.unit_figures("vicra", det, cf.unit_errors(c, 0.03, range(32)))
    # noise-free detections: every error is the calibration's, alike in both frames of a station
    assert f["rms_mm"] == pytest.approx(f["calibration_rms_mm"], rel=1e-9)
    assert f["trueness_mm"] == pytest.approx(f["rms_mm"], rel=1e-9) and f["precision_mm"] < 1e-9
    # the first-order Jacobian: its residual is second order, so halving the error quarters it
    half = cf.unit_figures("vicra", det, cf.unit_errors(c, 0.015, range(32)))
    assert f["first_order_residual_mm"] < 1e-3 * f["calibration_rms_mm"]
    assert half["first_order_residual_mm"] / f["first_order_residual_mm"] == pytest.approx(0.25, rel=0.05)
    # the error is linear in the residual: the same draws at half the size give half the RMS
    assert half["calibration_rms_mm"] / f["calibration_rms_mm"] == pytest.approx(0.5, rel=0.01)


def _rigid(rng):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rng.normal(size=3) * 0.1), rng.normal(size=3) * 5.0


def test_a_rigid_motion_is_registered_away_and_a_scaling_is_left_exactly():
    rng = np.random.default_rng(7)
    truth = rng.uniform(-400, 400, size=(60, 3)) + [0.0, 0.0, 1600.0]
    R, t = _rigid(rng)
    # a pure rigid motion of the whole cloud: nothing is left
    assert np.abs(cf.registered_residuals(truth, R.apply(truth) + t)).max() < 1e-9
    # a scaling by (1 + eps) about the centroid is orthogonal to every rigid motion (its best
    # rotation is the identity, its best translation matches the centroids): the residual is
    # eps (p - c) exactly, whatever rigid motion is put on top
    eps, c = 2e-4, truth.mean(0)
    scaled = c + (1 + eps) * (truth - c)
    res = cf.registered_residuals(truth, R.apply(scaled) + t)
    np.testing.assert_allclose(res, eps * (truth - c), atol=1e-9)
    # a constant offset (the mean of a calibration error's shift) is absorbed, its scatter is not
    shift = rng.normal(scale=0.1, size=truth.shape)
    res = cf.registered_residuals(truth, truth + [0.3, -0.2, 0.5] + shift)
    assert np.sqrt(np.mean(np.sum(res ** 2, 1))) <= np.sqrt(np.mean(np.sum(shift ** 2, 1)))
    assert np.abs(res.mean(0)).max() < 1e-9


def test_elfring_trueness_of_units_is_their_registered_calibration_error():
    c = camera_preset("spectra")
    rig = c.rig
    T = rig.T_cam1_rig
    st_rig = c.volume.stations(400.0, margin_mm=cf.RADIUS_MM)
    st = st_rig @ T.R.T + T.t
    uv1 = [rig.camera1.project(p[None]) for p in st]
    uv2 = [rig.camera2.project((p @ rig.R.T + rig.T)[None]) for p in st]
    det = cf.Detections(st, c.volume.regions(st_rig), uv1, uv2, 0, [])
    errs = cf.unit_errors(c, 0.02, range(16))
    f = cf.unit_figures("spectra", det, errs, det)
    # each unit's calibration error alone, registered by hand over its stations
    from tracksynth.triangulate.calibration_error import perturb_rig
    from tracksynth.triangulate.triangulation import StereoGeometry

    lengths, raw = [], []
    for e in errs:
        m = StereoGeometry.from_rig(perturb_rig(rig, e)).triangulate(np.concatenate(uv1), np.concatenate(uv2)).points_mm
        raw.append(np.linalg.norm(m - st, axis=1))
        lengths.append(np.linalg.norm(cf.registered_residuals(st, m), axis=1))
    lengths, raw = np.concatenate(lengths), np.concatenate(raw)
    assert f["registered_trueness_mm"] == pytest.approx(lengths.mean(), rel=1e-12)
    assert f["registered_trueness_sd_mm"] == pytest.approx(lengths.std(ddof=1), rel=1e-12)
    assert f["unregistered_trueness_mean_mm"] == pytest.approx(raw.mean(), rel=1e-12)
    # the registration minimises the sum of squares: it can only lower the RMS
    assert f["registered_trueness_rms_mm"] <= f["trueness_mm"]
    # one frame a station, noise-free: the samples are the stations' expected measurements, so the
    # single-marker protocol registered per unit is Elfring's RMS
    assert f["registered_rms_mm"] == pytest.approx(f["registered_trueness_rms_mm"], rel=1e-12)


def test_the_jitter_is_pooled_over_poses():
    rng = np.random.default_rng(3)
    poses = [rng.normal(size=(200, 3)) * s + rng.normal(size=3) * 100 for s in (0.02, 0.04)]
    # the RMS of the poses' scatters (each about its own mean), not the scatter of all together
    want = np.sqrt(np.mean([cf._scatter(p) ** 2 for p in poses]))
    assert cf.pooled_jitter(poses) == pytest.approx(want, rel=1e-12)
    # unbiased 3-D scatter of N(0, s^2 I): sqrt(3) s, to 1 / sqrt(2 x 600 dof) ~ 3 % (x3 margin)
    assert cf.pooled_jitter(poses) == pytest.approx(np.sqrt(3 * (0.02 ** 2 + 0.04 ** 2) / 2), rel=0.09)


def test_the_misfit_is_the_rms_of_log_ratios_zero_inside_a_range():
    c = camera_preset("spectra")  # rms 0.25, p95 0.50, (registered trueness 0.17,) jitter 0.08-0.10
    # Elfring's trueness is held out of the misfit (it tests the calibration error's shape), and
    # no single-marker trueness_mm is published for the Spectra: neither is in it
    m, r = cf.misfit(c, {"rms_mm": 0.25, "p95_mm": 0.5 * np.e, "registered_trueness_mm": 0.01, "jitter_mm": 0.09,
                         "trueness_mm": 1.0})
    assert r == pytest.approx({"rms_mm": 0.0, "p95_mm": 1.0, "jitter_mm": 0.0})
    assert m == pytest.approx(np.sqrt(1 / 3))
    _, r = cf.misfit(c, {"rms_mm": 0.25, "p95_mm": 0.5, "registered_trueness_mm": 0.17, "jitter_mm": 0.05})
    assert r["jitter_mm"] == pytest.approx(np.log(0.05 / 0.08))


def test_the_search_spec_has_the_two_axes_and_the_fit_objective():
    spec = cf.search_spec("vicra", 8, fit_signal=True)
    assert [a.field for a in spec.axes] == [cf.SIGNAL_AXIS, cf.CALIBRATION_AXIS]
    c = camera_preset("vicra")
    assert [v * c.exposure_s for v in spec.axes[0].values] == pytest.approx(list(cf.SIGNAL_GRID_E))
    lo, hi = spec.axes[1].range
    assert cf.sigma_px_of_f(c, lo) == pytest.approx(cf.CALIBRATION_RANGE_PX[0])
    assert cf.sigma_px_of_f(c, hi) == pytest.approx(cf.CALIBRATION_RANGE_PX[1])
    assert spec.search["objective"] == "misfit" and spec.search["trials"] == 8
    one = cf.search_spec("fusiontrack500", 8, fit_signal=False)
    assert one.axes[0].values == (camera_preset("fusiontrack500").sensor.marker_flux_e_per_s,)


@pytest.mark.parametrize("tilt", [(0.0, 0.0), (20.0, 0.0), (0.0, -20.0)])
def test_tip_on_point_motion_holds_the_tip_on_the_point_facing_the_cameras(tilt):
    # the pose the jitter and the probe hold: tool 1's tip on the point (in the rig's frame the
    # point is T_cam1_rig applied to it), its axis (tool z) turned to face camera 1 (along -z)
    # and then tilted by the stated angle; exact up to float64 rounding of a ~1 m pose (1e-9 mm)
    import tracksynth as ts
    from tracksynth.scene import BUILTIN_TOOLS

    c = camera_preset("vicra")
    T = c.rig.T_cam1_rig
    p = np.array([40.0, -25.0, 1300.0])
    s = ts.load_scenario({"name": "tip", "camera": "vicra", "frames": 1,
                          "tools": [{"builtin": "tool1", "motion": cf.tip_on_point_motion(c.rig, p, tilt)}]})
    from tracksynth.scene.motion import poses_of

    (R, t), = poses_of([s.tools[0].motion], np.array([0.0]))
    tip = R[0] @ BUILTIN_TOOLS["tool1"].tip + t[0]
    assert np.allclose(tip, T.R @ p + T.t, atol=1e-9)
    axis_cam1 = T.R.T @ (R[0] @ np.array([0.0, 0.0, 1.0]))
    # (the angle from -z by atan2, which float64 resolves to ~1e-16 rad where arccos near 1 cannot)
    angle = np.degrees(np.arctan2(np.hypot(axis_cam1[0], axis_cam1[1]), -axis_cam1[2]))
    assert angle == pytest.approx(np.hypot(*tilt), abs=1e-9)
