"""Rendered marker centroids against the exact silhouette of the projected sphere.

Two references per marker:

- the centre of the silhouette itself (the conic of the cone tangent to the sphere, through the
  full camera model, distortion included), as the spec asks;
- the centroid of the *exact* box-filtered image of that silhouette (per-pixel area integrals).
  This is what a perfect renderer produces. The two differ by the pixelisation ("pixel-locking")
  bias of the intensity-weighted centroid, a property of any pixel image of a small spot, of up
  to ~0.01 px for radii of 2 px, which no renderer can remove. The renderer's own error is
  measured against the second reference; the spec's 16x16 bound (0.005 px) is asserted there,
  and the distance to the silhouette centre is asserted within the pixelisation bias plus it.
"""

import numpy as np
import pytest

from tracksynth.render import geometry
from tracksynth.render.renderer import Renderer, Spheres
from tracksynth.scene import Camera, RenderSettings
from tracksynth.scene.tolerances import TOL

pytestmark = pytest.mark.gl

RADIUS_MM = 5.75
#: a static marker is drawn at the default minimum number of instants, each with its own grid offset
PASSES = RenderSettings().min_passes
CAMERAS = {
    "camera1": Camera(1280, 1024, 620.0, 620.0, 639.5, 511.5),
    "camera2": Camera(1280, 1024, 655.0, 650.0, 645.2, 505.9),
    "distorted": Camera(1280, 1024, 640.0, 640.0, 633.1, 517.4, -0.2, 0.05, 1e-3, -5e-4, 0.0),
}


def _markers(camera: Camera, n: int, seed: int):
    """Sphere centres whose silhouettes lie all over the image, corners included, with radii
    of 2-5 px."""
    rng = np.random.default_rng(seed)
    corners = [(8, 8), (camera.width_px - 9, 8), (8, camera.height_px - 9), (camera.width_px - 9, camera.height_px - 9)]
    uv = np.vstack([corners, np.column_stack([rng.uniform(8, camera.width_px - 9, n - 4),
                                              rng.uniform(8, camera.height_px - 9, n - 4)])])
    uv += rng.uniform(-0.5, 0.5, uv.shape)
    radius_px = rng.uniform(2.0, 5.0, n)
    xy = camera.undistort_pixels(uv)
    z = camera.fx_px * RADIUS_MM / radius_px  # approximately that radius in pixels
    return np.column_stack([xy * z[:, None], z])


def _centroid(img: np.ndarray, u0=0, v0=0):
    ys, xs = np.nonzero(img)
    w = img[ys, xs].astype(float)
    return np.array([(w * (xs + u0)).sum(), (w * (ys + v0)).sum()]) / w.sum()


def _errors(renderer, camera, centres, supersampling):
    vs_true, vs_box = [], []
    for C in centres:
        img, drawn = renderer.coverage(camera, Spheres(np.broadcast_to(C, (PASSES, 1, 3)), np.array([RADIUS_MM]), np.ones(1)),
                                       supersampling=supersampling)
        assert drawn[0]
        poly = geometry.silhouette_polygon(camera, C, RADIUS_MM, 2048)
        lo = np.floor(poly.min(0)).astype(int) - 1
        hi = np.ceil(poly.max(0)).astype(int) + 1
        box = geometry.pixel_coverage(poly, lo[0], lo[1], hi[0], hi[1])
        rendered = _centroid(img)
        vs_true.append(rendered - geometry.polygon_centroid(poly)[0])
        vs_box.append(rendered - _centroid(box, lo[0], lo[1]))
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))
    return rms(vs_true), rms(vs_box), np.array(vs_true), np.array(vs_box)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


@pytest.mark.parametrize("name", list(CAMERAS))
def test_centroids_at_default_and_16x16_supersampling(renderer, name):
    camera = CAMERAS[name]
    centres = _markers(camera, 24, seed=len(name))
    true4, box4, _, _ = _errors(renderer, camera, centres, 4)
    true16, box16, et16, eb16 = _errors(renderer, camera, centres, 16)
    assert true4 <= TOL.centroid_rms_default_px, (true4, box4)
    assert box4 <= TOL.centroid_rms_default_px
    assert box16 <= TOL.centroid_rms_16_px, box16
    assert box16 < box4  # shrinking as supersampling grows
    # what remains against the silhouette centre at 16x16 is the pixelisation bias of the image
    assert true16 <= TOL.pixelisation_px, true16
    assert float(np.sqrt(np.mean(np.sum((et16 - eb16) ** 2, 1)))) <= TOL.pixelisation_px


def test_silhouette_centre_is_not_the_projected_sphere_centre():
    """The ground truth the renderer is held to is the silhouette, which lies outwards of the
    projected centre: by about r^2 x tan(angle) / f for a sphere of r px seen off-axis."""
    cam = CAMERAS["camera1"]
    C = np.array([900.0, 600.0, 1000.0])
    c_sil = geometry.polygon_centroid(geometry.silhouette_polygon(cam, C, RADIUS_MM))[0]
    c_proj = cam.project(C)
    offset = c_sil - c_proj
    radial = (c_proj - [cam.cx_px, cam.cy_px]) / np.linalg.norm(c_proj - [cam.cx_px, cam.cy_px])
    assert np.dot(offset, radial) > 0.01 and abs(offset[0] * radial[1] - offset[1] * radial[0]) < 1e-6
