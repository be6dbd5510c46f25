"""The paper's .h5 window files: checking a file, reading windows' frames lazily (H5Frames)."""

from __future__ import annotations

import pickle

import h5py
import numpy as np
import pytest
import torch

from tests.data.helpers import write_h5
from ttczoo.data.dataset import ClipDataset
from ttczoo.data.h5 import H5FormatError, H5Frames, read_h5_info
from ttczoo.data.transforms import train_transform
from ttczoo.data.windows import WindowIndex


@pytest.fixture
def h5_file(tmp_path):
    return write_h5(tmp_path / "6ImageTest.h5")


def open_files() -> int:
    return h5py.h5f.get_obj_count(h5py.h5f.OBJ_ALL, h5py.h5f.OBJ_FILE)


def windows_of(path, num_frames: int, file: int = 0) -> WindowIndex:
    """Every window of one file, as H5Windows indexes them (recording = the file's position)."""
    info = read_h5_info(path)
    n = info.num_windows
    return WindowIndex(np.full(n, file), np.arange(n), info.labels, num_frames, 1)


def dataset(path, num_frames: int, *, channel_order="rgb", **kwargs) -> ClipDataset:
    reader = H5Frames([path], channel_order=channel_order)
    return ClipDataset(reader, windows_of(path, num_frames), **kwargs)


def test_info_reads_shapes_labels_and_scalars_not_pixels(h5_file):
    info = read_h5_info(h5_file)
    assert (info.num_windows, info.frames_per_window, info.height, info.width) == (12, 6, 16, 16)
    assert info.path == h5_file and info.labels.dtype == np.float32
    np.testing.assert_allclose(info.labels, np.round(np.linspace(0.1, 6.0, 12), 1), rtol=1e-6)
    assert info.mean == pytest.approx(2.5) and info.variance == pytest.approx(1.44)


def test_labels_as_a_matlab_column_and_no_scalars(tmp_path):
    path = write_h5(tmp_path / "col.h5", labels=np.arange(12.0)[:, None], mean=None, variance=None)
    info = read_h5_info(path)
    assert info.labels.tolist() == list(range(12))
    assert info.mean is None and info.variance is None


def test_items_have_the_clip_dataset_format_and_the_newest_frames(h5_file):
    ds = dataset(h5_file, 4)
    assert len(ds) == 12
    item = ds[5]
    assert item["clip"].dtype == torch.uint8 and item["clip"].shape == (4, 3, 16, 16)
    assert item["clip"][:, 1, 5, 5].tolist() == [2, 3, 4, 5]  # frames F-4 … F-1, oldest first
    assert set(item["clip"][:, 0, 5, 5].tolist()) == {5}  # window 5's frames
    assert float(item["ttc_s"]) == pytest.approx(read_h5_info(h5_file).labels[5])
    assert int(item["end_frame"]) == 5 and int(item["recording"]) == 0
    assert int(item["camera"]) == 0


def test_the_reader_knows_one_camera_and_the_file_by_position(tmp_path):
    a = write_h5(tmp_path / "a.h5", num_windows=3)
    b = write_h5(tmp_path / "b.h5", num_windows=5, frames=2)
    reader = H5Frames([a, b])
    assert reader.cameras(0) == reader.cameras(1) == ("left",)
    frames = reader.read(windows_of(b, 2, file=1), 4, "left")
    assert frames.shape == (2, 16, 16, 3) and set(frames[..., 0].ravel()) == {4, 255}
    # Asking for the right camera of an .h5 source gives left samples only.
    both = ClipDataset(reader, windows_of(a, 1), cameras=("left", "right"))
    assert len(both) == 3 and {int(both[i]["camera"]) for i in range(3)} == {0}
    reader.close()


def test_resize_and_channel_order(h5_file):
    assert dataset(h5_file, 2, image_size=8)[0]["clip"].shape == (2, 3, 8, 8)
    assert dataset(h5_file, 2)[0]["clip"].shape == (2, 3, 16, 16)  # stored size by default
    rgb = dataset(h5_file, 1)[3]["clip"]
    bgr = dataset(h5_file, 1, channel_order="bgr")[3]["clip"]
    assert int(rgb[0, 2, 5, 5]) == 250 and int(bgr[0, 0, 5, 5]) == 250
    torch.testing.assert_close(bgr, rgb.flip(1))
    with pytest.raises(ValueError, match="channel_order must be 'rgb' or 'bgr', got 'gbr'"):
        H5Frames([h5_file], channel_order="gbr")


def test_training_flip(h5_file):
    plain = dataset(h5_file, 3)[2]["clip"]
    flipped = dataset(h5_file, 3, transform=train_transform(1.0))[2]["clip"]
    torch.testing.assert_close(flipped, plain.flip(-1))
    assert (flipped[..., -1] == 255).all() and not (flipped[..., 0] == 255).all()


def test_construction_and_pickling_open_no_file_and_reads_are_per_window(h5_file, monkeypatch):
    before = open_files()
    reader = H5Frames([h5_file])
    ds = ClipDataset(reader, windows_of(h5_file, 3))
    copy = pickle.loads(pickle.dumps(ds))
    assert open_files() == before and reader._files == {} and copy.reader._files == {}
    keys = []
    real = H5Frames._rgb

    class Recorder:
        def __init__(self, rgb):
            self.rgb, self.shape = rgb, rgb.shape

        def __getitem__(self, key):
            keys.append(key)
            return self.rgb[key]

    monkeypatch.setattr(H5Frames, "_rgb", lambda self, file: Recorder(real(self, file)))
    for i in range(len(ds)):
        ds[i]
    assert open_files() == before + 1  # one handle, kept for the next reads
    assert len(keys) == 12 and all(isinstance(k[0], int) and k[1] == slice(3, None) for k in keys)
    assert pickle.loads(pickle.dumps(ds)).reader._files == {}  # an open handle never travels
    reader.close()
    assert open_files() == before


def test_loader_workers_open_their_own_handle(h5_file):
    ds = dataset(h5_file, 2)
    ds[0]  # the main process has a handle before the workers fork
    loader = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2)
    ends = torch.cat([b["end_frame"] for b in loader])
    assert ends.tolist() == list(range(12))
    ds.reader.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"labels": np.ones(11)}, r"rgb holds 12 windows but labels has 11"),
        ({"rgb": np.zeros((12, 6, 16, 16, 3), np.float32)}, r"rgb is float32, expected uint8"),
        ({"rgb": np.zeros((12, 16, 16, 3), np.uint8)}, r"rgb has shape \(12, 16, 16, 3\)"),
        ({"rgb": np.zeros((0, 6, 16, 16, 3), np.uint8), "labels": []}, r"rgb holds no windows"),
        ({"labels": np.ones((12, 2))}, r"labels have shape \(12, 2\), expected \(N,\)"),
        ({"skip": ("rgb",)}, r"missing dataset\(s\) \['rgb'\]; found keys \['Mean', 'Variance'"),
        ({"variance": None, "mean": [1.0, 2.0]}, r"Mean should be a scalar, found shape \(2,\)"),
    ],
)
def test_bad_files_fail_naming_the_file(tmp_path, kwargs, message):
    path = write_h5(tmp_path / "bad.h5", **kwargs)
    with pytest.raises(H5FormatError, match=message) as info:
        read_h5_info(path)
    assert "bad.h5" in str(info.value)


def test_a_file_that_is_not_hdf5_or_missing(tmp_path):
    path = tmp_path / "junk.h5"
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(H5FormatError, match="junk.h5: not a readable HDF5 file"):
        read_h5_info(path)
    with pytest.raises(FileNotFoundError, match="gone.h5 does not exist"):
        read_h5_info(tmp_path / "gone.h5")
    assert issubclass(H5FormatError, ValueError)
