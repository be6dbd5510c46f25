"""Person boxes: the paper's per-image box files, score threshold + NMS, hand corrections.

Box files (one text file per image) hold rows ``x1 y1 x2 y2 score`` in original image pixels,
separated by spaces, tabs or commas; blank lines and ``#`` comments are skipped. An empty file
means no person. A row of four values gets score 1.0. A file holding five values one per line (a
single box written as a column, as MATLAB's ``dlmwrite`` of a 1-D vector does) is one box.

Corrections file (YAML or JSON) lets a user fix detections by hand, per frame (0-based)::

    frames:
      12: {add: [[x1, y1, x2, y2], [x1, y1, x2, y2, score]]}   # score defaults to 1.0
      13: {remove: [[x1, y1, x2, y2]]}     # drops boxes overlapping one of these (IoU >= 0.5)
      14: {remove: all}
      15: {boxes: [[x1, y1, x2, y2]]}      # override: these are the frame's boxes
      20-25: {label: 1}                     # override the label (a range "a-b" is inclusive)

For a folder of recordings, put each recording's ``frames`` under its name (the ``.mat`` stem)::

    recordings:
      session_03: {frames: {12: {label: 0}}}

Corrections apply after the score threshold and NMS: the user's word is final.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ttczoo.data.errors import DataError
from ttczoo.data.mapping_file import read_mapping_file

__all__ = [
    "BoxFileError",
    "Corrections",
    "box_iou",
    "filter_boxes",
    "read_box_dir",
    "read_box_file",
]

_SPLIT = re.compile(r"[\s,;]+")
_LAST_INT = re.compile(r"(\d+)(?!.*\d)")
_REMOVE_IOU = 0.5


class BoxFileError(DataError):
    """A box file, box folder or corrections file is malformed."""


def _parse_box(values: list[float], where: str) -> list[float]:
    if len(values) == 4:
        values = [*values, 1.0]
    if len(values) != 5:
        raise BoxFileError(f"{where}: expected 'x1 y1 x2 y2 score', got {len(values)} values")
    if not np.isfinite(values).all():
        raise BoxFileError(f"{where}: non-finite value in {values}")
    x1, y1, x2, y2, _ = values
    if x2 < x1 or y2 < y1:
        raise BoxFileError(f"{where}: box {values[:4]} has x2 < x1 or y2 < y1")
    return values


def read_box_file(path: str | Path) -> np.ndarray:
    """Boxes of one image as (n, 5) float64 ``x1 y1 x2 y2 score``; (0, 5) for an empty file."""
    path = Path(path)
    rows: list[tuple[int, list[float]]] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            values = [float(v) for v in _SPLIT.split(text) if v]
        except ValueError:
            raise BoxFileError(
                f"{path} line {lineno}: cannot read {line.strip()!r}, expected numbers "
                "'x1 y1 x2 y2 score'"
            ) from None
        rows.append((lineno, values))
    if len(rows) == 5 and all(len(v) == 1 for _, v in rows):  # one box written as a column
        rows = [(rows[0][0], [v[0] for _, v in rows])]
    boxes = [_parse_box(v, f"{path} line {n}") for n, v in rows]
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 5)


def read_box_dir(
    folder: str | Path,
    num_frames: int,
    *,
    pattern: str = "*.txt",
    first_index: int | None = None,
    allow_missing: bool = False,
) -> list[np.ndarray]:
    """Box files of one recording, one per frame.

    A file's frame number is the last integer in its name (``000123.txt``, ``left_12.txt``),
    sorted numerically. Numbering starts at ``first_index``; by default at 0 when a file is
    numbered 0, at 1 (MATLAB's habit) when the numbers reach ``num_frames``, and otherwise the
    folder is ambiguous (a file missing at either end) and refused.

    Args:
        folder: The recording's box folder.
        num_frames: Frames in the recording.
        pattern: Glob of the box files.
        first_index: Number of the first frame's file (None: inferred as above).
        allow_missing: Treat a frame without a file as having no person (else an error).

    Returns:
        ``num_frames`` arrays (n_i, 5).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise BoxFileError(f"box folder not found: {folder}")
    numbered: dict[int, Path] = {}
    for path in folder.glob(pattern):
        match = _LAST_INT.search(path.stem)
        if match is None:
            raise BoxFileError(f"{path}: no frame number in the file name")
        index = int(match.group(1))
        if index in numbered:
            raise BoxFileError(
                f"{folder}: {numbered[index].name} and {path.name} both claim frame {index}"
            )
        numbered[index] = path
    if not numbered and not allow_missing:
        raise BoxFileError(f"{folder}: no box files matching {pattern!r}")
    inferred = first_index is None
    if inferred:
        first_index = _first_index(numbered, num_frames, folder)
    how = "inferred; give first_index to choose" if inferred else "given"
    outside = sorted(i for i in numbered if not first_index <= i < first_index + num_frames)
    if outside:
        raise BoxFileError(
            f"{folder}: {numbered[outside[0]].name} is frame {outside[0] - first_index} "
            f"(numbering from {first_index}, {how}) but the recording has {num_frames} frames"
        )
    missing = [i for i in range(num_frames) if i + first_index not in numbered]
    if missing and not allow_missing:
        raise BoxFileError(
            f"{folder}: no box file for {len(missing)} frame(s), first frame {missing[0]} "
            f"(file number {missing[0] + first_index}, numbering from {first_index}, {how}); "
            "pass allow_missing to treat them as empty"
        )
    empty = np.zeros((0, 5))
    return [
        read_box_file(numbered[i + first_index]) if i + first_index in numbered else empty
        for i in range(num_frames)
    ]


def _first_index(numbered: dict[int, Path], num_frames: int, folder: Path) -> int:
    """0 when a file is numbered 0; 1 when the numbers reach ``num_frames``; else ambiguous."""
    if not numbered or 0 in numbered:
        return 0
    if max(numbered) >= num_frames:
        return 1  # numbered from 0 it would overrun the recording
    # Files 1..k with k < num_frames: frame 0's file missing (from 0) or the last ones (from 1).
    raise BoxFileError(
        f"{folder}: cannot tell whether the box files are numbered from 0 or from 1 (no file "
        f"numbered 0, the highest is {max(numbered)}, the recording has {num_frames} frames); "
        "give first_index (annotate --box-first-index 0 or 1)"
    )


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU between boxes ``a`` (n, 4+) and ``b`` (m, 4+) as (n, m)."""
    a, b = np.asarray(a, dtype=np.float64)[:, :4], np.asarray(b, dtype=np.float64)[:, :4]
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(hi - lo, 0, None).prod(axis=2)
    area_a = (a[:, 2:] - a[:, :2]).prod(axis=1)
    area_b = (b[:, 2:] - b[:, :2]).prod(axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def filter_boxes(
    boxes: np.ndarray, *, score_threshold: float | None = 0.8, nms_iou: float | None = 0.3
) -> np.ndarray:
    """Keep boxes scoring at least ``score_threshold``, then non-maximum suppression.

    Args:
        boxes: (n, 5) ``x1 y1 x2 y2 score``.
        score_threshold: Minimum score (the paper's 0.8); None keeps all.
        nms_iou: Suppress a box overlapping a better one by more than this IoU (the paper's
            0.3; torchvision's ``nms``); None skips NMS.

    Returns:
        (k, 5) kept boxes, best score first.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    if score_threshold is not None:
        boxes = boxes[boxes[:, 4] >= score_threshold]
    if nms_iou is not None and len(boxes) > 1:
        import torch
        from torchvision.ops import nms

        t = torch.from_numpy(boxes)
        keep = nms(t[:, :4], t[:, 4], float(nms_iou)).numpy()
        boxes = boxes[keep]
    return boxes[np.argsort(-boxes[:, 4], kind="stable")]


def _frame_keys(key, where: str) -> range:
    text = str(key).strip()
    match = re.fullmatch(r"(\d+)\s*-\s*(\d+)", text)
    if match:
        lo, hi = int(match.group(1)), int(match.group(2))
        if hi < lo:
            raise BoxFileError(f"{where}: frame range {text!r} runs backwards")
        return range(lo, hi + 1)
    if not text.isdigit():
        raise BoxFileError(f"{where}: frame key {key!r} is not a frame number or range 'a-b'")
    return range(int(text), int(text) + 1)


def _box_list(value, where: str) -> np.ndarray:
    if not isinstance(value, list) or (value and not isinstance(value[0], list)):
        value = [value]
    try:
        rows = [_parse_box([float(v) for v in row], where) for row in value if row != []]
    except (TypeError, ValueError) as e:
        if isinstance(e, BoxFileError):
            raise
        raise BoxFileError(f"{where}: boxes must be lists [x1, y1, x2, y2(, score)]") from None
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5)


class Corrections:
    """Hand corrections of boxes and labels, per frame (format in the module docstring)."""

    _KEYS = ("add", "remove", "boxes", "label")

    def __init__(
        self,
        frames: dict[int, dict] | None = None,
        recordings: dict[str, Corrections] | None = None,
        source: str = "corrections",
    ) -> None:
        self.frames = dict(frames or {})
        self.recordings = recordings
        self.source = source

    @property
    def per_recording(self) -> bool:
        """True when the file is split by recording name."""
        return self.recordings is not None

    @classmethod
    def from_file(cls, path: str | Path) -> Corrections:
        """Read a YAML or JSON corrections file (zero-padded frame numbers are decimal)."""
        path = Path(path)
        if not path.is_file():
            raise BoxFileError(f"corrections file not found: {path}")
        try:
            data = read_mapping_file(path) or {}
        except ValueError as e:
            raise BoxFileError(str(e)) from None
        if not isinstance(data, dict) or not set(data) <= {"frames", "recordings"}:
            raise BoxFileError(f"{path}: expected top-level key 'frames' or 'recordings'")
        if "recordings" in data:
            recs = data["recordings"] or {}
            if "frames" in data or not isinstance(recs, dict):
                raise BoxFileError(f"{path}: use either 'frames' or 'recordings: {{name: ...}}'")
            bad = [str(name) for name, entry in recs.items() if not isinstance(entry or {}, dict)]
            if bad:
                raise BoxFileError(
                    f"{path}: recording {bad[0]!r} must map to {{frames: {{...}}}}, "
                    f"got {recs[bad[0]]!r}"
                )
            return cls(
                recordings={
                    str(name): cls.from_dict((entry or {}).get("frames"), f"{path} [{name}]")
                    for name, entry in recs.items()
                },
                source=str(path),
            )
        return cls.from_dict(data.get("frames"), str(path))

    @classmethod
    def from_dict(cls, frames: dict | None, source: str = "corrections") -> Corrections:
        """Parse a ``frames`` mapping ``{frame or "a-b": {add|remove|boxes|label: ...}}``."""
        if frames is not None and not isinstance(frames, dict):
            raise BoxFileError(
                f"{source}: 'frames' must map frame numbers or ranges 'a-b' to corrections, "
                f"got a {type(frames).__name__}"
            )
        parsed: dict[int, dict] = {}
        given: dict[int, object] = {}  # frame -> the first entry that corrected it
        for key, entry in (frames or {}).items():
            where = f"{source} frame {key}"
            if not isinstance(entry, dict) or not set(entry) <= set(cls._KEYS):
                raise BoxFileError(f"{where}: expected a mapping with keys {', '.join(cls._KEYS)}")
            if "boxes" in entry and ({"add", "remove"} & set(entry)):
                raise BoxFileError(f"{where}: 'boxes' overrides; don't combine with add/remove")
            fix: dict = {}
            if "boxes" in entry:
                fix["boxes"] = _box_list(entry["boxes"] or [], where)
            if "add" in entry:
                fix["add"] = _box_list(entry["add"] or [], where)
            if "remove" in entry:
                rem = entry["remove"]
                fix["remove"] = "all" if rem == "all" else _box_list(rem or [], where)
            if "label" in entry:
                if entry["label"] not in (0, 1):
                    raise BoxFileError(f"{where}: label must be 0 or 1, got {entry['label']!r}")
                fix["label"] = int(entry["label"])
            for frame in _frame_keys(key, where):
                fixes = parsed.setdefault(frame, {})
                # Two entries covering a frame (a range and the frame itself) may add different
                # kinds of fix, but not replace one another's add list or label silently, nor
                # mix an override ('boxes') with edits.
                clash = sorted(set(fix) & set(fixes))
                merged = set(fix) | set(fixes)
                if clash or ("boxes" in merged and merged & {"add", "remove"}):
                    what = f"both set {clash[0]!r}" if clash else "mix 'boxes' with add/remove"
                    raise BoxFileError(
                        f"{source}: frame {frame}: entries {given[frame]!r} and {key!r} {what}; "
                        "give each frame one correction of each kind"
                    )
                fixes.update(fix)
                given.setdefault(frame, key)
        return cls(parsed, source=source)

    def for_recording(self, name: str) -> Corrections:
        """The corrections of recording ``name`` (all of them for a single-recording file)."""
        if self.recordings is None:
            return self
        return self.recordings.get(name, Corrections(source=f"{self.source} [{name}]"))

    def check(self, num_frames: int, name: str = "") -> None:
        """Fail when a corrected frame lies outside the recording."""
        late = [f for f in self.frames if f >= num_frames]
        if late:
            raise BoxFileError(
                f"{self.source}: frame {min(late)} corrected but recording {name} has "
                f"{num_frames} frames"
            )

    def apply(self, frame: int, boxes: np.ndarray) -> np.ndarray:
        """The corrected boxes (n, 5) of ``frame``: override, else remove then add."""
        fix = self.frames.get(frame)
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
        if not fix:
            return boxes
        if "boxes" in fix:
            return fix["boxes"].copy()
        remove = fix.get("remove")
        if isinstance(remove, str):
            boxes = boxes[:0]
        elif remove is not None and len(remove) and len(boxes):
            boxes = boxes[(box_iou(boxes, remove) < _REMOVE_IOU).all(axis=1)]
        if "add" in fix:
            boxes = np.concatenate([boxes, fix["add"]])
        return boxes

    def label_override(self, frame: int) -> int | None:
        """The label a user set for ``frame``, or None."""
        return self.frames.get(frame, {}).get("label")

    def __repr__(self) -> str:
        if self.recordings is not None:
            return f"Corrections({self.source!r}, recordings={sorted(self.recordings)})"
        return f"Corrections({self.source!r}, frames={len(self.frames)})"
