import numpy as np
import pytest

from tracksynth.triangulate.triangulation import (
    StereoGeometry, _distortion_jacobian, triangulation_covariance, triangulation_jacobian)

N_MC = 4000


def _views(rig, X):
    return rig.camera1.project(X), rig.camera2.project(X @ rig.R.T + rig.T)


def test_distortion_jacobian_matches_central_differences(distorted_rig):
    cam = distorted_rig.camera1
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [1279, 1023], (50, 2))
    to_px = lambda q: cam.normalised_to_pixels(np.stack([(q[..., 0] - cam.cx_px) / cam.fx_px,
                                                         (q[..., 1] - cam.cy_px) / cam.fy_px], -1))
    h = 1e-4  # px; the truncation error h^2 * (third derivative ~ 1e-8 / px^2) is far below 1e-9
    num = np.stack([(to_px(uv + h * e) - to_px(uv - h * e)) / (2 * h) for e in np.eye(2)], axis=-1)
    np.testing.assert_allclose(_distortion_jacobian(cam, uv), num, atol=1e-8)


def test_jacobian_matches_finite_differences_of_the_triangulation(distorted_rig):
    geo = StereoGeometry.from_rig(distorted_rig)
    X = np.array([[250.0, 0.0, 1650.0], [-300.0, 350.0, 1000.0], [800.0, -400.0, 2300.0]])
    uv1, uv2 = _views(distorted_rig, X)
    rng = np.random.default_rng(1)
    uv1, uv2 = uv1 + rng.normal(0, 0.3, uv1.shape), uv2 + rng.normal(0, 0.3, uv2.shape)
    for method in ("dlt", "optimal"):
        M = triangulation_jacobian(distorted_rig, uv1, uv2, method)
        h = 1e-3  # px: curvature terms ~ h * (d2X/du2 ~ 1e-2 mm/px^2) << the 1e-3 mm/px tolerance
        cols = []
        for k in range(4):
            d = np.zeros((len(X), 4))
            d[:, k] = h
            f = lambda s: geo.triangulate(uv1 + s * d[:, :2], uv2 + s * d[:, 2:], method).points_mm
            cols.append((f(1) - f(-1)) / (2 * h))
        np.testing.assert_allclose(M, np.stack(cols, -1), atol=1e-3, rtol=1e-4)


@pytest.mark.parametrize("method", ["optimal", "dlt"])
def test_covariance_matches_monte_carlo(distorted_rig, method):
    rig = distorted_rig
    geo = StereoGeometry.from_rig(rig)
    X = np.array([[250.0, 0.0, 1650.0], [-350.0, 300.0, 950.0], [900.0, -450.0, 2350.0]])
    uv1, uv2 = _views(rig, X)
    # Anisotropic and different in the two cameras, as measured centroid scatter can be.
    c1 = np.array([[0.04, 0.015], [0.015, 0.02]])
    c2 = np.array([[0.01, -0.004], [-0.004, 0.03]])
    C = triangulation_covariance(rig, uv1, uv2, c1, c2, method)
    rng = np.random.default_rng(2)
    L1, L2 = np.linalg.cholesky(c1), np.linalg.cholesky(c2)
    for i in range(len(X)):
        n1 = uv1[i] + rng.standard_normal((N_MC, 2)) @ L1.T
        n2 = uv2[i] + rng.standard_normal((N_MC, 2)) @ L2.T
        P = geo.triangulate(n1, n2, method).points_mm
        S = np.cov(P.T)
        # Whitened by the prediction, the sample covariance of N_MC draws is I with standard
        # errors sqrt(2/N) on the diagonal and sqrt(1/N) off it; 5 sigma. The first-order
        # (linearisation) error is ~ sigma / f * depth / baseline ~ 1e-3, far below.
        Wi = np.linalg.inv(np.linalg.cholesky(C[i]))
        Z = Wi @ S @ Wi.T
        tol = np.where(np.eye(3, dtype=bool), 5 * np.sqrt(2 / N_MC), 5 * np.sqrt(1 / N_MC))
        assert np.all(np.abs(Z - np.eye(3)) < tol), Z
        # The sample mean is unbiased to first order: within 5 standard errors.
        m = Wi @ (P.mean(0) - X[i]) * np.sqrt(N_MC)
        assert np.all(np.abs(m) < 5), m


def test_per_point_covariances_broadcast(distorted_rig):
    X = np.array([[250.0, 0.0, 1650.0], [0.0, 100.0, 1200.0]])
    uv1, uv2 = _views(distorted_rig, X)
    c = np.stack([0.01 * np.eye(2), 0.04 * np.eye(2)])
    C = triangulation_covariance(distorted_rig, uv1, uv2, c, c)
    # Covariance scales with the pixel variance: the second point alone, four times as noisy.
    C2 = triangulation_covariance(distorted_rig, uv1[1:], uv2[1:], 0.01 * np.eye(2), 0.01 * np.eye(2))
    np.testing.assert_allclose(C[1], 4 * C2[0], rtol=1e-12)


def test_bad_covariance_shape_is_named(distorted_rig):
    from tracksynth.triangulate.triangulation import TriangulationError

    X = np.array([[250.0, 0.0, 1650.0]])
    uv1, uv2 = _views(distorted_rig, X)
    with pytest.raises(TriangulationError, match="cov_uv2"):
        triangulation_covariance(distorted_rig, uv1, uv2, np.eye(2), np.eye(3))
