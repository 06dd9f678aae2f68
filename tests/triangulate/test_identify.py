import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tracksynth.scene import BUILTIN_TOOLS, MarkerTool
from tracksynth.triangulate.identify import (
    IdentifyError, ToolCatalog, ToolDefinitionWarning, ToolStatus, identify_tools, tool_symmetries)

#: An asymmetric, non-flat tool: all six distances differ by > 5 mm, one marker 30 mm off the plane.
ASYM = MarkerTool("asym", ((0.0, 0.0, 0.0), (80.0, 0.0, 0.0), (25.0, 60.0, 0.0), (50.0, 20.0, 30.0)))


def _catalog(tools, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToolDefinitionWarning)
        return ToolCatalog(tuple(tools), **kw)


def _place(tools, rotations, rng):
    """Tools side by side, 300 mm apart, at 1.5 m: points, true indices, true poses."""
    pts, truth, poses = [], {}, {}
    for k, (tool, rot) in enumerate(zip(tools, rotations)):
        t = np.array([-450.0 + 300.0 * k, rng.uniform(-100, 100), 1500.0])
        R = rot.as_matrix()
        truth[tool.name] = np.arange(len(tool.markers)) + sum(len(p) for p in pts)
        pts.append(tool.markers @ R.T + t)
        poses[tool.name] = (R, t)
    return np.vstack(pts), truth, poses


def _is_symmetry_of_truth(index, true_index, perms):
    allowed = [np.asarray(true_index)] + [np.asarray(true_index)[list(p)] for p in perms]
    return any(np.array_equal(index, a) for a in allowed)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_stray=st.integers(0, 6))
def test_all_builtins_identified_among_strays_at_any_rotation(seed, n_stray):
    rng = np.random.default_rng(seed)
    tools = [BUILTIN_TOOLS[n] for n in ("tool1", "tool2", "crf32", "crf64")] + [ASYM]
    rots = Rotation.random(len(tools), random_state=rng)
    P, truth, poses = _place(tools, rots, rng)
    # Triangulation noise of 0.15 mm per axis: inter-marker distances move by < 5 sigma * 0.3
    # = 0.75 mm, inside the 1 mm tolerance.
    P = P + rng.normal(0.0, 0.15, P.shape)
    # Strays at least 150 mm behind the tools, where they cannot complete a marker set.
    stray = np.c_[rng.uniform(-600, 600, (n_stray, 2)), rng.uniform(1800, 2400, n_stray)]
    order = rng.permutation(len(P) + n_stray)
    allp = np.vstack([P, stray])[order]
    where = np.argsort(order)       # new position of each original point
    cat = _catalog(tools, tolerance_mm=1.0)
    # Previous pose: the true one turned by 2 degrees; continuity then fixes symmetric tools.
    prev = {n: ((Rotation.from_rotvec(rng.normal(0, 1, 3) * 0.02) * Rotation.from_matrix(R)).as_matrix(), t + 1.0)
            for n, (R, t) in poses.items()}
    got = identify_tools(allp, cat)
    got_prev = identify_tools(allp, cat, previous=prev)
    for tool in tools:
        m, mp = got[tool.name], got_prev[tool.name]
        true_idx = where[truth[tool.name]]
        assert m.n_markers == len(tool.markers) and not (m.status & ToolStatus.PARTIAL)
        assert _is_symmetry_of_truth(m.index, true_idx, cat.symmetries[tool.name])
        np.testing.assert_array_equal(mp.index, true_idx)
        symmetric = bool(cat.symmetries[tool.name])
        assert bool(m.status & ToolStatus.AMBIGUOUS) == symmetric
        assert bool(mp.status & ToolStatus.SYMMETRIC) == symmetric
        assert not (mp.status & ToolStatus.AMBIGUOUS)
        assert m.n_equivalent == len(cat.symmetries[tool.name]) + 1


def test_symmetries_of_the_builtins():
    assert len(tool_symmetries(BUILTIN_TOOLS["tool1"])) == 3   # rectangle: 2 in-plane x 2 flips - 1
    assert len(tool_symmetries(BUILTIN_TOOLS["tool2"])) == 7   # square: dihedral group of order 8
    assert tool_symmetries(ASYM) == ()
    with pytest.warns(ToolDefinitionWarning, match="'tool1' is symmetric"):
        cat = ToolCatalog((BUILTIN_TOOLS["tool1"], ASYM))
    assert cat.symmetries["asym"] == () and cat.twins == ()


def test_twins_are_warned_about_and_mirror_twins_told_apart_by_handedness():
    mirror = MarkerTool("mirror", tuple((-x, y, z) for x, y, z in ASYM.markers_mm))
    same = MarkerTool("same", ASYM.markers_mm)
    with pytest.warns(ToolDefinitionWarning, match="same inter-marker distances"):
        cat = ToolCatalog((ASYM, mirror, same))
    assert set(cat.twins) == {("asym", "mirror", "mirror"), ("asym", "same", "identical"),
                              ("mirror", "same", "mirror")}
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    P = np.vstack([ASYM.markers @ R.T + [0, 0, 1500], mirror.markers @ R.T + [300, 0, 1500]])
    got = identify_tools(P, _catalog([ASYM, mirror]))
    np.testing.assert_array_equal(got["asym"].index, [0, 1, 2, 3])
    np.testing.assert_array_equal(got["mirror"].index, [4, 5, 6, 7])
    assert got["asym"].status == ToolStatus.OK and got["mirror"].status == ToolStatus.OK
    # Identical twins: one wins the points, flagged, the other is not found.
    got = identify_tools(P[:4], _catalog([ASYM, same]))
    assert got["asym"].status & ToolStatus.AMBIGUOUS and got["same"].status == ToolStatus.NOT_FOUND


def test_missing_markers_down_to_three():
    tool = BUILTIN_TOOLS["crf64"]
    cat = _catalog([ASYM, tool])
    P = np.vstack([ASYM.markers + [0, 0, 1500], tool.markers + [300, 0, 1500]])
    got = identify_tools(np.delete(P, [1, 6], axis=0), cat)
    np.testing.assert_array_equal(got["asym"].index, [0, -1, 1, 2])
    assert got["asym"].status == ToolStatus.PARTIAL and got["asym"].n_markers == 3
    m = got["crf64"]
    assert m.n_markers == 3 and m.status & ToolStatus.PARTIAL and m.status & ToolStatus.AMBIGUOUS
    got = identify_tools(np.delete(P, [0, 1], axis=0), cat)
    assert got["asym"].status == ToolStatus.NOT_FOUND and np.all(got["asym"].index == -1)


def test_a_phantom_near_a_tool_is_not_taken():
    # A phantom 20 mm from a marker: no distance of the tool fits it within 1 mm.
    P = np.vstack([ASYM.markers + [0, 0, 1500], [[20.0, 0.0, 1500.0]]])
    got = identify_tools(P[::-1], _catalog([ASYM]))
    np.testing.assert_array_equal(got["asym"].index, [4, 3, 2, 1])
    assert got["asym"].status == ToolStatus.OK


def test_points_sharing_a_detection_are_never_used_together():
    # Points 0..3 are the tool; point 4 is a ghost 0.2 mm from marker 2, triangulated from
    # marker 2's camera-1 detection paired with another camera-2 detection.
    P = np.vstack([ASYM.markers + [0, 0, 1500], ASYM.markers[2] + [0, 0, 1500.2]])
    src = np.array([[0, 0], [1, 1], [2, 2], [3, 3], [2, 4]])
    got = identify_tools(P, _catalog([ASYM]), sources=src)["asym"]
    assert got.n_markers == 4 and set(got.index) in ({0, 1, 2, 3}, {0, 1, 4, 3})
    # Either gives the same pose within the tolerance: that is no ambiguity.
    assert got.status == ToolStatus.OK


def test_an_equally_good_point_set_elsewhere_is_ambiguous():
    # Two copies of one tool 300 mm apart: either is the tool, the pose is a guess.
    P = np.vstack([ASYM.markers + [0, 0, 1500], ASYM.markers + [300, 0, 1500]])
    got = identify_tools(P, _catalog([ASYM]))["asym"]
    assert got.n_markers == 4 and got.status == ToolStatus.AMBIGUOUS


def test_a_tool_does_not_take_another_tools_points():
    # crf64 and tool2 both square; tool2's side is 70.7 mm, crf64's 64 mm: no sharing.
    cat = _catalog([BUILTIN_TOOLS["tool2"], BUILTIN_TOOLS["crf64"]])
    P = np.vstack([BUILTIN_TOOLS["crf64"].markers + [0, 0, 1500]])
    got = identify_tools(P, cat)
    assert got["tool2"].status == ToolStatus.NOT_FOUND and got["crf64"].n_markers == 4


def test_nan_points_are_ignored_and_bad_parameters_named():
    P = np.vstack([ASYM.markers + [0, 0, 1500], [[np.nan] * 3]])
    assert identify_tools(P, _catalog([ASYM]))["asym"].status == ToolStatus.OK
    with pytest.raises(IdentifyError, match="tolerance_mm"):
        ToolCatalog((ASYM,), tolerance_mm=0.0)
    with pytest.raises(IdentifyError, match="min_markers"):
        ToolCatalog((ASYM,), min_markers=2)
    with pytest.raises(IdentifyError, match="distinct"):
        ToolCatalog((ASYM, ASYM))
    with pytest.raises(IdentifyError, match="sources"):
        identify_tools(P, _catalog([ASYM]), sources=np.zeros((2, 2), int))


def test_covariance_widens_the_tolerance_along_the_uncertain_direction():
    # A tool seen edge-on far away: two markers differ in depth by 80 mm, and depth is known to
    # sigma_z = 1.5 mm only (the Vega-like rig at 2.4 m with 0.1 px centroids), x and y to 0.1 mm.
    R = Rotation.from_rotvec([0.0, np.pi / 2, 0.0]).as_matrix()
    P = ASYM.markers @ R.T + [0.0, 0.0, 2400.0]
    C = np.broadcast_to(np.diag([0.1, 0.1, 1.5]) ** 2, (4, 3, 3))
    P_noisy = P + [[0, 0, 2.5], [0, 0, -2.5], [0, 0, 0], [0, 0, 0]]   # 1.7 sigma in depth each
    cat = _catalog([ASYM], tolerance_mm=1.0, n_sigma=4.0)
    assert identify_tools(P_noisy, cat)["asym"].n_markers < 4               # 5 mm off one distance
    m = identify_tools(P_noisy, cat, covariance=C)
    np.testing.assert_array_equal(m["asym"].index, [0, 1, 2, 3])
    # Facing the cameras, the same 5 mm now lie across the line of sight: no such room.
    P_x = ASYM.markers + [0.0, 0.0, 2400.0] + [[2.5, 0, 0], [-2.5, 0, 0], [0, 0, 0], [0, 0, 0]]
    assert identify_tools(P_x, cat, covariance=C)["asym"].n_markers < 4


def test_tracking_gate_follows_a_tool_from_where_it_was():
    # Two copies of one tool: a search cannot tell them apart, the previous frame can.
    R = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    A = ASYM.markers @ R.T + [0, 0, 1500]
    P = np.vstack([ASYM.markers + [300, 0, 1500], A])
    prev = {"asym": A + 4.0}                        # moved 7 mm since, inside the 10 mm gate
    got = identify_tools(P, _catalog([ASYM]), previous=prev)["asym"]
    np.testing.assert_array_equal(got.index, [4, 5, 6, 7])
    assert got.status == ToolStatus.OK
    assert identify_tools(P, _catalog([ASYM], gate_mm=0.0), previous=prev)["asym"].status == ToolStatus.AMBIGUOUS
    # A second point inside the gate of a marker: no shortcut, the search decides (and flags).
    P2 = np.vstack([P, A[0] + [3.0, 0, 0]])
    assert identify_tools(P2, _catalog([ASYM]), previous=prev)["asym"].status & ToolStatus.AMBIGUOUS
    # Outside the gate (moved 17 mm): searched.
    assert identify_tools(P, _catalog([ASYM]), previous={"asym": A + 10.0})["asym"].status == ToolStatus.AMBIGUOUS
    with pytest.raises(IdentifyError, match="gate_mm"):
        ToolCatalog((ASYM,), gate_mm=-1.0)
