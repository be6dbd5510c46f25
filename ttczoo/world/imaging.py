"""The camera imaging model of the synthetic world (version 3): clean frames to recorded frames.

The renderer draws what an ideal camera would see; a recording's ``ImagingStyle`` (drawn once
per recording by ``sample_imaging``) says how a cheap camera records it. ``Imager.process``
applies it to the frames of one camera in order, each stage a cv2 call on uint8 images:

    frame ──(1) motion blur: line kernel along style.motion_blur * blur_px (cv2.filter2D)
          ──(2) exposure gain: fixed 1, or an auto-exposure loop towards style.target_grey
          ──(3) colour cast, gain and gamma: one per-channel table (cv2.LUT)
          ──(4) read + shot noise: a window into a pre-drawn noise bank, std from a table
          ──(5) JPEG round trip at style.jpeg_quality (video compression artefacts)
          ──► recorded frame

A stage that does nothing under the style is skipped, so ``ImagingStyle()`` returns the frame
unchanged, bit for bit. The same seed and frames give the same output.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["ImagingStyle", "Imager", "blur_kernel", "sample_imaging"]

#: Longest blur drawn, in pixels per axis: keeps the kernel at most 15 x 15.
MAX_BLUR_PX = 12.0
#: cv2.filter2D switches to a DFT, 10-20x slower on small frames, from 130 kernel entries on.
MAX_TAPS = 130
#: Auto-exposure gain limits (a real sensor's exposure and analogue gain range).
GAIN_RANGE = (0.4, 2.5)
#: Blur vectors are quantised to 1/_SUBPIXEL px, so their kernels can be cached.
_SUBPIXEL = 16

_LEVELS = np.arange(256, dtype=np.float64)


@dataclass(frozen=True)
class ImagingStyle:
    """How one recording's camera turns light into pixels (drawn once per recording).

    Args:
        motion_blur: Exposure time as a fraction of the frame interval (0 ... 1); scales the
            per-frame image motion given to ``Imager.process``.
        auto_exposure: 0 = fixed exposure; else the per-frame adaptation rate (0 ... 1) of an
            auto-exposure loop that drives the mean grey level towards ``target_grey``.
        target_grey: Mean grey level the auto-exposure aims at.
        gamma: Output = 255 * (x / 255) ** (1 / gamma), applied after the exposure gain.
        colour_cast: Per-channel (R, G, B) gain: the white-balance error.
        read_noise: Gaussian read noise std in grey levels.
        shot_noise: Signal-dependent noise: std = shot_noise * sqrt(level) grey levels.
        jpeg_quality: 0 = no compression; else the JPEG quality (1 ... 100) of each frame.
    """

    motion_blur: float = 0.0
    auto_exposure: float = 0.0
    target_grey: float = 118.0
    gamma: float = 1.0
    colour_cast: tuple[float, float, float] = (1.0, 1.0, 1.0)
    read_noise: float = 0.0
    shot_noise: float = 0.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> ValueError:
            return ValueError(f"ImagingStyle.{name} must be {rule}, got {getattr(self, name)!r}")

        if not 0.0 <= self.motion_blur <= 1.0:
            raise bad("motion_blur", "in [0, 1]")
        if not 0.0 <= self.auto_exposure <= 1.0:
            raise bad("auto_exposure", "in [0, 1]")
        if not 0.0 < self.target_grey <= 255.0:
            raise bad("target_grey", "in (0, 255]")
        if not (math.isfinite(self.gamma) and self.gamma > 0.0):
            raise bad("gamma", "> 0")
        cast = tuple(float(c) for c in self.colour_cast)
        if len(cast) != 3 or not all(math.isfinite(c) and c > 0.0 for c in cast):
            raise bad("colour_cast", "three positive gains")
        object.__setattr__(self, "colour_cast", cast)  # lists / numpy values -> hashable floats
        for name in ("read_noise", "shot_noise"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise bad(name, ">= 0")
        q = self.jpeg_quality
        if isinstance(q, bool) or int(q) != q or not (q == 0 or 1 <= q <= 100):
            raise bad("jpeg_quality", "0 (off) or an integer in 1 ... 100")
        object.__setattr__(self, "jpeg_quality", int(q))


def sample_imaging(rng: np.random.Generator) -> ImagingStyle:
    """A domain-randomised style for one recording (cheap webcams to decent cameras).

    Args:
        rng: The only source of randomness (the style is deterministic for its state).
    """
    # Every value is drawn whether or not its stage ends up off, so each field's draw does not
    # depend on the branches taken before it.
    blur_on, blur = rng.random(), rng.uniform(0.0, 0.8)
    ae_on, ae = rng.random(), rng.uniform(0.05, 0.3)
    target = rng.uniform(95.0, 140.0)
    gamma = rng.uniform(0.8, 1.25)
    cast = 1.0 + rng.uniform(-0.1, 0.1, 3)
    read = rng.uniform(0.5, 4.0)
    shot = rng.uniform(0.0, 0.6)
    jpeg_on, quality = rng.random(), int(rng.integers(35, 91))
    return ImagingStyle(
        motion_blur=float(blur) if blur_on >= 0.3 else 0.0,
        auto_exposure=float(ae) if ae_on < 0.6 else 0.0,
        target_grey=float(target),
        gamma=float(gamma),
        colour_cast=(float(cast[0]), float(cast[1]), float(cast[2])),
        read_noise=float(read),
        shot_noise=float(shot),
        jpeg_quality=quality if jpeg_on >= 0.5 else 0,
    )


def blur_kernel(dx: float, dy: float) -> np.ndarray | None:
    """The motion-blur kernel of an image motion (dx, dy) pixels during the exposure.

    Returns a read-only float32 (H, W) kernel, H and W odd and at most 15, summing to 1: the
    motion as an anti-aliased line (to 1/16 px) centred on the kernel's centre; None when the
    motion is shorter than 0.5 px (no blur). Motion longer than ``MAX_BLUR_PX`` along an axis
    is shortened to it, and a long diagonal one until the kernel has fewer than ``MAX_TAPS``
    entries (direction kept).

    Args:
        dx: Image motion to the right, in pixels.
        dy: Image motion downwards, in pixels.
    """
    if math.hypot(dx, dy) < 0.5:
        return None
    reach = max(abs(dx), abs(dy))
    if reach > MAX_BLUR_PX:
        dx, dy = dx * MAX_BLUR_PX / reach, dy * MAX_BLUR_PX / reach
    while True:
        # Quantised to 1/16 px (invisible), so that the kernels can be cached.
        kernel = _line_kernel(round(dx * _SUBPIXEL), round(dy * _SUBPIXEL))
        if kernel.size < MAX_TAPS:
            return kernel
        dx, dy = 0.9 * dx, 0.9 * dy


@functools.lru_cache(maxsize=4096)
def _line_kernel(kx: int, ky: int) -> np.ndarray:
    """The normalised, centred line kernel of (kx, ky) / 16 px, cropped to its non-zero entries."""
    dx, dy = kx / _SUBPIXEL, ky / _SUBPIXEL
    half = math.ceil(max(abs(dx), abs(dy)) / 2.0) + 1  # +1: the bilinear fringe
    size = 2 * half + 1
    # The exposure integrates the image over the motion: splat points spread evenly along the
    # segment (4 a pixel) bilinearly. Unlike cv2.line's anti-aliasing this adds no blur across
    # the motion: a horizontal blur leaves horizontal edges sharp.
    n = max(2, math.ceil(4.0 * math.hypot(dx, dy)))
    t = (np.arange(n) + 0.5) / n - 0.5
    x, y = half + t * dx, half + t * dy
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    idx = (y0 * size + x0).astype(np.intp)
    kernel = np.bincount(
        np.concatenate([idx, idx + 1, idx + size, idx + size + 1]),
        np.concatenate([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]),
        minlength=size * size,
    ).reshape(size, size)
    # The exposure is centred on the frame time: make the kernel exactly point-symmetric so
    # the blur shifts nothing. Cropping its empty border then keeps the centre in the middle
    # (filter2D's anchor) and saves the taps of a near-horizontal or vertical line.
    kernel = kernel + kernel[::-1, ::-1]
    kernel[kernel < 1e-6] = 0.0
    rows, cols = np.flatnonzero(kernel.any(1)), np.flatnonzero(kernel.any(0))
    kernel = kernel[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    kernel = (kernel / kernel.sum()).astype(np.float32)
    kernel.flags.writeable = False  # shared by every caller through the cache
    return kernel


class Imager:
    """Applies a style to a sequence of frames of one camera (keeps the auto-exposure state).

    Args:
        style: The recording's imaging style.
        image_size: Side S of the (S, S, 3) frames.
        seed: Seed of the noise (``np.random.default_rng`` accepts it).
    """

    def __init__(
        self, style: ImagingStyle, image_size: int, seed: int | np.random.SeedSequence | list[int]
    ) -> None:
        if int(image_size) != image_size or image_size < 1:
            raise ValueError(f"image_size must be a positive integer, got {image_size!r}")
        self.style = style
        self.image_size = size = int(image_size)
        self.gain = 1.0
        self._rng = np.random.default_rng(seed)
        # Table of stage (3) without the gain: 255 * (cast * x / 255) ** (1 / gamma). The gain
        # then scales it by gain ** (1 / gamma) before clipping, so a frame needs no power.
        cast = np.asarray(style.colour_cast, np.float64)
        curve = 255.0 * (_LEVELS[:, None] * cast[None, :] / 255.0) ** (1.0 / style.gamma)
        self._curve = curve.astype(np.float32).reshape(256, 1, 3)
        self._identity = bool(style.gamma == 1.0 and np.all(cast == 1.0))
        self._table: np.ndarray | None = None  # the table of the last gain, and that gain
        self._table_gain = math.nan
        # Noise: random windows into one larger field drawn once (fresh Gaussian noise every
        # frame would cost more than the rendering), as the renderer does for its sensor noise.
        self._bank: np.ndarray | None = None
        self._sigma_lut: np.ndarray | None = None
        if style.read_noise > 0.0 or style.shot_noise > 0.0:
            bank = self._rng.standard_normal((2 * size, 2 * size, 3), dtype=np.float32)
            if style.shot_noise > 0.0:
                # Read and shot noise are independent Gaussians: their variances add.
                sigma = np.sqrt(style.read_noise**2 + style.shot_noise**2 * _LEVELS)
                self._sigma_lut = sigma.astype(np.float32).reshape(256, 1)
            else:
                bank *= style.read_noise  # constant std: scale the bank once
            self._bank = bank

    def process(self, frame: np.ndarray, blur_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """One frame in (uint8 (S, S, 3) RGB), the recorded frame out (uint8, same shape).

        Args:
            frame: The clean rendered frame; it is not modified.
            blur_px: Image motion (dx, dy) in pixels over one frame interval at this frame (from
                the camera's motion); the blur is ``style.motion_blur`` times that vector.
        """
        size, style = self.image_size, self.style
        if frame.shape != (size, size, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be uint8 of shape ({size}, {size}, 3), "
                f"got {frame.dtype} of shape {frame.shape}"
            )
        img = frame
        # (1) Motion blur during the exposure.
        if style.motion_blur > 0.0:
            kernel = blur_kernel(style.motion_blur * blur_px[0], style.motion_blur * blur_px[1])
            if kernel is not None:
                img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
        # (2) Exposure: this frame is exposed with the current gain; the loop then meters it
        # (gain * the mean before gain: the exposed level, ignoring saturation) and moves the
        # gain a fraction `rate` of the way, in log, towards the target.
        gain = self.gain
        if style.auto_exposure > 0.0:
            # The mean of all channels at once: cv2.mean of a one-channel view is ~7x faster.
            metered = max(gain * cv2.mean(img.reshape(size, 3 * size))[0], 1.0)
            step = (style.target_grey / metered) ** style.auto_exposure
            self.gain = min(max(gain * step, GAIN_RANGE[0]), GAIN_RANGE[1])
        # (3) Gain, colour cast and gamma in one per-channel table.
        if gain != 1.0 or not self._identity:
            if gain != self._table_gain:
                # Scale, round and saturate to uint8 in one call (values are >= 0: abs is moot).
                table = cv2.convertScaleAbs(self._curve, alpha=gain ** (1.0 / style.gamma))
                self._table, self._table_gain = table.reshape(256, 1, 3), gain
            img = cv2.LUT(img, self._table)
        # (4) Read + shot noise, the std of each pixel from its level.
        if self._bank is not None:
            oy, ox = self._rng.integers(0, size + 1, 2)
            noise = self._bank[oy : oy + size, ox : ox + size]
            if self._sigma_lut is not None:
                noise = cv2.multiply(noise, cv2.LUT(img, self._sigma_lut))
            img = cv2.add(img, noise, dtype=cv2.CV_8U)  # rounds and saturates
        # (5) Compression artefacts; the codec expects BGR.
        if style.jpeg_quality > 0:
            bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, style.jpeg_quality])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            img = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        # A fresh array always, so callers may keep or modify it whatever the style.
        return img.copy() if img is frame else img
