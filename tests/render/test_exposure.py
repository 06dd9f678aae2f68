"""Each camera integrates the scene over its own exposure window."""

import numpy as np
import pytest

from tracksynth.render import geometry
from tracksynth.render.frames import render_camera_frame
from tracksynth.render.renderer import Renderer
from tracksynth.scene import (Camera, ExposureTiming, Linear, Pose, RenderSettings, Scenario, Sensor, Static,
                              StereoRig, StereoTiming, ToolInstance, builtin_tool)
from tracksynth.scene.tolerances import TOL

pytestmark = pytest.mark.gl

CAM = Camera(640, 512, 620.0, 620.0, 319.5, 255.5)
RIG = StereoRig.toed_in(CAM, 500.0, 1500.0)
#: 16 bit and a deep well so that digitisation adds almost nothing to the moments measured
LINEAR_SENSOR = Sensor(bit_depth=16, full_well_e=1e7, gain_dn_per_e=0.006, dark_level_dn=0.0, read_noise_e=0.0,
                       marker_flux_e_per_s=1e9)  # a fully covered pixel: 6e6 e-, 36000 DN, no clipping


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def _scenario(motion, offset_s=0.0, exposure_s=4e-3, **kw):
    return Scenario(name="t", frames=3, frame_rate_hz=50.0, rig=RIG, noise=kw.pop("noise", False),
                    timing=StereoTiming(ExposureTiming(0.0, exposure_s), ExposureTiming(offset_s, exposure_s)),
                    sensor=kw.pop("sensor", Sensor()), tools=(ToolInstance(builtin_tool("tool1"), motion),), **kw)


def _moving(t0=0.0):
    base = Linear(Pose((np.pi, 0.0, 0.0), (250.0, 0.0, 1500.0)), (400.0, -150.0, 100.0), (0.3, 0.8, 0.2))
    if t0 == 0.0:
        return base
    R, p = base.poses(np.array([t0]))
    return Linear(Pose.from_rt(R[0], p[0]), base.velocity_mm_s, base.angular_velocity_rad_s)


@pytest.mark.parametrize("noise", [False, True])
def test_trigger_offset_is_the_same_motion_shifted_in_time(renderer, noise):
    dt = 3e-3
    late = _scenario(_moving(), offset_s=dt, noise=noise, seed=5)
    shifted = _scenario(_moving(t0=dt), offset_s=0.0, noise=noise, seed=5)
    for frame in range(3):
        a = render_camera_frame(renderer, late, frame, 1)
        b = render_camera_frame(renderer, shifted, frame, 1)
        diff = np.abs(a.image.astype(int) - b.image.astype(int))
        # equal to rounding: the two scenarios differ only by floating-point in the times
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 5
        np.testing.assert_allclose(np.array(a.markers)[:, 2:5].astype(float), np.array(b.markers)[:, 2:5].astype(float),
                                   atol=1e-9)
    # and the offset is really there: camera 2's picture moved
    a0 = render_camera_frame(renderer, _scenario(_moving()), 0, 1).image
    assert np.abs(a0.astype(int) - render_camera_frame(renderer, late, 0, 1).image.astype(int)).max() > 20


def test_a_static_tool_looks_the_same_whatever_the_offset(renderer):
    static = Static(Pose((np.pi, 0.0, 0.0), (250.0, 0.0, 1500.0)))
    a = render_camera_frame(renderer, _scenario(static, offset_s=0.0), 1, 1)
    b = render_camera_frame(renderer, _scenario(static, offset_s=7e-3), 1, 1)
    assert np.array_equal(a.image, b.image)


def test_zero_offset_gives_both_cameras_the_same_instant(renderer):
    s = _scenario(_moving(), offset_s=0.0)
    for frame in range(3):
        c1, c2 = (render_camera_frame(renderer, s, frame, k) for k in (0, 1))
        assert c1.timing == c2.timing
        assert c1.poses == c2.poses
        np.testing.assert_array_equal(np.array(c1.markers)[:, 2:5], np.array(c2.markers)[:, 2:5])
    c2_late = render_camera_frame(renderer, _scenario(_moving(), offset_s=2e-3), 0, 1)
    assert c2_late.timing.t_capture_s == pytest.approx(c1.timing.t_capture_s - 2 * 1 / 50 + 2e-3)


def test_motion_blur_is_the_integral_over_the_exposure(renderer):
    """A marker on the optical axis crossing the view at constant depth: its blurred blob has the
    second moment along the motion of a disc swept over the path, (the silhouette's own moment)
    + L^2/12 + 1/12 (the pixel box, Sheppard), and its centroid is the silhouette centre at
    mid-exposure."""
    exposure = 6e-3
    z = 1200.0
    speed = 1200.0  # mm/s: L = 7.2 mm = 3.7 px at f = 620 px and 1.2 m
    one = builtin_tool("tool1").__class__("dot", ((0.0, 0.0, 0.0), (300.0, 0.0, 0.0), (0.0, 300.0, 0.0)))
    # the second and third markers fall outside this small image; only the first is measured
    t_mid = exposure / 2
    start = np.array([-speed * t_mid, 0.0, z])
    s = Scenario(name="blur", frames=1, frame_rate_hz=50.0, rig=StereoRig.toed_in(CAM, 500.0, None), noise=False,
                 sensor=LINEAR_SENSOR, render=RenderSettings(supersampling=8),
                 timing=StereoTiming(ExposureTiming(0.0, exposure), ExposureTiming(0.0, exposure)),
                 tools=(ToolInstance(one, Linear(Pose(t_mm=tuple(start)), (speed, 0.0, 0.0))),))
    cf = render_camera_frame(renderer, s, 0, 0)
    img = cf.image.astype(float)
    win = img[200:312, 260:380]
    ys, xs = np.nonzero(win)
    w = win[ys, xs]
    xs, ys = xs + 260, ys + 200
    cx, cy = (w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()
    var_x = (w * (xs - cx) ** 2).sum() / w.sum()
    poly = geometry.silhouette_polygon(CAM, np.array([0.0, 0.0, z]), one.radius_mm)
    centre, area = geometry.polygon_centroid(poly)
    disc_var = _polygon_second_moment_x(poly, centre[0])
    L_px = CAM.fx_px * speed * exposure / z
    expect = disc_var + L_px ** 2 / 12 + 1 / 12
    assert cf.n_instants >= L_px / s.render.max_step_px
    assert var_x == pytest.approx(expect, rel=TOL.blur_moment_rel)
    np.testing.assert_allclose([cx, cy], centre, atol=TOL.blur_centroid_px)
    # without the sweep term the moment would be far off: the test can tell blur from none
    assert abs(var_x - (disc_var + 1 / 12)) > 10 * TOL.blur_moment_rel * expect


def _polygon_second_moment_x(poly, cx):
    """Area second moment about x = cx, divided by the area, of a polygon (Green's theorem)."""
    x, y = poly[:, 0] - cx, poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    ixx = ((x * x + x * xn + xn * xn) * cross).sum() / 12
    return ixx / area
