"""The straightforward way, kept as a reference and a benchmark baseline: for every exposure
instant, a full-frame perspective render of real sphere meshes at ``supersampling`` x the image
size through pyrender's usual camera path (``glcamera.intrinsics_projection``), box-filtered
down and averaged. No lens distortion (a perspective camera cannot bend lines).
"""

from __future__ import annotations

import numpy as np

from tracksynth.scene import Camera

from .glcamera import T_gl_cv, intrinsics_projection

ZNEAR_MM, ZFAR_MM = 10.0, 1e5


class NaiveRenderer:
    def __init__(self, camera: Camera, supersampling: int = 4, backend: str | None = None,
                 subdivisions: int = 5):
        from .gl import GLContext, select_backend

        select_backend(backend)
        import pyrender
        import trimesh

        self.camera, self.s = camera, supersampling
        W, H = camera.width_px * supersampling, camera.height_px * supersampling
        self.ctx = GLContext(W, H, backend)
        s = supersampling
        # K of the supersampled image: OpenCV pixel centres scale about the pixel corner (-0.5, -0.5)
        K = camera.K.copy()
        K[0, 0] *= s
        K[1, 1] *= s
        K[0, 2] = (K[0, 2] + 0.5) * s - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * s - 0.5
        P = intrinsics_projection(K, W, H, ZNEAR_MM, ZFAR_MM)

        class _K(pyrender.camera.Camera):
            def get_projection_matrix(cam, width=None, height=None):
                return P

        self.scene = pyrender.Scene(bg_color=(0, 0, 0, 0))
        self.scene.add(_K(znear=ZNEAR_MM, zfar=ZFAR_MM), pose=T_gl_cv)  # camera pose in GL terms
        self._unit = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
        self._material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0))
        self._nodes = []
        self.W, self.H = W, H

    def render(self, centres: np.ndarray, radius_mm: float) -> np.ndarray:
        """Coverage image (H, W) of spheres at ``centres`` (n_instants, K, 3) camera frame, mm."""
        import pyrender

        s = self.s
        acc = np.zeros((self.camera.height_px, self.camera.width_px), np.float64)
        for C in np.asarray(centres, float):
            for node in self._nodes:
                self.scene.remove_node(node)
            poses = np.tile(np.eye(4), (len(C), 1, 1))
            poses[:, :3, :3] *= radius_mm
            poses[:, :3, 3] = C
            mesh = pyrender.Mesh.from_trimesh(self._unit, material=self._material, poses=poses)
            self._nodes = [self.scene.add(mesh)]
            img = self.ctx.render(self.scene, (0, 0, self.W, self.H))
            acc += img.reshape(self.camera.height_px, s, self.camera.width_px, s).mean(axis=(1, 3))
        return (acc / len(centres)).astype(np.float32)

    def close(self):
        self.ctx.close()
