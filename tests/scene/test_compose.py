"""``motion.compose``: scipy's rotation product in numpy array passes, the same rotations to the
bit as ``p * q`` (the motions' poses, and so every rendered pixel, depend on it)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracksynth.scene.motion import compose, compose_quat


@pytest.mark.parametrize("seed", range(6))
def test_compose_is_scipys_product_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    for n in (1, 2, 17, 300):
        angle = rng.uniform(0.0, 4.0)  # up to beyond pi: quaternions of either sign of w
        a = Rotation.from_rotvec(rng.normal(size=(n, 3)) * angle)
        b = Rotation.from_rotvec(rng.normal(size=(n, 3)) * rng.uniform(0.0, 4.0))
        one = Rotation.from_rotvec(rng.normal(size=3))
        for p, q in ((a, b), (a, one), (one, a)):
            want, got = p * q, compose(p, q)
            assert got.as_quat().tobytes() == want.as_quat().tobytes()
            assert got.as_matrix().tobytes() == want.as_matrix().tobytes()


def test_compose_quat_of_special_rotations():
    """A broadcast start quaternion (as ``poses_of`` passes it) times tiny, axis-aligned, half-turn and
    identity rotations."""
    qs = np.array([[0.0, 0.0, 0.0, 1.0], [1e-12, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5],
                   [-0.1, 0.7, 0.2, -0.6]])
    for p in qs:
        want = Rotation.from_quat(p) * Rotation.from_quat(qs)
        got = compose_quat(np.broadcast_to(Rotation.from_quat(p).as_quat(), qs.shape), Rotation.from_quat(qs).as_quat())
        assert got.as_matrix().tobytes() == want.as_matrix().tobytes()
