"""Recording folders: writing atomically, reading lazily, bad folders named; label CSVs."""

import errno
import json
import pickle
import re
import warnings

import numpy as np
import pytest

from tests.conftest import write_tiny_recording
from ttczoo.data.recordings import (
    Recording,
    RecordingError,
    RecordingWriteError,
    RecordingWriter,
    find_recordings,
    is_complete_recording,
    read_label_csv,
    remove_partial_recordings,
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


def _truncate(path, keep: int = 200) -> None:
    path.write_bytes(path.read_bytes()[:keep])


DAMAGE = {
    "meta.json is missing": lambda rec: (rec / "meta.json").unlink(),
    "meta.json is not valid JSON": lambda rec: _truncate(rec / "meta.json", 20),
    "meta.json has no num_frames": lambda rec: (rec / "meta.json").write_text(
        json.dumps({"format": "ttczoo-recording", "fps": 10})
    ),
    "labels.csv is missing": lambda rec: (rec / "labels.csv").unlink(),
    "left.npy is truncated": lambda rec: _truncate(rec / "left.npy"),
    "right.npy is missing (camera right)": lambda rec: (rec / "right.npy").unlink(),
}


@pytest.mark.parametrize("problem", DAMAGE)
def test_an_incomplete_recording_is_an_error_naming_it_and_what_it_lacks(tmp_path, problem):
    for r in range(3):
        write_tiny_recording(tmp_path / f"rec_{r}", np.zeros(4, dtype=np.uint8))
    DAMAGE[problem](tmp_path / "rec_1")
    message = rf"{tmp_path}: 1 incomplete recording folder\(s\): rec_1: {re.escape(problem)}"
    with pytest.raises(RecordingError, match=message) as info:
        find_recordings(tmp_path)  # not two recordings: the split of the others would change
    assert "interrupted write or copy" in info.value.hint
    assert not is_complete_recording(tmp_path / "rec_1")
    with pytest.raises(RecordingError, match=rf"recording {tmp_path / 'rec_1'} is incomplete"):
        find_recordings(tmp_path / "rec_1")  # the folder given is the recording


def test_other_folders_are_passed_over_and_temporary_ones_left_out_with_a_warning(tmp_path):
    rec = write_tiny_recording(tmp_path / "rec_0", np.zeros(4, dtype=np.uint8))
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "errors.png").write_bytes(b"")
    partial = tmp_path / "rec_1.partial-0badf00d"
    partial.mkdir()
    (partial / "left.npy").write_bytes(b"")
    with pytest.warns(UserWarning, match=r"left out 1 temporary folder.*rec_1\.partial-0badf00d"):
        assert find_recordings(tmp_path) == [rec]
    assert remove_partial_recordings(tmp_path) == [partial]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert find_recordings(tmp_path) == [rec]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plots", "rec_0"]


def test_a_binary_label_file_names_the_file(tmp_path):
    path = write_tiny_recording(tmp_path / "rec_2", np.zeros(4, dtype=np.uint8))
    (path / "labels.csv").write_bytes(bytes(range(256)))
    match = r"rec_2.labels\.csv: not a text CSV \(byte 128 is not UTF-8 text\)"
    with pytest.raises(RecordingError, match=match) as info:
        Recording(path)
    assert "frame,near_collision" in info.value.hint


def test_a_data_errors_hint_survives_pickling():  # an error raised in a worker process
    error = pickle.loads(pickle.dumps(RecordingError("rec_3: meta.json is missing", hint="redo")))
    assert str(error) == "rec_3: meta.json is missing" and error.hint == "redo"


@pytest.mark.parametrize(
    ("failing", "step"),
    [
        ("os.posix_fallocate", "allocating left.npy"),  # a full disk found before any frame
        ("ttczoo.data.recordings._write_labels", "writing labels.csv"),
        ("numpy.savez_compressed", "writing ground_truth.npz"),
    ],
)
def test_a_full_disk_keeps_the_recording_there_and_names_the_step(
    tmp_path, monkeypatch, failing, step
):
    path = write_tiny_recording(tmp_path / "rec", np.array([0, 1, 1, 0], np.uint8))
    before = {f.name: f.read_bytes() for f in path.iterdir()}

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    if failing == "os.posix_fallocate" and not hasattr(__import__("os"), "posix_fallocate"):
        pytest.skip("no posix_fallocate here: frames are written as they come")
    monkeypatch.setattr(failing, full_disk)
    message = (
        rf"recording .*rec: {step}.* failed: No space left on device; nothing of it was "
        r"written \(the recording already there is kept\)"
    )
    with pytest.raises(RecordingWriteError, match=message) as info:
        with RecordingWriter(path, num_frames=2, height=4, width=4) as w:
            for i in range(2):
                w.write_frame("left", i, np.full((4, 4, 3), 9, np.uint8))
            w.set_labels(np.zeros(2))
            w.set_ground_truth(distance_m=np.ones(2))
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]
    assert {f.name: f.read_bytes() for f in path.iterdir()} == before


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
