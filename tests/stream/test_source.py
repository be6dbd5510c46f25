"""Sources: videos, image folders, cameras and URLs open with their timestamps or fail with one
message naming them; the resampler keeps frames by time."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from tests.data.helpers import read_stamp, write_images, write_video
from ttczoo.stream.source import Resampler, SourceBroken, SourceError, open_source


def kept(times, fps=10.0, source_fps=None) -> list[int]:
    """Indices of the frames a resampler keeps (a repeated frame counted once per tick)."""
    r = Resampler(fps, source_fps)
    return [i for i, t in enumerate(times) for _ in range(r.ticks(t))]


def ingest_picks(count: int, source_fps: float, fps: float = 10.0) -> list[int]:
    """The source frames video ingestion keeps: output frame j takes floor(j * ratio)."""
    ratio, picks, j = source_fps / fps, [], 0
    while (i := int(np.floor(j * ratio + 1e-6))) < count:
        picks.append(i)
        j += 1
    return picks


def test_a_30fps_video_keeps_every_third_frame_by_its_timestamps(tmp_path):
    video = write_video(tmp_path / "walk.mp4", 30, fps=30.0)
    with open_source(video) as source:
        assert (source.fps, source.frame_count, source.live) == (30.0, 30, False)
        assert source.size == (64, 32)
        frames = list(source)
    assert [f.index for f in frames] == list(range(30))
    assert [read_stamp(f.rgb) for f in frames] == list(range(30)), "RGB frames in order"
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(30) / 30.0, atol=1e-6)
    assert kept([f.time_s for f in frames], source_fps=30.0) == list(range(0, 30, 3))


@pytest.mark.parametrize("source_fps", [30.0, 29.97, 25.0, 15.0, 12.5, 10.0, 7.0, 5.0])
def test_the_resampler_keeps_the_frames_ingestion_keeps(source_fps):
    times = np.arange(120) / source_fps
    expected = ingest_picks(120, source_fps)
    assert kept(times, source_fps=source_fps) == expected
    # A source that declares no rate (a live one): the gap between frames stands in for it,
    # from the second frame on (the first covers one tick; the second takes any it left).
    unknown = kept(times)
    assert len(unknown) == len(expected) and unknown[3:] == expected[3:]


def test_resampling_follows_timestamps_not_frame_counts():
    # A variable-rate source: a burst, then a gap of 0.35 s. Each frame stands for the ticks
    # until the next one; the frame after the gap takes the ticks the gap skipped past.
    times = [0.0, 0.02, 0.04, 0.1, 0.12, 0.2, 0.55, 0.6]
    assert kept(times) == [0, 3, 5, 6, 6, 6, 7]
    with pytest.raises(ValueError, match="fps must be positive"):
        Resampler(0)


def test_an_image_folder_is_read_in_natural_order_at_its_given_rate(tmp_path):
    folder = write_images(tmp_path / "seq", 12)
    with open_source(folder, source_fps=5.0) as source:
        frames = list(source)
        assert source.fps == 5.0 and source.frame_count == 12
    assert [read_stamp(f.rgb) for f in frames] == list(range(12))
    assert frames[3].time_s == pytest.approx(0.6)


def test_a_broken_image_stops_with_its_frame(tmp_path):
    folder = write_images(tmp_path / "seq", 6)
    (folder / "4.png").write_bytes(b"broken")
    with open_source(folder) as source:
        seen = []
        with pytest.raises(SourceBroken, match=r"4.png: cannot be decoded \(frame 3") as info:
            for frame in source:
                seen.append(frame.index)
    assert seen == [0, 1, 2] and info.value.frame == 3


def test_a_truncated_video_stops_with_the_frame_where_it_broke(tmp_path):
    video = write_video(tmp_path / "cut.avi", 40, fps=10.0)
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    with open_source(video) as source:
        seen = 0
        with pytest.raises(SourceBroken, match=r"cut.avi: decoding stopped at frame \d+ of the 40"):
            for _ in source:
                seen += 1
    assert 5 < seen < 40


def text_file(path):
    path.write_text("not a video")
    return path


def folder(path):
    path.mkdir()
    return path


@pytest.mark.parametrize(
    "make, says",
    [
        (lambda p: p / "missing.mp4", "no such file or folder"),
        (lambda p: text_file(p / "notes.mp4"), "OpenCV cannot open it"),
        (lambda p: folder(p / "empty"), "no images in the folder"),
        (lambda p: "9", "camera 9: no camera at that index"),
        (lambda p: "rtsp://127.0.0.1:9/none", "could not be opened"),
    ],
)
def test_a_source_that_cannot_be_opened_is_one_message_naming_it(tmp_path, make, says):
    source = make(tmp_path)
    with pytest.raises(SourceError, match=says) as info:
        open_source(source, timeout_s=2.0)
    assert str(source) in str(info.value)


def test_a_stream_that_never_answers_times_out():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held = []
    threading.Thread(target=lambda: held.append(server.accept()), daemon=True).start()
    url = f"http://127.0.0.1:{server.getsockname()[1]}/live.mjpg"
    started = time.monotonic()
    try:
        with pytest.raises(SourceError, match="no answer within 1 s"):
            open_source(url, timeout_s=1.0)
    finally:
        server.close()
    assert time.monotonic() - started < 15
