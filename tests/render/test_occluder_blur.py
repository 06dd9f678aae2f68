"""A dark solid moving across a still marker during the exposure: the analytic path's instants
come from the solid's own image path where it comes near a marker's (``frames.choose_instants``,
``_crossing_solid_path_px``), not only the markers', so its sweep is integrated in time to the
stated bound. Before, a still marker
meant one instant, and an occluder crossing it was drawn frozen at mid-exposure."""

import math

import numpy as np
import pytest

from tracksynth.render.frames import (COVERAGE_SLOPE_VARIATION, OCCLUDING_SLOPE_FACTOR, TIME_BUDGET,
                                      analytic_instants, choose_instants, frame_timing, render_camera_frame)
from tracksynth.render.renderer import SHADER_ERROR_PER_RADIUS, Renderer
from tracksynth.render.occlusion import OCCLUSION_CELLS
from tracksynth.scene import (ExposureTiming, Linear, Pose, RenderSettings, Scenario, Sensor, Static,
                              StereoTiming, ToolInstance, builtin_tool)
from tracksynth.scene.occluders import Occluder

TOOL = builtin_tool("tool1")
POSE = Pose((np.pi, 0.0, 0.0), (0.0, 0.0, 950.0))  # markers towards the cameras, 3.8 px radius
X = TOOL.markers @ POSE.R.T + POSE.t
RAY = X[0] * 500.0 / X[0][2]  # on camera 1's line of sight to marker 0, 500 mm from it
TIMING = StereoTiming(ExposureTiming(0.0, 5e-3), ExposureTiming(0.0, 5e-3))
SPEED_MM_S = 800.0  # 4 mm in the 5 ms exposure: about 5 px at 500 mm (f = 620 px)
REF_INSTANTS = 1024  # the scenario's largest time_samples
SENSOR = Sensor(bit_depth=16, gain_dn_per_e=4.0)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def _scenario(occluder_motion, time_samples=0):
    # a thin plate whose edge (x = -8 mm of its centre) passes through marker 0's line of sight at
    # mid-exposure, sweeping along +x; noise off, 16 bit at 4 DN an electron: a head-on pixel's
    # 16 000 e- (3.2e6 e-/s for 5 ms, under the 20 000 e- well) read as 64 000 DN, so half a DN of
    # rounding is 8e-6 of the peak, far inside the 1e-3 the test is about
    occ = Occluder("box", (16.0, 16.0, 0.2), motion=occluder_motion)
    return Scenario(frames=1, noise=False, timing=TIMING, tools=(ToolInstance(TOOL, Static(POSE)),),
                    occluders=(occ,), sensor=SENSOR,
                    render=RenderSettings(time_samples=time_samples))


def _sweeping():
    s = _scenario(Static(Pose()))
    tm = frame_timing(s, 0, 0)
    t_mid = tm.t_exposure_start_s + 0.5 * tm.exposure_s
    start = RAY + np.array([8.0, 0.0, 0.0]) - np.array([SPEED_MM_S, 0.0, 0.0]) * t_mid
    return Linear(Pose(t_mm=tuple(start)), velocity_mm_s=(SPEED_MM_S, 0.0, 0.0))


def test_still_markers_and_still_solids_need_one_instant():
    s = _scenario(Static(Pose(t_mm=tuple(RAY + [8.0, 0.0, 0.0]))))
    assert choose_instants(s, 0, frame_timing(s, 0, 0)) == 1
    bare = Scenario(frames=1, noise=False, timing=TIMING, tools=(ToolInstance(TOOL, Static(POSE)),))
    assert choose_instants(bare, 0, frame_timing(bare, 0, 0)) == 1


def test_a_solid_moving_far_from_every_marker_leaves_one_instant():
    # the plate 400 mm to the side of the still tool, close to the camera and fast: its image
    # never comes near a marker's, so it asks for nothing (it is not near any marker's pixels)
    far = Linear(Pose(t_mm=(400.0, 0.0, 60.0)), velocity_mm_s=(0.0, 100.0, 0.0))
    s = _scenario(far)
    assert choose_instants(s, 0, frame_timing(s, 0, 0)) == 1


def test_an_occluder_sweeping_still_strays_alone_sets_the_instants():
    # no tool: strays (bright still spots) under the sweeping plate are integrated as markers are
    from tracksynth.scene import Stray

    s = _scenario(_sweeping())
    s = s.replace(tools=(), strays=(Stray(tuple(X[0]), TOOL.radius_mm),))
    assert choose_instants(s, 0, frame_timing(s, 0, 0)) > 50


def test_an_occluder_sweeping_a_still_marker_sets_the_instants_from_its_own_path():
    s = _scenario(_sweeping())
    cam = s.rig.cameras()[0]
    # the plate's image path, independently: its centre projected at the exposure's ends (a
    # translation: every vertex at the same depth moves by the same image path, within the
    # perspective of the plate's 16 mm across and 0.2 mm thick at 500 mm, under 2 %)
    tm = frame_timing(s, 0, 0)
    centre = lambda t: np.array(s.occluders[0].motion.pose.t_mm) + np.array([SPEED_MM_S, 0.0, 0.0]) * t
    ends = cam.project(np.array([centre(tm.t_exposure_start_s), centre(tm.t_exposure_start_s + tm.exposure_s)]))
    path = float(np.linalg.norm(ends[1] - ends[0]))
    n = choose_instants(s, 0, tm)
    V = OCCLUDING_SLOPE_FACTOR * COVERAGE_SLOPE_VARIATION
    radius_px = cam.fx_px * TOOL.radius_mm / 950.0
    lo = analytic_instants(0.98 * path, radius_px, slope_variation=V, peak_path_px=0.0)
    hi = analytic_instants(1.02 * path, radius_px, slope_variation=V, peak_path_px=0.0)
    assert path > 4.0 and lo <= n <= hi and n > 1


@pytest.mark.gl
def test_an_occluder_sweeping_a_still_marker_matches_a_dense_time_reference(renderer):
    """The frame at the chosen instants against the same frame at 1024 instants (the same exact
    spatial path, whose time error is then L V / (8 x 1024^2), under 1e-5 of the peak): within
    the time budget plus the spatial bounds of the marker's pixels, every pixel; and one instant
    (what a still marker got before) misses it by far."""
    motion = _sweeping()
    chosen = render_camera_frame(renderer, _scenario(motion), 0, 0)
    ref = render_camera_frame(renderer, _scenario(motion, REF_INSTANTS), 0, 0)
    frozen = render_camera_frame(renderer, _scenario(motion, 1), 0, 0)
    dark = SENSOR.dark_level_dn
    a, r, f = (x.image.astype(float) - dark for x in (chosen, ref, frozen))
    peak = r.max()
    radius_px = 620.0 * TOOL.radius_mm / 950.0
    # time budget; the shader's float32 bound (per radius) and the occlusion cells' (a few cells
    # of 1 / 16^2 a crossing) over the budget's other half; half a DN of each image's rounding
    # (the occlusion cells: a straight edge meets a rim at most twice in a pixel, and each
    # crossing point's cells partly inside both are at most a 2 x 2 block, each 1 / N^2)
    spatial = SHADER_ERROR_PER_RADIUS * (radius_px + 1.0) + 2 * 4.0 / OCCLUSION_CELLS ** 2
    tol = (TIME_BUDGET + spatial) * peak + 1.0
    err = np.abs(a - r).max()
    assert chosen.n_instants > 1 and err <= tol, (chosen.n_instants, err / peak)
    assert np.abs(f - r).max() > 10.0 * TIME_BUDGET * peak  # the frozen plate: the test can tell
    assert math.isfinite(err)
