"""Radiance profile, PSF, clock drift and trigger jitter."""

import numpy as np
import pytest

from tracksynth.render.frames import frame_timing
from tracksynth.render.renderer import Renderer, Spheres
from tracksynth.scene import (Camera, ExposureTiming, Pose, Scenario, Sensor, Static, StereoRig,
                              StereoTiming, ToolInstance, builtin_tool)

CAM = Camera(320, 256, 600.0, 600.0, 159.5, 127.5)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


@pytest.mark.gl
def test_cosine_profile_darkens_the_rim_as_lambert_says(renderer):
    """A sphere far away is seen almost orthographically: with radiance cos(theta) the disc's
    mean radiance is 2/3 of the flat one (the mean of sqrt(1 - rho^2) over the unit disc), with
    its peak in the middle. Perspective changes this by (r/D)^2 = 1e-4; the cap's 8 rings of
    linear interpolation by about 0.5%."""
    C = np.array([[[0.3, -0.2, 500.0]]])
    flat, _ = renderer.coverage(CAM, Spheres(C, np.array([5.0]), np.ones(1)), supersampling=8)
    cos1, _ = renderer.coverage(CAM, Spheres(C, np.array([5.0]), np.ones(1)), supersampling=8, profile_exponent=1.0)
    assert cos1.sum() / flat.sum() == pytest.approx(2.0 / 3.0, rel=0.01)
    v, u = np.unravel_index(np.argmax(cos1), cos1.shape)
    assert abs(u - 159.5 - 0.3 / 500 * 600) <= 1 and abs(v - 127.5 + 0.2 / 500 * 600) <= 1


def test_psf_keeps_the_light_and_the_centre_and_adds_its_variance():
    s = Sensor(psf_sigma_px=1.2)
    cov = np.zeros((64, 64), np.float32)
    cov[30:33, 20:24] = 1.0
    e0 = Sensor().electrons(cov, 1e-3).astype(float)
    e1 = s.electrons(cov, 1e-3).astype(float)
    y, x = np.mgrid[:64, :64]
    m = lambda e, a: (e * a).sum() / e.sum()
    assert e1.sum() == pytest.approx(e0.sum(), rel=1e-4)
    assert m(e1, x) == pytest.approx(m(e0, x), abs=1e-3) and m(e1, y) == pytest.approx(m(e0, y), abs=1e-3)
    var = lambda e, a: m(e, (a - m(e, a)) ** 2)
    # Gaussian blur adds sigma^2 to the variance (OpenCV's kernel is truncated and sampled: 1%)
    assert var(e1, x) - var(e0, x) == pytest.approx(1.2 ** 2, rel=0.01)


def _timing_scenario(cam2: ExposureTiming, frames=500, seed=0):
    return Scenario(name="t", frames=frames, frame_rate_hz=100.0, seed=seed,
                    rig=StereoRig.toed_in(CAM, 300.0, None),
                    timing=StereoTiming(ExposureTiming(0.0, 1e-3), cam2),
                    tools=(ToolInstance(builtin_tool("tool1"), Static(Pose((np.pi, 0, 0), (0, 0, 800.0)))),))


def test_clock_drift_and_trigger_offset():
    s = _timing_scenario(ExposureTiming(2e-3, 1e-3, exposure_delay_s=1e-4, drift_ppm=50.0))
    for f in (0, 10, 499):
        t1, t2 = frame_timing(s, f, 0), frame_timing(s, f, 1)
        assert t1.t_trigger_s == pytest.approx(f / 100.0, abs=1e-15)
        assert t2.t_trigger_s == pytest.approx(f / 100.0 * (1 + 50e-6) + 2e-3, abs=1e-15)
        assert t2.t_exposure_start_s == pytest.approx(t2.t_trigger_s + 1e-4, abs=1e-15)
        assert t2.t_capture_s == pytest.approx(t2.t_exposure_start_s + 5e-4, abs=1e-15)


def test_trigger_jitter_has_its_standard_deviation_and_follows_the_seed():
    """500 frames: the sample standard deviation of the jitter is within 5 standard errors
    (sigma / sqrt(2 n)) of jitter_s; camera 1 is untouched; the same seed gives the same draws."""
    sigma = 20e-6
    s = _timing_scenario(ExposureTiming(0.0, 1e-3, jitter_s=sigma))
    j = np.array([frame_timing(s, f, 1).t_trigger_s - f / 100.0 for f in range(500)])
    assert abs(j.std(ddof=1) - sigma) < 5 * sigma / np.sqrt(2 * 500)
    assert abs(j.mean()) < 5 * sigma / np.sqrt(500)
    assert all(frame_timing(s, f, 0).t_trigger_s == f / 100.0 for f in range(5))
    again = [frame_timing(s, f, 1).t_trigger_s for f in range(5)]
    other = [frame_timing(s.replace(seed=1), f, 1).t_trigger_s for f in range(5)]
    assert again == [frame_timing(s, f, 1).t_trigger_s for f in range(5)] and again != other
