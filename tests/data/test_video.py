"""Videos and image folders: ingestion into the cache, fps resampling, labels, truncation."""

from __future__ import annotations

import builtins
import errno

import cv2
import numpy as np
import pytest

import ttczoo.data.video as video_module
from tests.data.helpers import stamps, write_images, write_labels, write_video
from ttczoo.data.recordings import Recording, RecordingWriteError
from ttczoo.data.video import (
    VideoDecodeError,
    find_video_sources,
    ingest_video,
    ingest_videos,
    is_labelled,
)


def _cache_files() -> list:
    from ttczoo.cache import ttczoo_home

    root = ttczoo_home() / "videos"
    return list(root.rglob("*")) if root.exists() else []


def test_a_30_fps_mp4_becomes_10_fps_with_its_labels(tmp_path):
    video = write_video(tmp_path / "walk.mp4", 90, fps=30.0)
    labels = np.zeros(90, dtype=np.uint8)
    labels[46:60] = 1  # source frames 46 … 59: output frames 16 … 19 (sources 48 … 57)
    write_labels(tmp_path / "walk.csv", labels)
    path = ingest_video(video, fps=10.0, store_size=32)
    recording = Recording(path)
    assert recording.name == "walk" and recording.num_frames == 30 and recording.fps == 10.0
    assert stamps(path) == [3 * j for j in range(30)]
    assert np.flatnonzero(recording.labels).tolist() == [16, 17, 18, 19]
    extra = recording.meta["extra"]
    assert extra["labelled"] and extra["source_fps"] == 30.0 and extra["source_frames"] == 90
    assert is_labelled(recording)


def test_an_avi_without_labels_is_unlabelled(tmp_path):
    path = ingest_video(write_video(tmp_path / "clip.avi", 25, fps=10.0), store_size=16)
    recording = Recording(path)
    assert recording.num_frames == 25 and not recording.labels.any()
    assert recording.meta["extra"]["labelled"] is False and not is_labelled(recording)
    assert stamps(path) == list(range(25))


@pytest.mark.parametrize(
    ("name", "fourcc"), [("x.avi", "XVID"), ("x.mkv", "XVID"), ("x.mov", "mp4v")]
)
def test_other_containers_and_codecs(tmp_path, name, fourcc):
    video = write_video(tmp_path / name, 20, fps=20.0, fourcc=fourcc)
    assert stamps(ingest_video(video, store_size=32)) == list(range(0, 20, 2))


def test_ingestion_is_cached_on_size_mtime_and_parameters(tmp_path, monkeypatch):
    video = write_video(tmp_path / "a.avi", 12, fps=10.0)
    first = ingest_video(video, store_size=16)
    import ttczoo.data.video as video_module

    def no_decode(*args):
        raise AssertionError("decoded again")

    monkeypatch.setattr(video_module, "_decode", no_decode)
    assert ingest_video(video, store_size=16) == first
    monkeypatch.undo()
    assert ingest_video(video, store_size=24) != first
    write_video(video, 14, fps=10.0)  # rewritten: new size and mtime
    assert Recording(ingest_video(video, store_size=16)).num_frames == 14


def test_image_folders_sort_naturally_and_take_their_fps(tmp_path):
    folder = write_images(tmp_path / "seq", 12)
    labels = np.zeros(12, dtype=np.uint8)
    labels[10] = 1
    write_labels(folder / "labels.csv", labels)
    path = ingest_video(folder, store_size=32)  # default 10 fps: every image
    assert stamps(path) == list(range(12))
    assert np.flatnonzero(Recording(path).labels).tolist() == [10]
    half = ingest_video(folder, store_size=32, source_fps=20.0)
    assert stamps(half) == list(range(0, 12, 2))
    assert np.flatnonzero(Recording(half).labels).tolist() == [5]


def test_a_folder_of_sources(tmp_path):
    write_video(tmp_path / "b.mp4", 10, fps=10.0)
    write_video(tmp_path / "a.avi", 10, fps=10.0)
    write_images(tmp_path / "c_images", 5, suffix=".jpg")
    (tmp_path / "notes.txt").write_text("not a video")
    sources = find_video_sources(tmp_path)
    assert [s.name for s in sources] == ["a", "b", "c_images"]
    assert [Recording(p).num_frames for p in ingest_videos(tmp_path, store_size=16)] == [10, 10, 5]
    write_video(tmp_path / "a.mp4", 3, fps=10.0)
    with pytest.raises(ValueError, match="share the name 'a'"):
        find_video_sources(tmp_path)


def test_a_truncated_avi_names_the_file_and_frame_and_can_keep_its_prefix(tmp_path):
    video = write_video(tmp_path / "cut.avi", 40, fps=10.0)
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoDecodeError, match=r"cut.avi: decoding stopped at frame \d+") as info:
        ingest_video(video, store_size=16)
    assert "of the 40 the container declares" in str(info.value)
    assert "allow_truncated" in info.value.hint
    assert not _cache_files(), "no spool, recording or empty folder left"
    with pytest.warns(UserWarning, match=r"cut.avi: decoding stopped at frame \d+"):
        path = ingest_video(video, store_size=16, allow_truncated=True)
    kept = stamps(path)
    assert 5 < len(kept) < 40 and kept == list(range(len(kept)))


def test_a_truncated_mp4_cannot_be_opened(tmp_path):
    video = write_video(tmp_path / "cut.mp4", 40, fps=10.0)
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoDecodeError, match=r"cut.mp4.*stopped at frame 0"):
        ingest_video(video, store_size=16, allow_truncated=True)
    assert not _cache_files(), "nothing half-written in the cache"


def test_an_undecodable_image_names_it(tmp_path):
    folder = write_images(tmp_path / "seq", 6)
    (folder / "4.png").write_bytes(b"broken")
    with pytest.raises(VideoDecodeError, match=r"image 4.png \(frame 3\)"):
        ingest_video(folder, store_size=16)
    with pytest.warns(UserWarning, match=r"keeping the 3 decoded frames"):
        path = ingest_video(folder, store_size=16, allow_truncated=True)
    assert stamps(path) == [0, 1, 2]


def test_labels_that_disagree_with_the_frames(tmp_path):
    video = write_video(tmp_path / "v.avi", 20, fps=10.0)
    write_labels(tmp_path / "v.csv", np.zeros(18))
    with pytest.raises(ValueError, match=r"v.csv: 18 labelled frames but .*v.avi has 20 decoded"):
        ingest_video(video, store_size=16)


def test_a_malformed_label_csv_beside_a_video_names_its_line(tmp_path):
    video = write_video(tmp_path / "x.avi", 3, fps=10.0)
    (tmp_path / "x.csv").write_text("frame,near_collision\n0,0\n1,2\n2,0\n")
    with pytest.raises(ValueError, match=r"x.csv line 3: near_collision must be 0 or 1"):
        ingest_video(video, store_size=16)
    assert not [p for p in _cache_files() if p.is_file()], "nothing left in the cache"


@pytest.mark.parametrize("given", [".", ".."])
def test_a_relative_folder_keeps_its_name_and_never_replaces_the_cache(
    tmp_path, monkeypatch, given
):
    seq = tmp_path / "seq"
    (seq / "sub").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(seq / f"{i}.png"), np.full((16, 16, 3), 50 * i, np.uint8))
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "keep.txt").write_text("another recording's data")
    monkeypatch.chdir(seq if given == "." else seq / "sub")
    (source,) = find_video_sources(given)
    assert source.name == "seq" and source.path == seq
    out = ingest_video(source, fps=10, store_size=8, root=cache)
    assert Recording(out).name == "seq" and out.parent.parent == cache
    assert (cache / "keep.txt").read_text() == "another recording's data"


def test_every_source_is_checked_before_the_first_is_decoded(tmp_path):
    write_video(tmp_path / "a.avi", 20, fps=10.0)
    (tmp_path / "b.mp4").write_text("not a video")
    with pytest.raises(VideoDecodeError, match=r"b\.mp4: OpenCV cannot open it") as info:
        ingest_videos(tmp_path, store_size=16)
    assert "re-encode" in info.value.hint
    assert not _cache_files(), "a.avi was not decoded before b.mp4 was found broken"


def test_what_a_killed_ingestion_left_is_removed_by_the_next(tmp_path):
    from ttczoo.cache import ttczoo_home

    cache = ttczoo_home() / "videos"
    (cache / "0123456789abcdef" / "walk.partial-0badf00d").mkdir(parents=True)
    (cache / "fedcba9876543210").mkdir()
    (cache / ".spool-0badf00d.u8").write_bytes(b"frames")
    path = ingest_video(write_video(tmp_path / "v.avi", 10, fps=10.0), store_size=16)
    assert list(cache.iterdir()) == [path.parent] and list(path.parent.iterdir()) == [path]


class _FullDisk:
    """A file whose writes fail as on a full disk."""

    def __init__(self, file) -> None:
        self.file = file

    def write(self, data) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()


def test_a_full_disk_while_decoding_names_the_video_and_leaves_nothing(tmp_path, monkeypatch):
    video = write_video(tmp_path / "v.avi", 10, fps=10.0)

    def opener(path, mode="r", *args, **kwargs):
        file = builtins.open(path, mode, *args, **kwargs)
        return _FullDisk(file) if ".spool-" in str(path) else file

    monkeypatch.setattr(video_module, "open", opener, raising=False)
    match = r"v\.avi: writing its decoded frames to .*\.spool-.* failed: No space left on device"
    with pytest.raises(RecordingWriteError, match=match) as info:
        ingest_video(video, store_size=16)
    assert info.value.errno == errno.ENOSPC
    assert not _cache_files()


def test_a_full_disk_while_writing_the_recording_leaves_no_folder(tmp_path, monkeypatch):
    import ttczoo.data.recordings as recordings

    def full_disk(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recordings, "_write_labels", full_disk)
    with pytest.raises(RecordingWriteError, match=r"v: writing labels\.csv failed: No space"):
        ingest_video(write_video(tmp_path / "v.avi", 10, fps=10.0), store_size=16)
    assert not _cache_files(), "no spool, no temporary recording, no empty key folder"
