"""Box files, box folders, threshold + NMS, corrections."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ttczoo.annotate.boxes import (
    BoxFileError,
    Corrections,
    box_iou,
    filter_boxes,
    read_box_dir,
    read_box_file,
)


def test_empty_file(tmp_path):
    (tmp_path / "e.txt").write_text("")
    (tmp_path / "blank.txt").write_text("\n  \n# comment only\n")
    assert read_box_file(tmp_path / "e.txt").shape == (0, 5)
    assert read_box_file(tmp_path / "blank.txt").shape == (0, 5)


def test_single_row_and_column(tmp_path):
    (tmp_path / "row.txt").write_text("10 20 30 60 0.9\n")
    (tmp_path / "col.txt").write_text("10\n20\n30\n60\n0.9\n")
    for name in ("row.txt", "col.txt"):
        boxes = read_box_file(tmp_path / name)
        assert boxes.shape == (1, 5)
        np.testing.assert_allclose(boxes[0], [10, 20, 30, 60, 0.9])


def test_several_rows_commas_and_four_columns(tmp_path):
    (tmp_path / "b.txt").write_text("1,2,3,4,0.5\n5.5\t6 7 8 0.95  # a note\n1 1 2 2\n")
    boxes = read_box_file(tmp_path / "b.txt")
    np.testing.assert_allclose(boxes, [[1, 2, 3, 4, 0.5], [5.5, 6, 7, 8, 0.95], [1, 1, 2, 2, 1]])


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("1 2 3 4 0.9\n1 2 x 4 0.9\n", 2, "cannot read"),
        ("1 2 3 4 0.9\n\n1 2 3\n", 3, "got 3 values"),
        ("5 2 3 4 0.9\n", 1, "x2 < x1"),
        ("1 2 3 4 nan\n", 1, "non-finite"),
    ],
)
def test_malformed_names_file_and_line(tmp_path, text, line, message):
    (tmp_path / "bad.txt").write_text(text)
    with pytest.raises(BoxFileError, match=rf"bad\.txt line {line}: .*{message}"):
        read_box_file(tmp_path / "bad.txt")


def test_box_dir_numeric_order_and_base(tmp_path):
    for i in (1, 2, 10):  # MATLAB-style numbering from 1, no zero padding
        (tmp_path / f"left_{i}.txt").write_text(f"0 0 {i} {i} 1\n")
    boxes = read_box_dir(tmp_path, 10, allow_missing=True)
    assert [len(b) for b in boxes] == [1, 1] + [0] * 7 + [1]
    assert boxes[9][0, 2] == 10
    with pytest.raises(BoxFileError, match="no box file for 7 frame.*first frame 2"):
        read_box_dir(tmp_path, 10)
    with pytest.raises(BoxFileError, match="left_10.txt is frame 9.*has 3 frames"):
        read_box_dir(tmp_path, 3, allow_missing=True)
    (tmp_path / "0000.txt").write_text("")
    assert read_box_dir(tmp_path, 11, allow_missing=True)[10][0, 2] == 10  # now 0-based


def test_box_dir_errors(tmp_path):
    with pytest.raises(BoxFileError, match="box folder not found"):
        read_box_dir(tmp_path / "nope", 3)
    with pytest.raises(BoxFileError, match="no box files"):
        read_box_dir(tmp_path, 3)
    (tmp_path / "a_1.txt").write_text("")
    (tmp_path / "b_1.txt").write_text("")
    with pytest.raises(BoxFileError, match="both claim frame 1"):
        read_box_dir(tmp_path, 3)
    (tmp_path / "b_1.txt").unlink()
    (tmp_path / "frame.txt").write_text("")
    with pytest.raises(BoxFileError, match="no frame number"):
        read_box_dir(tmp_path, 3)


def test_threshold_and_nms():
    boxes = np.array(
        [
            [0, 0, 10, 10, 0.9],
            [1, 0, 11, 10, 0.95],  # overlaps the first (IoU 0.82): suppresses it
            [50, 50, 60, 60, 0.85],
            [100, 100, 110, 110, 0.5],  # below 0.8
        ]
    )
    kept = filter_boxes(boxes)
    np.testing.assert_allclose(kept[:, 4], [0.95, 0.85])
    assert len(filter_boxes(boxes, score_threshold=None, nms_iou=None)) == 4
    assert len(filter_boxes(boxes, nms_iou=0.9)) == 3
    assert filter_boxes(np.zeros((0, 5))).shape == (0, 5)
    assert box_iou(boxes[:1], boxes[1:2])[0, 0] == pytest.approx(90 / 110)


def _corrections(tmp_path, data, suffix="yaml"):
    path = tmp_path / f"fix.{suffix}"
    if suffix == "json":
        path.write_text(json.dumps(data))
    else:
        import yaml

        path.write_text(yaml.safe_dump(data))
    return Corrections.from_file(path)


@pytest.mark.parametrize("suffix", ["yaml", "json"])
def test_corrections(tmp_path, suffix):
    fix = _corrections(
        tmp_path,
        {
            "frames": {
                1: {"add": [[0, 0, 5, 5], [1, 1, 2, 2, 0.7]]},
                2: {"remove": [[0, 0, 10, 10]]},
                3: {"remove": "all", "label": 1},
                4: {"boxes": [7, 7, 9, 9]},
                "6-8": {"label": 0},
            }
        },
        suffix,
    )
    detected = np.array([[0, 0, 10, 10, 0.9], [20, 20, 30, 30, 0.9]])
    np.testing.assert_array_equal(fix.apply(0, detected), detected)
    assert len(fix.apply(1, detected)) == 4 and fix.apply(1, detected)[2, 4] == 1.0
    np.testing.assert_array_equal(fix.apply(2, detected), detected[1:])
    assert fix.apply(3, detected).shape == (0, 5) and fix.label_override(3) == 1
    np.testing.assert_array_equal(fix.apply(4, detected), [[7, 7, 9, 9, 1.0]])
    assert [fix.label_override(i) for i in (5, 6, 7, 8, 9)] == [None, 0, 0, 0, None]
    fix.check(9)
    with pytest.raises(BoxFileError, match="frame 8 corrected but recording r has 8 frames"):
        fix.check(8, "r")


def test_corrections_per_recording(tmp_path):
    fix = _corrections(tmp_path, {"recordings": {"a": {"frames": {0: {"label": 1}}}}})
    assert fix.per_recording
    assert fix.for_recording("a").label_override(0) == 1
    assert fix.for_recording("b").label_override(0) is None


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"frame": {}}, "expected top-level key"),
        ({"frames": {0: {"lable": 1}}}, "frame 0: expected a mapping with keys"),
        ({"frames": {0: {"label": 2}}}, "label must be 0 or 1"),
        ({"frames": {0: {"boxes": [], "add": []}}}, "don't combine"),
        ({"frames": {0: {"add": [[1, 2, 3]]}}}, "got 3 values"),
        ({"frames": {0: {"add": [["a", 2, 3, 4]]}}}, "boxes must be lists"),
        ({"frames": {"5-2": {"label": 1}}}, "runs backwards"),
        ({"frames": {"x": {"label": 1}}}, "not a frame number"),
    ],
)
def test_bad_corrections(tmp_path, data, message):
    with pytest.raises(BoxFileError, match=message):
        _corrections(tmp_path, data)


def test_zero_padded_frame_numbers_in_a_yaml_corrections_file_are_decimal(tmp_path):
    path = tmp_path / "fix.yaml"
    # YAML 1.1 reads 000012 as the octal number 10; these are box-file frame numbers.
    path.write_text(
        "frames:\n  000012: {label: 1}\n  000019: {remove: all}\n  000100: {label: 0}\n"
    )
    assert sorted(Corrections.from_file(path).frames) == [12, 19, 100]
    named = tmp_path / "named.yaml"
    named.write_text("recordings:\n  0001:\n    frames:\n      010: {label: 1}\n")
    fix = Corrections.from_file(named)
    assert list(fix.recordings) == ["0001"] and list(fix.recordings["0001"].frames) == [10]


def test_json_corrections_indented_with_tabs(tmp_path):
    path = tmp_path / "fix.json"
    path.write_text('{\n\t"frames": {\n\t\t"3": {"label": 1}\n\t}\n}\n')
    assert list(Corrections.from_file(path).frames) == [3]
    path.write_text('{"frames": {3: 1}')
    with pytest.raises(BoxFileError, match="fix.json: not valid JSON"):
        Corrections.from_file(path)


def test_box_numbering_from_0_or_1_is_never_guessed_when_ambiguous(tmp_path):
    def folder(name, numbers):
        d = tmp_path / name
        d.mkdir()
        for i in numbers:
            (d / f"{i:06d}.txt").write_text(f"{i} {i} {i + 10} {i + 10} 0.9\n")
        return d

    def first_x1(boxes):
        return [float(b[0, 0]) if len(b) else None for b in boxes]

    # Files 1..4 for 5 frames: frame 0's file lost (from 0) or frame 4's (from 1)?
    ambiguous = folder("ambiguous", range(1, 5))
    for allow in (False, True):
        with pytest.raises(BoxFileError, match="cannot tell whether .* from 0 or from 1"):
            read_box_dir(ambiguous, 5, allow_missing=allow)
    assert first_x1(read_box_dir(ambiguous, 5, first_index=0, allow_missing=True)) == [
        None,
        1.0,
        2.0,
        3.0,
        4.0,
    ]
    assert first_x1(read_box_dir(ambiguous, 5, first_index=1, allow_missing=True)) == [
        1.0,
        2.0,
        3.0,
        4.0,
        None,
    ]
    # A file numbered F (5 frames) only fits numbering from 1; a file numbered 0, from 0.
    assert first_x1(read_box_dir(folder("matlab", [1, 2, 5]), 5, allow_missing=True)) == [
        1.0,
        2.0,
        None,
        None,
        5.0,
    ]
    assert first_x1(read_box_dir(folder("zero", [0, 3]), 5, allow_missing=True))[3] == 3.0
    with pytest.raises(BoxFileError, match=r"numbering from 1, inferred; give first_index"):
        read_box_dir(folder("gap", [1, 2, 5]), 5)


def test_corrections_of_the_wrong_shape_are_named(tmp_path):
    path = tmp_path / "fix.yaml"
    for text, message in (
        ("frames: [1, 2]\n", "'frames' must map frame numbers .* got a list"),
        ("recordings:\n  a: 3\n", "recording 'a' must map to"),
    ):
        path.write_text(text)
        with pytest.raises(BoxFileError, match=message):
            Corrections.from_file(path)


def test_overlapping_corrections_combine_kinds_but_never_replace_one_another():
    fix = Corrections.from_dict({"0-5": {"label": 0}, 3: {"add": [[0, 0, 10, 10]]}})
    assert fix.frames[3] == {"label": 0, "add": fix.frames[3]["add"]} and len(fix.frames) == 6
    with pytest.raises(BoxFileError, match=r"frame 3: entries 3 and '0-5' both set 'add'"):
        Corrections.from_dict({3: {"add": [[0, 0, 10, 10]]}, "0-5": {"add": [[5, 5, 9, 9]]}})
    with pytest.raises(BoxFileError, match=r"frame 4: .* mix 'boxes' with add/remove"):
        Corrections.from_dict({4: {"boxes": [[1, 1, 2, 2]]}, "2-4": {"remove": "all"}})
