import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.scene import preset
from tracksynth.triangulate.matching import MatchingError, epipolar_distance, match_stereo
from tracksynth.triangulate.triangulation import StereoGeometry

RIG = preset("vega")
GEO = StereoGeometry.from_rig(RIG)


def _views(X):
    return RIG.camera1.project(X), RIG.camera2.project(X @ RIG.R.T + RIG.T)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 25))
def test_accepted_pairs_are_right_and_true_pairs_are_never_lost(seed, n):
    rng = np.random.default_rng(seed)
    z = rng.uniform(900.0, 2400.0, n)
    X = np.stack([rng.uniform(-0.3, 0.3, n) * z + 250.0, rng.uniform(-0.25, 0.25, n) * z, z], axis=1)
    uv1, uv2 = _views(X)
    uv1 = uv1 + rng.normal(0.0, 0.1, uv1.shape)
    uv2 = uv2 + rng.normal(0.0, 0.1, uv2.shape)
    perm = rng.permutation(n)  # camera 2's detections come in another order
    m = match_stereo(GEO.F, uv1, uv2[perm], threshold_px=2.0, margin_px=1.0)
    truth = np.argsort(perm)   # camera-1 point i is camera-2 detection truth[i]
    # Sampson distance of a true pair with 0.1 px noise per coordinate: 0.1 px * |N(0,1)|,
    # so far under the 1 px margin: an accepted pair is never the wrong one...
    np.testing.assert_array_equal(m.pairs[:, 1], truth[m.pairs[:, 0]])
    # ...and every true pair is either accepted or offered among the ambiguous ones.
    offered = {tuple(p) for p in m.pairs} | {tuple(p) for p in m.ambiguous_pairs}
    assert {(i, int(truth[i])) for i in range(n)} <= offered
    assert len(m.pairs) + m.ambiguous1.sum() == n


def test_points_on_one_epipolar_line_are_flagged_not_guessed():
    # Two markers 60 mm apart along x at the same height and depth: parallel rig, same row.
    rig = preset("vega-parallel")
    geo = StereoGeometry.from_rig(rig)
    X = np.array([[220.0, 30.0, 1500.0], [280.0, 30.0, 1500.0], [250.0, -120.0, 1400.0]])
    uv1, uv2 = rig.camera1.project(X), rig.camera2.project(X @ rig.R.T + rig.T)
    m = match_stereo(geo.F, uv1, uv2)
    np.testing.assert_array_equal(m.pairs, [[2, 2]])
    np.testing.assert_array_equal(m.ambiguous1, [True, True, False])
    np.testing.assert_array_equal(m.ambiguous2, [True, True, False])
    assert {tuple(p) for p in m.ambiguous_pairs} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    # An exact tie stays ambiguous even with no margin.
    assert len(match_stereo(geo.F, uv1, uv2, margin_px=0.0).pairs) == 1


def test_a_clear_winner_is_accepted_over_a_rival_beyond_the_margin():
    X = np.array([[250.0, 0.0, 1500.0]])
    uv1, uv2 = _views(X)
    rival = uv2 + [30.0, 1.5]   # about 1 px off the epipolar line (Sampson ~ 1.5/sqrt(2))
    m = match_stereo(GEO.F, uv1, np.vstack([rival, uv2]), threshold_px=2.0, margin_px=0.5)
    np.testing.assert_array_equal(m.pairs, [[0, 1]])
    assert not m.ambiguous1.any() and not m.ambiguous2.any()
    m = match_stereo(GEO.F, uv1, np.vstack([rival, uv2]), threshold_px=2.0, margin_px=1.5)
    assert len(m.pairs) == 0 and m.ambiguous1.all()


def test_sampson_distance_is_the_displacement_of_the_optimal_correction():
    import cv2

    rng = np.random.default_rng(7)
    z = rng.uniform(900.0, 2400.0, 200)
    X = np.stack([rng.uniform(-0.3, 0.3, 200) * z + 250.0, rng.uniform(-0.25, 0.25, 200) * z, z], axis=1)
    uv1, uv2 = _views(X)
    uv1 = uv1 + rng.normal(0.0, 1.0, uv1.shape)
    uv2 = uv2 + rng.normal(0.0, 1.0, uv2.shape)
    d = np.diag(epipolar_distance(GEO.F, uv1, uv2, "sampson"))
    c1, c2 = cv2.correctMatches(GEO.F, uv1[None], uv2[None])
    moved = np.sqrt(np.sum((c1[0] - uv1) ** 2 + (c2[0] - uv2) ** 2, axis=1))
    # First order in the displacement over the focal length (~1 px / 620 px).
    np.testing.assert_allclose(d, moved, rtol=1e-2, atol=1e-6)


def test_symmetric_distance_is_the_rms_of_the_point_line_distances():
    uv1, uv2 = _views(np.array([[100.0, 50.0, 1200.0]]))
    l2 = GEO.F @ np.r_[uv1[0], 1.0]
    l1 = GEO.F.T @ np.r_[uv2[0], 1.0]
    n = l2[:2] / np.linalg.norm(l2[:2])
    moved = uv2 + 2.0 * n       # 2 px off its epipolar line in image 2
    d2 = 2.0
    d1 = abs(l1 @ np.r_[uv1[0], 1.0] + (GEO.F.T @ np.r_[2.0 * n, 0.0]) @ np.r_[uv1[0], 1.0]) / np.linalg.norm(
        (GEO.F.T @ np.r_[moved[0], 1.0])[:2])
    np.testing.assert_allclose(epipolar_distance(GEO.F, uv1, moved, "symmetric")[0, 0],
                               np.sqrt((d1 ** 2 + d2 ** 2) / 2), rtol=1e-9)


def test_empty_and_nan_inputs():
    m = match_stereo(GEO.F, np.empty((0, 2)), np.zeros((3, 2)))
    assert m.pairs.shape == (0, 2) and m.ambiguous2.shape == (3,) and not m.ambiguous2.any()
    uv1, uv2 = _views(np.array([[250.0, 0.0, 1500.0], [250.0, 200.0, 1500.0]]))
    uv1[1] = np.nan
    m = match_stereo(GEO.F, uv1, uv2)
    np.testing.assert_array_equal(m.pairs, [[0, 0]])


@pytest.mark.parametrize("kwargs, match", [({"threshold_px": 0.0}, "threshold_px"), ({"margin_px": -1.0}, "margin_px"),
                                           ({"metric": "l1"}, "metric")])
def test_bad_parameters(kwargs, match):
    with pytest.raises(MatchingError, match=match):
        match_stereo(GEO.F, np.zeros((1, 2)), np.zeros((1, 2)), **kwargs)
