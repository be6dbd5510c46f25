"""``python -m ttczoo annotate``: raw near-collision recordings → labelled ttczoo recordings.

    annotate SRC --calib rig1|rig2|CALIB.yaml (--boxes DIR | --detector hog|frcnn) --out DIR

SRC is one ``.mat`` file or a folder of them; ``NAME.mat`` becomes ``DIR/NAME``. With
``--boxes DIR``, ``DIR/NAME/`` holds NAME's box files, one per image, numbered by the last integer
in the file name (for a single ``.mat``, DIR may hold the files directly). Rerunning skips
finished recordings, so an interrupted run resumes (and removes what a killed run left).

Bad input ends as one message with a hint: bad options exit 2, before anything is read; a
missing or broken ``.mat``, box file, calibration or corrections file, and a failed write (a
full disk), exit 1, naming the file (and frame or line).
"""

from __future__ import annotations

import sys
from typing import Literal

from ttczoo.cli.arguments import run_cli
from ttczoo.cli.data_errors import data_errors
from ttczoo.cli.errors import USAGE, UserError
from ttczoo.task import FPS, NEAR_COLLISION_M

PROG = "python -m ttczoo annotate"

__all__ = ["annotate", "main"]


def annotate(
    src: str,
    *,
    calib: str,
    out: str,
    boxes: str | None = None,
    detector: Literal["hog", "frcnn"] | None = None,
    detector_weights: str | None = None,
    detector_arch: str = "resnet50_fpn",
    device: str = "cpu",
    hog_upscale: float | Literal["auto"] | None = None,
    box_pattern: str = "*.txt",
    box_first_index: Literal[0, 1] | None = None,
    image_size: int = 224,
    fps: float = FPS,
    score_threshold: float = 0.8,
    nms: float = 0.3,
    threshold: float = NEAR_COLLISION_M,
    box_distance: Literal["median", "nearest"] = "median",
    corrections: str | None = None,
    no_progress: bool = False,
) -> None:
    """Raw .mat recordings + person boxes (or a detector) + LIDAR -> labelled ttczoo recordings.

    Args:
        src: A raw .mat recording or a folder of them.
        calib: A rig preset (rig1, rig2) or a YAML/JSON calibration file.
        out: The ttczoo recordings folder to write.
        boxes: Per-recording folders of box files (``x1 y1 x2 y2 score`` per line).
        detector: Detect people instead of reading boxes.
        detector_weights: frcnn: a local state dict (nothing downloads).
        detector_arch: frcnn variant: resnet50_fpn, mobilenet_v3_large_fpn,
            mobilenet_v3_large_320_fpn.
        device: Torch device for frcnn.
        hog_upscale: hog: enlarge frames this many times before detection (its window is
            64x128 px, so small frames need it; boxes come back in the original pixels);
            ``auto`` makes frames at least 256 px tall; default 1.
        box_pattern: Glob of the box files.
        box_first_index: Number of the first frame's box file (default: inferred; refused when
            ambiguous).
        image_size: Square frame size stored; 0 keeps the native size.
        fps: Frame rate of the recordings.
        score_threshold: Minimum box score (0 keeps all).
        nms: NMS IoU (1 disables NMS).
        threshold: Near-collision distance, metres.
        box_distance: A box's distance: the median of all its LIDAR points (the paper's rule) or
            of its nearest layer of points (leaves out the background in the box).
        corrections: A YAML/JSON file of hand corrections.
        no_progress: No progress bars.
    """
    from ttczoo.annotate.annotate import annotate_folder
    from ttczoo.annotate.boxes import Corrections
    from ttczoo.annotate.detectors import make_detector
    from ttczoo.data.calibration import load_calibration
    from ttczoo.data.errors import DataError

    def usage(message: str) -> UserError:
        return UserError(message, hint=f"see {PROG} --help", code=USAGE)

    if (boxes is None) == (detector is None):
        raise usage("give --boxes DIR or --detector hog|frcnn (one of them)")
    if image_size < 0:
        raise usage("--image_size must be positive (0 keeps the native size)")
    if hog_upscale is not None and detector != "hog":
        raise usage("--hog_upscale needs --detector hog")
    if isinstance(hog_upscale, float) and not 0 < hog_upscale < float("inf"):
        raise usage(f"--hog_upscale must be a number > 0 or 'auto', got {hog_upscale}")
    if detector == "frcnn" and not detector_weights:
        raise usage("--detector frcnn needs --detector_weights FILE (nothing downloads)")
    with data_errors(missing_hint="check the path"):
        calibration = load_calibration(calib)
        person_detector = None
        if detector == "hog" and hog_upscale is not None:
            # "auto": upscale None, the detector's own rule (frames at least 256 px tall).
            person_detector = make_detector(
                "hog", upscale=None if hog_upscale == "auto" else hog_upscale
            )
        elif detector == "hog":
            person_detector = make_detector("hog")
        elif detector == "frcnn":
            try:
                person_detector = make_detector(
                    "frcnn", weights=detector_weights, arch=detector_arch, device=device
                )
            except DataError:
                raise  # the weights file: data_errors names it
            except ValueError as e:  # an architecture it does not know
                raise usage(str(e)) from None
        done = annotate_folder(
            src,
            out,
            calib=calibration,
            boxes_dir=boxes,
            box_pattern=box_pattern,
            box_first_index=box_first_index,
            detector=person_detector,
            corrections=Corrections.from_file(corrections) if corrections else None,
            image_size=image_size or None,
            fps=fps,
            score_threshold=score_threshold,
            nms_iou=nms,
            threshold_m=threshold,
            box_distance=box_distance,
            progress=not no_progress,
        )
    print(f"{len(done)} recording(s) in {out}")


def main(argv: list[str] | None = None) -> None:
    """Run ``annotate`` with ``argv`` (the arguments after ``annotate``)."""
    run_cli(annotate, sys.argv[1:] if argv is None else argv, prog=PROG)
