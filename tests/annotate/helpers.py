"""Raw recordings of known geometry for the annotation tests: a person straight ahead."""

from __future__ import annotations

import numpy as np

from ttczoo.data.calibration import Calibration
from ttczoo.data.mat import write_raw_mat

W, H = 100, 80
# camera x = −y_lidar, y = −z_lidar, z = x_lidar: LIDAR x points ahead
CALIB = Calibration(
    np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]]),
    np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]]),
    (W, H),
    "test",
)
# the person in frame i stands DIST[i] m ahead; frame 2's cloud is empty, frame 5 has no box
DIST = [3.0, 2.0, 0.5, 0.9, 0.7, 0.6]
LABELS = [0, 0, 0, 1, 1, 0]


def person(d):
    """LIDAR points on a person d m ahead (0.1 m wide, 0.4 m tall) and its exact box."""
    y, z = np.meshgrid(np.linspace(-0.05, 0.05, 4), np.linspace(-0.2, 0.2, 5))
    pts = np.c_[np.full(y.size, d), y.ravel(), z.ravel()]
    uv, _ = CALIB.project(pts)
    box = [*uv.min(axis=0) - 0.5, *uv.max(axis=0) + 0.5, 0.99]
    return pts, np.array([box])


def scene(path, version="7.3", right=True, size=(W, H)) -> list[np.ndarray]:
    """Write the six-frame raw recording ``path`` (.mat); returns its exact boxes per frame."""
    rng = np.random.default_rng(0)
    wall = np.c_[np.full(6, 6.0), rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)]
    left, clouds, boxes = [], [], []
    for i, d in enumerate(DIST):
        pts, box = person(d)
        left.append(np.full((size[1], size[0], 3), 10 * i, np.uint8))
        cloud = np.r_[pts, wall, [[-d, 0, 0]]]  # a point behind the camera never counts
        clouds.append(np.zeros((0, 3)) if i == 2 else np.c_[cloud, np.ones(len(cloud))])
        boxes.append(box if i != 5 else np.zeros((0, 5)))
    rights = [255 - img for img in left] if right else None
    write_raw_mat(path, left, rights, clouds, version=version)
    return boxes


def box_dir(path, boxes, base=0) -> None:
    """One box file per frame, numbered from ``base``."""
    path.mkdir(parents=True)
    for i, b in enumerate(boxes):
        np.savetxt(path / f"frame_{i + base:04d}.txt", b)


def raw_folder(tmp_path, names=("a", "b")):
    """``tmp_path/raw/NAME.mat`` (v5 and v7.3 alternately) and ``tmp_path/boxes/NAME/``."""
    src, box_root = tmp_path / "raw", tmp_path / "boxes"
    src.mkdir()
    for k, name in enumerate(names):
        box_dir(box_root / name, scene(src / f"{name}.mat", "7.3" if k % 2 else "5"), base=1)
    return src, box_root


class FakeHOG:
    """Stands in for cv2's HOGDescriptor: records the image it got, returns one known box."""

    def __init__(self) -> None:
        self.shapes = []

    def __call__(self):  # the "class" hog_descriptor_class returns: builds the detector
        return self

    def getDefaultPeopleDetector(self):  # noqa: N802 (OpenCV's names)
        return None

    def setSVMDetector(self, _svm) -> None:  # noqa: N802
        pass

    def detectMultiScale(self, gray, **_kwargs):  # noqa: N802
        self.shapes.append(gray.shape)
        return np.array([[40, 60, 64, 128]]), np.array([1.5])  # x, y, w, h in its own frame
