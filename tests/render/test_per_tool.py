"""The per-tool work of a frame done for all tools at once (issue 19's +1 ms a tool): the tools'
poses in the camera frame and their markers' centres, batched over the tools, are the arrays the
tool-by-tool computation gives, to the bit, for every kind of motion and for tools of different
marker counts (which keep the tool-by-tool path)."""

from dataclasses import replace

import numpy as np
import pytest

from tracksynth.render.frames import _markers_cam, _poses_cam, _POSES_SEEN
from tracksynth.scene import default_scenario
from tracksynth.scene.motion import Keyframes, Linear, Oscillate, Pivot, Static, poses_of
from tracksynth.scene.pose import Pose, apply
from tracksynth.scene.tools import MarkerTool

MOTIONS = [
    Linear(Pose((3.0, 0.2, 0.1), (250.0, 0.0, 1500.0)), (600.0, -20.0, 90.0), (-0.03, 0.6, 0.2)),
    Linear(Pose((0.1, 2.0, 0.0), (-100.0, 30.0, 1300.0)), (10.0, 0.0, 0.0), (0.0, 0.0, 2.0)),
    Static(Pose((1.0, 2.0, 0.5), (0.0, 0.0, 1200.0))),
    Oscillate(Pose((3.0, 0.0, 0.0), (250.0, 0.0, 1500.0)), (100.0, 30.0, 0.0), 1.3, 0.2),
    Pivot(),
    Keyframes((0.0, 0.4, 1.0), ((0, 0, 1000), (50, 10, 1100), (-20, 5, 900)), ((3, 0, 0), (2.9, 0.3, 0.1), (3.1, -0.2, 0.4))),
]


def _scenario(five_markers: bool = False):
    d = default_scenario()
    tools = []
    for j, m in enumerate(MOTIONS):
        tool = replace(d.tools[0].tool, name=f"t{j}")
        if five_markers and j == 2:
            tool = MarkerTool("t2", tuple(tool.markers_mm) + ((0.0, 0.0, 10.0),), radius_mm=tool.radius_mm)
        tools.append(replace(d.tools[0], tool=tool, motion=m))
    return d.replace(tools=tuple(tools))


@pytest.mark.parametrize("five_markers", [False, True])
@pytest.mark.parametrize("shape", [(30,), (17,), (1,), (3, 17)])
def test_all_tools_at_once_are_each_tools_own(five_markers, shape):
    sc = _scenario(five_markers)
    t = np.random.default_rng(len(shape)).uniform(0.0, 0.01, shape)
    for camera in (0, 1):
        _POSES_SEEN.clear()
        poses = _poses_cam(sc, camera, t)
        T = sc.rig.T_cam_cam1(camera)
        own = [(T.R @ R, p @ T.R.T + T.t) for R, p in poses_of([ti.motion for ti in sc.tools], t)]
        for (R, p), (R0, p0) in zip(poses, own):
            assert R.tobytes() == R0.tobytes() and p.tobytes() == p0.tobytes()
        x = _markers_cam(sc, poses)
        x0 = np.concatenate([apply(R, p, ti.tool.markers) for (R, p), ti in zip(own, sc.tools)], axis=-2)
        assert x.shape == x0.shape and x.tobytes() == x0.tobytes()
    _POSES_SEEN.clear()


@pytest.mark.parametrize("five_markers", [False, True])
@pytest.mark.parametrize("bodies", [False, True])
def test_the_truths_rows_for_all_tools_at_once_are_each_tools_own(five_markers, bodies):
    """``ground_truth``'s marker rows from one product for all tools are the rows tool by tool:
    the marker in camera 1 (``markers @ R.T + p``), then in this camera, projected, and hidden
    where its own tool's body is in front of it (``_occluded``), with bodies on two tools."""
    from tracksynth.render.frames import _occluded, ground_truth
    from tracksynth.scene import ToolBody

    sc = _scenario(five_markers)
    if bodies:  # a plate over two of the markers of tools 0 and 3
        plate = ToolBody("box", (40.0, 120.0, 4.0), Pose(t_mm=(25.0, 0.0, 20.0)))
        sc = sc.replace(tools=tuple(replace(ti, tool=replace(ti.tool, body=plate)) if j in (0, 3) else ti
                                    for j, ti in enumerate(sc.tools)))
    for camera in (0, 1):
        _POSES_SEEN.clear()
        rows, _ = ground_truth(sc, camera, 0.0123)
        cam, T = sc.rig.cameras()[camera], sc.rig.T_cam_cam1(camera)
        want = []
        for ti, (R, p) in zip(sc.tools, poses_of([ti.motion for ti in sc.tools], np.array([0.0123]))):
            x1 = ti.tool.markers @ R[0].T + p[0]
            xc = x1 @ T.R.T + T.t
            uv = cam.project(xc)
            vis = (xc[:, 2] > 0) & np.all(np.isfinite(uv), axis=1) & cam.in_image(np.nan_to_num(uv, nan=-1e9))
            if ti.tool.body is not None and vis.any():
                vis = vis & ~_occluded(ti.tool.body.trimesh(), R[0], p[0], T, xc, ti.tool.radius_mm)
            want += [(ti.tool.name, k, *x1[k].tolist(), ti.tool.radius_mm, *uv[k].tolist(), int(vis[k]), 0.0123)
                     for k in range(len(x1))]
        assert rows == want
    _POSES_SEEN.clear()
