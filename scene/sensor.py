"""Image sensor: electrons collected over the exposure -> digital numbers.

Model, per pixel: electrons = coverage-weighted marker flux x exposure + background flux x
exposure; optional Gaussian PSF (in pixels) on the electron image; Poisson shot noise; clipping at
the full well; Gaussian read noise (electrons); DN = dark level + gain x electrons, rounded and
clipped to the bit depth. A noise-free image is the same chain without the random draws.

Presets (``[sensor] preset = "ir-tracker"``, :func:`sensor_preset`) hold the values of a real
camera; docs/sensor.md says where each comes from.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import ClassVar
from functools import lru_cache

import numpy as np

from .validation import check_int, check_real, did_you_mean


@dataclass(frozen=True)
class SparseImage:
    """An image (float32) that is zero outside some disjoint rectangles: the renderer's coverage
    of a frame that is almost all background.

    ``regions``: per rectangle ``(v0, u0, block (h, w))``, inside the image. ``pad_px``: every
    region reaches at least this far beyond the nonzero pixels it holds (or to the image edge),
    and its columns start and end on multiples of ``ALIGN_PX`` (or the image edge), so that a
    filter of that reach gives, over a region, the values it gives over the whole image: to the
    bit, since OpenCV's row filters then run the same SIMD lanes over the same columns.
    """

    shape: tuple
    regions: tuple = ()
    pad_px: int = 0

    ALIGN_PX: ClassVar[int] = 16

    @classmethod
    def from_dense(cls, image: np.ndarray) -> "SparseImage":
        image = np.asarray(image, np.float32)
        return cls(image.shape, ((0, 0, image),), max(image.shape))

    @property
    def area_px(self) -> int:
        return sum(b.size for _, _, b in self.regions)

    def dense(self) -> np.ndarray:
        if len(self.regions) == 1 and self.regions[0][2].shape == tuple(self.shape):
            return self.regions[0][2]
        image = np.zeros(self.shape, np.float32)
        for v0, u0, b in self.regions:
            image[v0:v0 + b.shape[0], u0:u0 + b.shape[1]] = b
        return image

#: images at least this large (bytes) come from :func:`new_image`'s recycled memory
RECYCLE_MIN_BYTES = 1 << 18
#: free buffers :func:`new_image` keeps per size (a stereo pair and the next one), and sizes kept
RECYCLE_KEEP = 4
RECYCLE_SIZES = 4


class _Recycled:
    """The owner of one image's memory (the array's ``base``): it holds a buffer of the pool, and
    gives it back when it is itself freed, that is when no array or view of the image is left.

    Every numpy view of the image keeps this owner alive (a view's ``base`` is the first base
    that is not a view, here this object), and so do memoryviews and arrays made from them: the
    memory goes back only when nothing can read or write it any more."""

    __slots__ = ("__array_interface__", "_raw")

    def __init__(self, raw: np.ndarray, shape: tuple, dtype: np.dtype):
        self._raw = raw
        self.__array_interface__ = {"data": (raw.ctypes.data, False), "shape": tuple(shape),
                                    "typestr": dtype.str, "version": 3}

    def __del__(self):
        try:
            _POOL.give_back(self._raw)
        except Exception:  # interpreter shutdown: module globals may be gone
            pass


class _Pool:
    """Free image buffers by size, at most ``RECYCLE_KEEP`` of each of ``RECYCLE_SIZES`` sizes."""

    def __init__(self):
        self._free: dict[int, list] = {}
        self._lock = threading.RLock()  # give_back may run (a finaliser) inside take

    def take(self, nbytes: int) -> np.ndarray:
        with self._lock:
            free = self._free.get(nbytes)
            if free:
                return free.pop()
        return np.empty(nbytes, np.uint8)

    def give_back(self, raw: np.ndarray) -> None:
        with self._lock:
            free = self._free.get(raw.nbytes)
            if free is None:
                if len(self._free) >= RECYCLE_SIZES:
                    del self._free[next(iter(self._free))]  # the size used longest ago
                free = self._free[raw.nbytes] = []
            if len(free) < RECYCLE_KEEP:
                free.append(raw)

    def clear(self) -> None:
        with self._lock:
            self._free.clear()


_POOL = _Pool()


def new_image(shape: tuple, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array of ``shape`` and ``dtype``, as ``np.empty`` gives, for a
    frame's image; large ones reuse the memory of images nothing refers to any more.

    Why: a frame's image is a megabyte or more, and the C allocator returns such a block to the
    system when it is freed (glibc trims the top of its heap), so every new frame paid one page
    fault per 4 KiB page on first write: 0.7-0.9 ms a 1280x1024 image on this project's machine,
    more than the rest of the sensor. The array returned is always the caller's alone: its
    memory comes back to this pool only once the array and every view of it are gone, so an
    image a user keeps is never written again (``base`` is the owner that ensures it; the pool
    holds at most ``RECYCLE_KEEP`` free buffers of ``RECYCLE_SIZES`` sizes)."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes < RECYCLE_MIN_BYTES:
        return np.empty(shape, dtype)
    return np.asarray(_Recycled(_POOL.take(nbytes), shape, dtype))


def _full_image(shape: tuple, value, dtype) -> np.ndarray:
    out = new_image(shape, dtype)
    out.fill(value)
    return out


@dataclass(frozen=True)
class Sensor:
    bit_depth: int = 8
    full_well_e: float = 20000.0
    gain_dn_per_e: float = 0.01
    dark_level_dn: float = 8.0
    read_noise_e: float = 10.0
    shot_noise: bool = True
    psf_sigma_px: float = 0.0
    #: electrons per second into a pixel that a marker fills (flat profile, head-on).
    marker_flux_e_per_s: float = 3.2e6
    background_flux_e_per_s: float = 0.0

    def __post_init__(self):
        check_int("bit_depth", self.bit_depth, 8, 16)
        check_real("full_well_e", self.full_well_e, 1.0, 1e8, unit="e-")
        check_real("gain_dn_per_e", self.gain_dn_per_e, 0.0, 1e4, lo_open=True, unit="DN/e-")
        check_real("dark_level_dn", self.dark_level_dn, 0.0, 2 ** self.bit_depth - 1, unit="DN")
        check_real("read_noise_e", self.read_noise_e, 0.0, 1e5, unit="e-")
        if not isinstance(self.shot_noise, bool):
            from .validation import ScenarioError

            raise ScenarioError(f"shot_noise must be true or false, got {self.shot_noise!r}")
        check_real("psf_sigma_px", self.psf_sigma_px, 0.0, 20.0, unit="px")
        check_real("marker_flux_e_per_s", self.marker_flux_e_per_s, 0.0, 1e13, unit="e-/s")
        check_real("background_flux_e_per_s", self.background_flux_e_per_s, 0.0, 1e13, unit="e-/s")

    @property
    def max_dn(self) -> int:
        return 2 ** self.bit_depth - 1

    @property
    def dtype(self):
        return np.uint8 if self.bit_depth <= 8 else np.uint16

    @property
    def blur_reach_px(self) -> int:
        """How far the PSF blur reaches: half of OpenCV's kernel for ``psf_sigma_px`` (float
        images: ``round(8 sigma + 1) | 1`` wide)."""
        if self.psf_sigma_px <= 0.0:
            return 0
        return (int(np.rint(8.0 * self.psf_sigma_px + 1.0)) | 1) // 2

    def expose(self, coverage: np.ndarray | SparseImage, exposure_s: float,
               rng: np.random.Generator | None) -> np.ndarray:
        """``digitise(electrons(coverage, exposure_s), rng)``, the whole sensor chain.

        A :class:`SparseImage` is worked on its regions alone where that gives the same image
        to the bit (no background flux, regions padded and column-aligned for the blur, the lit
        part small), all regions' pixels as one array (the PSF's blur region by region); the dark
        rest of the frame is then only the sparse background draw ``digitise`` makes anyway.
        Otherwise the image is made dense first.
        """
        if isinstance(coverage, np.ndarray):
            return self.digitise(self.electrons(coverage, exposure_s), rng)
        H, W = coverage.shape
        A = SparseImage.ALIGN_PX
        blocks = [b for _, _, b in coverage.regions]
        # per region: v0, u0, height, width (Python ints: a frame has one region a marker or so)
        at = np.array([(v0, u0) + b.shape for v0, u0, b in coverage.regions], dtype=np.int64).reshape(-1, 4)
        v0s, u0s, hs, ws = at.T
        aligned = bool(np.all((u0s % A == 0) & (((u0s + ws) % A == 0) | (u0s + ws == W))))
        if (self.background_flux_e_per_s > 0.0 or coverage.pad_px < self.blur_reach_px
                or int(np.sum(hs * ws)) > (H * W) // 4 or (self.psf_sigma_px > 0.0 and not aligned)):
            return self.digitise(self.electrons(coverage.dense(), exposure_s), rng)
        # Every region's pixels one after another, raster order within each, as one array: the
        # electrons are pixel by pixel (the PSF's blur, region by region, reaches no further than
        # its padding), so a pass over all regions together gives each pixel what a pass over its
        # region gives, to the bit, in one numpy call instead of one a region.
        if self.psf_sigma_px > 0.0:
            e = [self.electrons(b, exposure_s) for b in blocks]
            flat = np.concatenate([x.reshape(-1) for x in e]) if e else np.zeros(0, np.float32)
        else:
            flat = self.electrons(np.concatenate([b.reshape(-1) for b in blocks]) if blocks
                                  else np.zeros(0, np.float32), exposure_s)
        sizes = hs * ws
        starts = np.cumsum(sizes) - sizes
        if rng is None:
            out = _full_image((H, W), self._to_dn(np.zeros(1, np.float32))[0], self.dtype)
            dn = self._to_dn(np.minimum(flat, np.float32(self.full_well_e)))
            for (v0, u0, h, w), s0 in zip(at.tolist(), starts.tolist()):
                out[v0:v0 + h, u0:u0 + w] = dn[s0:s0 + h * w].reshape(h, w)
            return out
        pos = np.flatnonzero(flat > 0)  # the lit pixels, region by region, each region's in raster order
        values = flat[pos]
        k = np.searchsorted(starts, pos, side="right") - 1  # the region of each
        local = pos - starts[k]
        row = local // ws[k]
        where = (row + v0s[k]) * W + (local - row * ws[k] + u0s[k])
        pmf, levels = self._dark_pmf()
        if len(where) > (H * W) // 4 or 1.0 - pmf[int(np.argmax(pmf))] > 0.05:
            regions = []
            for (v0, u0, h, w), s0 in zip(at.tolist(), starts.tolist()):
                regions.append((v0, u0, flat[s0:s0 + h * w].reshape(h, w)))
            return self.digitise(SparseImage((H, W), tuple(regions)).dense(), rng)
        order = np.argsort(where, kind="stable")  # digitise draws the lit pixels in raster order
        return self._digitise_sparse((H, W), where[order], values[order], rng)

    def electrons(self, coverage: np.ndarray, exposure_s: float) -> np.ndarray:
        """Mean electrons per pixel from the exposure-averaged marker coverage (0..1)."""
        e = coverage.astype(np.float32) * np.float32(self.marker_flux_e_per_s * exposure_s)
        if self.background_flux_e_per_s > 0.0:
            e += np.float32(self.background_flux_e_per_s * exposure_s)
        if self.psf_sigma_px > 0.0:
            import cv2

            e = cv2.GaussianBlur(e, (0, 0), self.psf_sigma_px, borderType=cv2.BORDER_CONSTANT)
        return e

    def digitise(self, electrons: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Electrons (float) -> DN image of ``dtype``; ``rng=None`` is the noise-free chain.

        Pixels that collected no light (most of an infrared tracking frame) all share one DN
        distribution, the rounded read noise around the dark level; when that distribution is
        concentrated (the usual case) the background is drawn exactly but sparsely: every pixel
        takes the most likely DN, a Binomial(N, 1 - p_mode) number of uniformly chosen pixels
        takes one of the others, drawn from the remaining probabilities. The same i.i.d.
        per-pixel law as drawing every pixel, at a fraction of the cost.
        """
        e = np.asarray(electrons, dtype=np.float32)
        if rng is None:
            return self._to_dn(np.minimum(e, np.float32(self.full_well_e)))
        lit = e > 0
        n_lit = int(np.count_nonzero(lit))
        pmf, levels = self._dark_pmf()
        if n_lit > e.size // 4 or 1.0 - pmf[int(np.argmax(pmf))] > 0.05:
            return self._dense(e, rng)
        return self._digitise_sparse(e.shape, np.flatnonzero(lit.reshape(-1)), e[lit], rng)

    def _digitise_sparse(self, shape: tuple, where: np.ndarray, lit_e: np.ndarray,
                         rng: np.random.Generator) -> np.ndarray:
        """The sparse background draw, then the lit pixels (flat indices ``where``, ascending,
        electrons ``lit_e``) drawn densely in that order."""
        pmf, levels = self._dark_pmf()
        mode = int(np.argmax(pmf))
        q = 1.0 - pmf[mode]
        out = _full_image(shape, levels[mode], self.dtype)
        flat = out.reshape(-1)
        size = flat.size
        k = int(rng.binomial(size, q))
        if k:
            at = rng.choice(size, size=k, replace=False)
            rest = np.delete(np.arange(len(pmf)), mode)
            vals = rng.choice(levels[rest], size=k, p=pmf[rest] / q)
            flat[at] = vals.astype(self.dtype)
        if len(where):
            flat[where] = self._dense(lit_e, rng)
        return out

    def _dense(self, e: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        e = e.copy()
        if self.shot_noise:
            lit = e > 0  # poisson() is costly and the dark pixels' draws are all zero
            e[lit] = rng.poisson(e[lit])
        np.minimum(e, np.float32(self.full_well_e), out=e)
        if self.read_noise_e > 0.0:
            noise = rng.standard_normal(e.shape, dtype=np.float32)
            noise *= np.float32(self.read_noise_e)
            e += noise
        return self._to_dn(e)

    def _to_dn(self, e: np.ndarray) -> np.ndarray:
        dn = e * np.float32(self.gain_dn_per_e)
        dn += np.float32(self.dark_level_dn)
        np.rint(dn, out=dn)
        np.clip(dn, 0, self.max_dn, out=dn)
        out = new_image(dn.shape, self.dtype)
        np.copyto(out, dn, casting="unsafe")  # astype's cast, into an image of its own
        return out

    def _dark_pmf(self) -> tuple[np.ndarray, np.ndarray]:
        return _dark_pmf(self)


#: Built-in sensors: name -> field values. ``ir-tracker``: a 1280 x 1024 global-shutter CMOS
#: sensor with 4.8 um pixels and a 10-bit ADC (onsemi PYTHON 1300 class) behind an f/2.8 lens at
#: 850 nm, its exposure set so that a head-on marker fills 80% of the full scale at the default
#: 5 ms exposure; the sources and the arithmetic are in docs/sensor.md.
SENSOR_PRESETS = {
    "ir-tracker": {
        "bit_depth": 10,
        "full_well_e": 10000.0,
        "gain_dn_per_e": 0.1,
        "dark_level_dn": 20.0,
        "read_noise_e": 10.0,
        "shot_noise": True,
        "psf_sigma_px": 0.5,
        "marker_flux_e_per_s": 1.6e6,
        "background_flux_e_per_s": 0.0,
    },
}


def sensor_preset(name: str, **changes) -> Sensor:
    """The built-in sensor ``name`` (:data:`SENSOR_PRESETS`), with some fields changed."""
    from .validation import ScenarioError

    if not isinstance(name, str) or name not in SENSOR_PRESETS:
        raise ScenarioError(f"sensor.preset must be one of {', '.join(map(repr, SENSOR_PRESETS))}, got {name!r}"
                            + did_you_mean(name, SENSOR_PRESETS))
    return Sensor(**{**SENSOR_PRESETS[name], **changes})


@lru_cache(maxsize=32)
def _dark_pmf(sensor: Sensor) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities of each DN level for a pixel that collected no light: dark level plus
    gain x N(0, read_noise_e), rounded to the nearest level and clipped to the bit depth."""
    from scipy.special import ndtr  # the normal CDF itself (scipy.stats.norm.cdf calls it), without scipy.stats' 0.3 s import

    sigma = sensor.gain_dn_per_e * sensor.read_noise_e
    lo = max(0, int(np.floor(sensor.dark_level_dn - 9 * sigma)) - 1)
    hi = min(sensor.max_dn, int(np.ceil(sensor.dark_level_dn + 9 * sigma)) + 1)
    levels = np.arange(lo, hi + 1)
    if sigma == 0.0:
        pmf = (levels == np.clip(np.rint(sensor.dark_level_dn), 0, sensor.max_dn)).astype(float)
    else:
        cdf = ndtr((np.concatenate([levels - 0.5, [hi + 0.5]]) - sensor.dark_level_dn) / sigma)
        # clipping piles the tails onto the end levels; beyond 9 sigma nothing is lost
        cdf[0], cdf[-1] = 0.0, 1.0
        pmf = np.diff(cdf)
    return pmf / pmf.sum(), levels
