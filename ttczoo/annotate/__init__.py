"""Annotation of the near-collision dataset's raw recordings from LIDAR (Manglik et al. 2019).

- :mod:`ttczoo.data.calibration`: K, the LIDAR→camera extrinsic, the two rigs as presets.
- :mod:`ttczoo.annotate.boxes`: the paper's box files, threshold + NMS, hand corrections.
- :mod:`ttczoo.annotate.detectors`: OpenCV HOG (offline default) and torchvision Faster R-CNN.
- :mod:`ttczoo.annotate.annotate`: distances per box, labels, raw ``.mat`` → ttczoo recordings.
- ``python -m ttczoo annotate ...`` is :mod:`ttczoo.cli.annotate`.

Raw ``.mat`` reading lives in :mod:`ttczoo.data.mat`. This package never imports
``ttczoo.models``.
"""

from ttczoo.annotate.annotate import (
    BOX_DISTANCE_RULES,
    NEAR_COLLISION_M,
    AnnotationError,
    annotate_folder,
    annotate_recording,
    box_distances,
    frame_label,
    nearest_layer_median,
)
from ttczoo.annotate.boxes import (
    BoxFileError,
    Corrections,
    filter_boxes,
    read_box_dir,
    read_box_file,
)
from ttczoo.annotate.detectors import (
    FasterRCNNDetector,
    HOGDetector,
    PersonDetector,
    make_detector,
)
from ttczoo.data.calibration import PRESETS, Calibration, CalibrationError, load_calibration

__all__ = [
    "BOX_DISTANCE_RULES",
    "NEAR_COLLISION_M",
    "PRESETS",
    "AnnotationError",
    "BoxFileError",
    "Calibration",
    "CalibrationError",
    "Corrections",
    "FasterRCNNDetector",
    "HOGDetector",
    "PersonDetector",
    "annotate_folder",
    "annotate_recording",
    "box_distances",
    "filter_boxes",
    "frame_label",
    "load_calibration",
    "make_detector",
    "nearest_layer_median",
    "read_box_dir",
    "read_box_file",
]
