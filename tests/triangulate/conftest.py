import pytest

from tracksynth.scene import Camera, StereoRig


@pytest.fixture(scope="session")
def distorted_rig() -> StereoRig:
    """The Vega-like rig with a lens distortion strong enough that forgetting to undistort
    moves a point in the image corners by tens of pixels."""
    cam = Camera(1280, 1024, 620.0, 622.0, 641.0, 509.0, k1=-0.12, k2=0.06, p1=8e-4, p2=-5e-4, k3=-0.01)
    return StereoRig.toed_in(cam, 500.0, 1650.0)
