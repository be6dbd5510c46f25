"""Camera calibration of the near-collision rigs: intrinsics K and the LIDAR→camera extrinsic.

A LIDAR point ``(x, y, z)`` lands at pixel ``(u/w, v/w)`` where ``[u v w]ᵀ = K·E·[x y z 1]ᵀ``;
only points in front of the camera (``w > 0``) and inside the image count (DESIGN.md §6).

Calibration file (YAML or JSON; JSON is read by the same YAML parser)::

    K: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    extrinsic: [[r11, r12, r13, t1], [r21, r22, r23, t2], [r31, r32, r33, t3]]
    extrinsic_form: direct        # or "R|t-inverse": the file gives camera→LIDAR [R|t],
                                  # turned into E = [Rᵀ | −Rᵀt]
    image_size: [width, height]   # pixels the calibration is for
    distortion: [k1, k2, p1, p2, k3]   # optional: OpenCV's lens distortion (4, 5 or 8 values)

The two rigs of the released data are presets (``rig1``: given as ``[R|t]`` and inverted;
``rig2``: direct). The release does not state their image size; the presets use 1344×798, twice
the principal point (672.8, 398.9) rounded, and :func:`ttczoo.annotate.annotate_recording` scales
K to the real frame size when they differ.
"""

from __future__ import annotations

import difflib
import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ttczoo.data.errors import DataError
from ttczoo.data.mapping_file import read_mapping_file

__all__ = [
    "EXTRINSIC_FORMS",
    "PRESETS",
    "RIG_IMAGE_SIZE",
    "Calibration",
    "CalibrationError",
    "invert_rt",
    "load_calibration",
]

#: How a file gives the extrinsic.
EXTRINSIC_FORMS = ("direct", "R|t-inverse")
#: The keys of a calibration file (``name`` is informational, written by ``save``).
_FILE_KEYS = ("K", "extrinsic", "extrinsic_form", "image_size", "distortion", "name")
_ORTHONORMAL_TOL = 1e-3


class CalibrationError(DataError):
    """A calibration is malformed: wrong shapes, a rotation that is not one, a bad file."""


@dataclass(frozen=True, eq=False)
class Calibration:
    """Intrinsics and the LIDAR→camera extrinsic of one camera.

    Attributes:
        K: (3, 3) intrinsics.
        extrinsic: (3, 4) ``E = [R | t]`` mapping LIDAR coordinates into camera coordinates.
        image_size: ``(width, height)`` in pixels.
        name: Where it came from (preset name or file), for messages and metadata.
        distortion: OpenCV's distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``;
            empty for a pinhole camera.
    """

    K: np.ndarray
    extrinsic: np.ndarray
    image_size: tuple[int, int]
    name: str = field(default="")
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        where = f"calibration {self.name}: " if self.name else "calibration: "
        K = _matrix(self.K, (3, 3), "K", where)
        E = _matrix(self.extrinsic, (3, 4), "extrinsic", where)
        _check_rotation(E[:, :3], where + "extrinsic")
        try:
            width, height = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise CalibrationError(
                f"{where}image_size must be [width, height], got {self.image_size!r}"
            ) from None
        if width < 1 or height < 1:
            raise CalibrationError(f"{where}image_size must be positive, got {self.image_size}")
        try:
            dist = tuple(float(v) for v in np.asarray(self.distortion, np.float64).ravel())
        except (TypeError, ValueError):
            raise CalibrationError(
                f"{where}distortion must be a list of numbers, got {self.distortion!r}"
            ) from None
        if dist and (len(dist) not in (4, 5, 8) or not np.isfinite(dist).all()):
            raise CalibrationError(
                f"{where}distortion must hold 4, 5 or 8 finite numbers (OpenCV's k1, k2, p1, "
                f"p2[, k3[, k4, k5, k6]]), got {list(dist)}"
            )
        object.__setattr__(self, "distortion", dist if any(dist) else ())
        K.setflags(write=False)
        E.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "extrinsic", E)
        object.__setattr__(self, "image_size", (width, height))

    @classmethod
    def from_file(cls, path: str | Path) -> Calibration:
        """Read a YAML or JSON calibration file (format in the module docstring)."""
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"calibration file not found: {path}")
        try:
            data = read_mapping_file(path)
        except ValueError as e:
            raise CalibrationError(str(e)) from None
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: expected a mapping with keys K, extrinsic, ...")
        missing = [k for k in ("K", "extrinsic", "image_size") if k not in data]
        if missing:
            raise CalibrationError(
                f"{path}: missing key(s) {', '.join(missing)}; found {', '.join(map(str, data))}"
            )
        # A misspelt optional key (extrinsic_fom) would silently mean its default.
        unknown = [str(k) for k in data if k not in _FILE_KEYS]
        if unknown:
            hints = [
                f"{k!r} (did you mean {close[0]!r}?)" if close else repr(k)
                for k in unknown
                for close in [difflib.get_close_matches(k, _FILE_KEYS, n=1)]
            ]
            raise CalibrationError(
                f"{path}: unknown key(s) {', '.join(hints)}; keys are {', '.join(_FILE_KEYS)}"
            )
        form = data.get("extrinsic_form", "direct")
        calib = cls.from_extrinsic(
            data["K"], data["extrinsic"], data["image_size"], form, name=str(path)
        )
        if data.get("distortion"):
            calib = cls(calib.K, calib.extrinsic, calib.image_size, calib.name, data["distortion"])
        return calib

    @classmethod
    def from_extrinsic(
        cls, K, extrinsic, image_size, form: str = "direct", *, name: str = ""
    ) -> Calibration:
        """Build from an extrinsic given ``direct`` or as ``R|t-inverse`` (camera→LIDAR)."""
        where = f"calibration {name}: " if name else "calibration: "
        if form not in EXTRINSIC_FORMS:
            raise CalibrationError(
                f"{where}extrinsic_form must be one of {', '.join(EXTRINSIC_FORMS)}, got {form!r}"
            )
        E = _matrix(extrinsic, (3, 4), "extrinsic", where)
        if form == "R|t-inverse":
            _check_rotation(E[:, :3], where + "extrinsic")
            E = invert_rt(E)
        return cls(_matrix(K, (3, 3), "K", where), E, image_size, name)

    @classmethod
    def preset(cls, name: str) -> Calibration:
        """One of :data:`PRESETS` by name."""
        if name not in PRESETS:
            raise CalibrationError(
                f"unknown calibration preset {name!r}; presets: {', '.join(PRESETS)}"
            )
        return PRESETS[name]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project LIDAR points into the image.

        Args:
            points: (M, >=3) x y z in the LIDAR frame (further columns ignored).

        Returns:
            ``uv`` (M, 2) float64 pixel coordinates (NaN behind the camera) and ``visible``
            (M,) bool: in front of the camera (w > 0) and inside ``[0, W) × [0, H)``.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ValueError(f"points must be (M, >=3), got shape {pts.shape}")
        if self.distortion:
            cam = pts[:, :3] @ self.extrinsic[:, :3].T + self.extrinsic[:, 3]
            front = cam[:, 2] > 0
            uv = np.full((len(pts), 2), np.nan)
            if front.any():
                dist = np.asarray(self.distortion, np.float64)
                got, _ = cv2.projectPoints(cam[front], np.zeros(3), np.zeros(3), self.K, dist)
                # Far off the axis the polynomial folds back into the image: keep only points
                # whose pixel undistorts to their own ray again.
                back = cv2.undistortPoints(got, self.K, dist)[:, 0]
                ideal = cam[front, :2] / cam[front, 2:3]
                good = np.linalg.norm(back - ideal, axis=1) < 1e-3 * (1 + np.abs(ideal).max(1))
                front[np.flatnonzero(front)[~good]] = False
                uv[front] = got[good, 0]
        else:
            uvw = pts[:, :3] @ (self.K @ self.extrinsic[:, :3]).T + self.K @ self.extrinsic[:, 3]
            w = uvw[:, 2]
            front = w > 0
            uv = np.full((len(pts), 2), np.nan)
            uv[front] = uvw[front, :2] / w[front, None]
        width, height = self.image_size
        with np.errstate(invalid="ignore"):
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        return uv, front & inside

    def scaled(self, width: int, height: int) -> Calibration:
        """The calibration of the same camera with images resized to ``width × height``.

        Pixel centres are at integer coordinates (OpenCV's convention), so
        ``c' = (c + 0.5)·s − 0.5`` and ``f' = f·s``.
        """
        sx, sy = width / self.image_size[0], height / self.image_size[1]
        K = self.K.copy()
        K[0, 0], K[0, 1], K[1, 1] = K[0, 0] * sx, K[0, 1] * sx, K[1, 1] * sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        # Distortion acts on normalised coordinates: the same coefficients at any size.
        return Calibration(K, self.extrinsic.copy(), (width, height), self.name, self.distortion)

    def to_dict(self) -> dict:
        """JSON-ready fields (extrinsic in the direct form), loadable by :meth:`from_file`."""
        return {
            "K": self.K.tolist(),
            "extrinsic": self.extrinsic.tolist(),
            "extrinsic_form": "direct",
            "image_size": list(self.image_size),
            "name": self.name,
        } | ({"distortion": list(self.distortion)} if self.distortion else {})

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_dict` as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    def __repr__(self) -> str:
        w, h = self.image_size
        return f"Calibration({self.name or 'custom'!r}, {w}x{h}, fx={self.K[0, 0]:.1f})"


def invert_rt(rt: np.ndarray) -> np.ndarray:
    """``[R | t]`` → ``[Rᵀ | −Rᵀt]`` (the inverse rigid transform)."""
    rt = np.asarray(rt, dtype=np.float64)
    R, t = rt[:, :3], rt[:, 3]
    return np.hstack([R.T, (-R.T @ t)[:, None]])


def _matrix(value, shape: tuple[int, int], key: str, where: str) -> np.ndarray:
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{where}{key} must be a {shape[0]}×{shape[1]} matrix of numbers"
        ) from None
    if m.shape != shape:
        raise CalibrationError(f"{where}{key} must be {shape[0]}×{shape[1]}, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise CalibrationError(f"{where}{key} has non-finite values")
    return m


def _check_rotation(R: np.ndarray, what: str) -> None:
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > _ORTHONORMAL_TOL:
        raise CalibrationError(
            f"{what}: the 3×3 rotation is not orthonormal (max |R·Rᵀ − I| = {err:.2g}, "
            f"tolerance {_ORTHONORMAL_TOL:g})"
        )
    if np.linalg.det(R) < 0:
        raise CalibrationError(f"{what}: the 3×3 rotation is a reflection (det < 0)")


# fmt: off
_K = [
    [657.17649994077067, 0.0, 672.83525424752838],
    [0.0, 657.08440653270486, 398.87849408959755],
    [0.0, 0.0, 1.0],
]
_RIG1_RT = [  # camera→LIDAR [R | t] as released; inverted below
    [0.014873383572288623, -0.075262107631216768, 0.99705285597906945, 0.11726553446679751],
    [-0.99972245421128814, -0.019339637517893360, 0.013453362644172184, -0.076538407521982627],
    [0.018270112393487914, -0.99697622518071305, -0.075528864797147044, -0.053472149952639637],
]
_RIG2_E = [  # LIDAR→camera E as released
    [-0.0077295, -0.9995, -0.030778, -0.075815],
    [-0.031705, 0.031008, -0.99902, -0.11444],
    [0.99947, -0.0067461, -0.031928, -0.0041746],
]
# fmt: on
#: Image size assumed for the released rigs (twice the principal point, rounded).
RIG_IMAGE_SIZE = (1344, 798)
#: The two rigs of the near-collision dataset's release.
PRESETS: dict[str, Calibration] = {
    "rig1": Calibration.from_extrinsic(_K, _RIG1_RT, RIG_IMAGE_SIZE, "R|t-inverse", name="rig1"),
    "rig2": Calibration.from_extrinsic(_K, _RIG2_E, RIG_IMAGE_SIZE, "direct", name="rig2"),
}


def load_calibration(preset_or_file: str | Path) -> Calibration:
    """A preset by name (``rig1``, ``rig2``) or a calibration file."""
    if str(preset_or_file) in PRESETS:
        return PRESETS[str(preset_or_file)]
    path = Path(preset_or_file)
    if not path.is_file():
        raise CalibrationError(
            f"calibration {str(preset_or_file)!r} is neither a preset ({', '.join(PRESETS)}) "
            "nor an existing file"
        )
    return Calibration.from_file(path)
