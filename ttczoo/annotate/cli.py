"""``python -m ttczoo annotate``: raw near-collision recordings → labelled ttczoo recordings.

    annotate SRC --calib rig1|rig2|CALIB.yaml (--boxes DIR | --detector hog|frcnn) --out DIR

SRC is one ``.mat`` file or a folder of them; ``NAME.mat`` becomes ``DIR/NAME``. With
``--boxes DIR``, ``DIR/NAME/`` holds NAME's box files, one per image, numbered by the last integer
in the file name (for a single ``.mat``, DIR may hold the files directly). Rerunning skips
finished recordings, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import sys

from ttczoo.annotate.annotate import BOX_DISTANCE_RULES, NEAR_COLLISION_M, annotate_folder
from ttczoo.annotate.boxes import Corrections
from ttczoo.annotate.calibration import PRESETS, load_calibration
from ttczoo.annotate.detectors import DETECTORS, make_detector

__all__ = ["build_parser", "main"]


def _upscale(text: str) -> float | str:
    """``--hog-upscale``: a factor > 0 or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        factor = float(text)
    except ValueError:
        factor = float("nan")
    if not (0 < factor < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number > 0 or 'auto', got {text!r}")
    return factor


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ttczoo annotate",
        description=__doc__.split("\n\n", 1)[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    parser.add_argument("src", help="a raw .mat recording or a folder of them")
    parser.add_argument(
        "--calib", required=True, help=f"preset ({', '.join(PRESETS)}) or a YAML/JSON file"
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--boxes", metavar="DIR", help="per-recording folders of box files")
    source.add_argument("--detector", choices=sorted(DETECTORS), help="detect people instead")
    parser.add_argument("--detector-weights", metavar="FILE", help="state dict for frcnn")
    parser.add_argument(
        "--detector-arch",
        default="resnet50_fpn",
        help="frcnn variant: resnet50_fpn, mobilenet_v3_large_fpn, mobilenet_v3_large_320_fpn",
    )
    parser.add_argument("--device", default="cpu", help="torch device for frcnn")
    parser.add_argument(
        "--hog-upscale",
        type=_upscale,
        metavar="FACTOR",
        help="hog: enlarge frames FACTOR times before detection (its window is 64x128 px, so "
        "small frames need it; boxes come back in the original pixels); 'auto' makes frames at "
        "least 256 px tall; default 1",
    )
    parser.add_argument("--box-pattern", default="*.txt", help="glob of the box files")
    parser.add_argument(
        "--box-first-index",
        type=int,
        choices=(0, 1),
        help="number of the first frame's box file (default: inferred; refused when ambiguous)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="ttczoo recordings folder")
    parser.add_argument(
        "--image-size", type=int, default=224, help="square frame size stored; 0 keeps native"
    )
    parser.add_argument("--fps", type=float, default=10.0, help="frame rate of the recordings")
    parser.add_argument(
        "--score-threshold", type=float, default=0.8, help="minimum box score (0 keeps all)"
    )
    parser.add_argument("--nms", type=float, default=0.3, help="NMS IoU (1 disables NMS)")
    parser.add_argument(
        "--threshold", type=float, default=NEAR_COLLISION_M, help="near-collision distance, m"
    )
    parser.add_argument(
        "--box-distance",
        choices=BOX_DISTANCE_RULES,
        default="median",
        help="a box's distance: the median of all its LIDAR points (the paper's rule, default) "
        "or of its nearest layer of points (leaves out the background in the box)",
    )
    parser.add_argument("--corrections", metavar="FILE", help="YAML/JSON hand corrections")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.image_size < 0:
        parser.error("--image-size must be positive (0 keeps the native size)")
    if args.hog_upscale is not None and args.detector != "hog":
        parser.error("--hog-upscale needs --detector hog")
    try:
        calib = load_calibration(args.calib)
        detector = None
        if args.detector == "hog" and args.hog_upscale is not None:
            upscale = None if args.hog_upscale == "auto" else args.hog_upscale
            detector = make_detector("hog", upscale=upscale)
        elif args.detector == "frcnn":
            if not args.detector_weights:
                parser.error("--detector frcnn needs --detector-weights FILE (nothing downloads)")
            detector = make_detector(
                "frcnn",
                weights=args.detector_weights,
                arch=args.detector_arch,
                device=args.device,
            )
        elif args.detector:
            detector = make_detector(args.detector)
        corrections = Corrections.from_file(args.corrections) if args.corrections else None
        done = annotate_folder(
            args.src,
            args.out,
            calib=calib,
            boxes_dir=args.boxes,
            box_pattern=args.box_pattern,
            box_first_index=args.box_first_index,
            detector=detector,
            corrections=corrections,
            image_size=args.image_size or None,
            fps=args.fps,
            score_threshold=args.score_threshold,
            nms_iou=args.nms,
            threshold_m=args.threshold,
            box_distance=args.box_distance,
            progress=not args.no_progress,
        )
    except (OSError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    print(f"{len(done)} recording(s) in {args.out}")


if __name__ == "__main__":
    main()
