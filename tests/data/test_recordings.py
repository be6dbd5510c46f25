"""Recording folders: writing atomically, reading lazily, bad folders named; label CSVs."""

import json

import numpy as np
import pytest

from tests.conftest import write_tiny_recording
from ttczoo.data.recordings import (
    Recording,
    RecordingError,
    RecordingWriter,
    find_recordings,
    is_complete_recording,
    read_label_csv,
)


def test_roundtrip_reads_the_frames_and_labels(tmp_path):
    labels = np.array([0, 0, 1, 1, 0], dtype=np.uint8)
    path = write_tiny_recording(tmp_path / "rec", labels)
    rec = Recording(path)
    assert rec.cameras == ("left", "right") and rec.num_frames == 5 and rec.fps == 10.0
    np.testing.assert_array_equal(rec.labels, labels)
    np.testing.assert_allclose(rec.min_distance_m, [3.0, 3.0, 0.8, 0.8, 3.0])
    frames = rec.frames("left", [1, 3])
    assert frames.shape == (2, 16, 16, 3) and frames.dtype == np.uint8
    assert frames[0, 0, 0, 0] == 1 and frames[1, 0, 0, 0] == 3
    assert rec.frames("right", [3])[0, 0, 0, 0] == 252
    assert find_recordings(tmp_path) == [path]


def test_an_interrupted_write_leaves_nothing_that_looks_complete(tmp_path):
    with pytest.raises(RuntimeError):
        with RecordingWriter(tmp_path / "rec", num_frames=3, height=4, width=4) as w:
            w.write_frame("left", 0, np.zeros((4, 4, 3), np.uint8))
            raise RuntimeError("power cut")
    assert list(tmp_path.iterdir()) == []
    assert find_recordings(tmp_path) == []


def test_unwritten_frames_refuse_to_finish(tmp_path):
    with pytest.raises(RecordingError, match="frame 1"):
        with RecordingWriter(tmp_path / "rec", num_frames=2, height=4, width=4) as w:
            w.write_frame("left", 0, np.zeros((4, 4, 3), np.uint8))
            w.set_labels(np.zeros(2))
    assert not is_complete_recording(tmp_path / "rec")


def test_label_count_disagreeing_with_frames_names_the_recording(tmp_path):
    path = write_tiny_recording(tmp_path / "rec_07", np.zeros(6, dtype=np.uint8))
    lines = (path / "labels.csv").read_text().splitlines()
    (path / "labels.csv").write_text("\n".join(lines[:-2]) + "\n")
    with pytest.raises(RecordingError, match="rec_07.*4 frames.*6"):
        Recording(path)


def test_missing_frames_name_the_recording(tmp_path):
    path = write_tiny_recording(tmp_path / "rec_03", np.zeros(6, dtype=np.uint8))
    np.save(path / "right.npy", np.zeros((4, 16, 16, 3), np.uint8))
    with pytest.raises(RecordingError, match="rec_03.*right.npy.*missing frames"):
        Recording(path)


def test_truncated_frames_file_names_where_frames_stop(tmp_path):
    path = write_tiny_recording(tmp_path / "rec_05", np.zeros(6, dtype=np.uint8), stereo=False)
    data = (path / "left.npy").read_bytes()
    (path / "left.npy").write_bytes(data[: len(data) - 2 * 16 * 16 * 3])
    with pytest.raises(RecordingError, match="rec_05.*truncated.*frame 4"):
        Recording(path)


def test_bad_label_rows_name_the_line(tmp_path):
    path = write_tiny_recording(tmp_path / "rec", np.zeros(4, dtype=np.uint8))
    (path / "labels.csv").write_text("frame,near_collision\n0,0\n1,2\n2,0\n3,0\n")
    with pytest.raises(
        RecordingError, match=r"rec.labels\.csv line 3: near_collision must be 0 or 1"
    ):
        Recording(path)


def test_a_folder_without_meta_is_incomplete(tmp_path):
    path = write_tiny_recording(tmp_path / "rec", np.zeros(4, dtype=np.uint8))
    meta = json.loads((path / "meta.json").read_text())
    (path / "meta.json").unlink()
    assert not is_complete_recording(path)
    with pytest.raises(RecordingError, match="meta.json is missing"):
        Recording(path)
    (path / "meta.json").write_text(json.dumps(meta))
    assert is_complete_recording(path)


def test_frames_out_of_range_raise(tmp_path):
    rec = Recording(write_tiny_recording(tmp_path / "rec", np.zeros(4, dtype=np.uint8)))
    with pytest.raises(IndexError, match="outside 0..3"):
        rec.frames("left", [2, 4])
    with pytest.raises(KeyError, match="no camera"):
        rec.frames("middle", [0])


def test_writer_refuses_a_folder_without_a_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for path in (tmp_path / "cache" / "..", "..", "."):  # finishing would replace a parent
        with pytest.raises(ValueError, match="needs a name"):
            RecordingWriter(path, num_frames=1, height=2, width=2)


def test_labels_edited_in_a_spreadsheet_keep_reading(tmp_path):
    folder = tmp_path / "r"
    with RecordingWriter(folder, num_frames=3, height=2, width=2) as w:
        for i in range(3):
            w.write_frame("left", i, np.zeros((2, 2, 3), np.uint8))
        w.set_labels(np.array([0, 1, 1], np.uint8))
    labels = folder / "labels.csv"
    labels.write_bytes(labels.read_text().encode("utf-8-sig"))  # Excel's "CSV UTF-8"
    assert Recording(folder).labels.tolist() == [0, 1, 1]


# ------------------------------------------------------------- read_label_csv: the one reader


def test_label_csv_with_and_without_distances(tmp_path):
    path = tmp_path / "labels.csv"
    path.write_text("frame,near_collision,min_distance_m\n0,0,2.5\n1,1,\n2,1,0.8\n")
    labels, dists = read_label_csv(path)
    assert labels.dtype == np.uint8 and labels.tolist() == [0, 1, 1]
    assert dists.dtype == np.float32
    np.testing.assert_allclose(dists, [2.5, np.nan, 0.8])  # an empty distance is unknown
    path.write_text("frame,near_collision\n0,1\n")
    labels, dists = read_label_csv(path)
    assert labels.tolist() == [1] and dists is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("frame,near_collision\n0,0\n1,2\n", r"line 3: near_collision must be 0 or 1, got 2"),
        ("frame,near_collision\n0,0\n2,1\n", r"line 3: frame 2 out of order, expected frame 1"),
        ("frame,near_collision\n1,0\n", r"line 2: frame 1 out of order, expected frame 0"),
        ("frame,near_collision\n0,0\n1,yes\n", r"line 3: cannot read \{'frame': '1'"),
        ("frame,near_collision\n0\n", r"line 2: cannot read"),  # a short row
        ("frame,near_collision,min_distance_m\n0,0,far\n", r"line 2: cannot read"),
    ],
)
def test_a_bad_label_row_names_the_file_and_line(tmp_path, text, message):
    path = tmp_path / "x.csv"
    path.write_text(text)
    with pytest.raises(RecordingError, match=message) as info:
        read_label_csv(path)
    assert str(info.value).startswith(f"{path} line ")
    assert isinstance(info.value, ValueError)


def test_a_label_file_without_its_columns_or_missing(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("frame,collision\n0,0\n")
    with pytest.raises(RecordingError, match=r"x.csv: needs columns 'frame,near_collision', found"):
        read_label_csv(path)
    path.write_text("")
    with pytest.raises(RecordingError, match="needs columns"):
        read_label_csv(path)
    with pytest.raises(RecordingError, match=r"label file .*gone.csv is missing"):
        read_label_csv(tmp_path / "gone.csv")


def test_label_csv_with_a_byte_order_mark(tmp_path):
    path = tmp_path / "labels.csv"
    path.write_bytes("frame,near_collision\r\n0,0\r\n1,1\r\n".encode("utf-8-sig"))
    labels, dists = read_label_csv(path)
    assert labels.tolist() == [0, 1] and dists is None
