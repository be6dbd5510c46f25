"""The paper's .h5 windows: items, laziness, bad files, the data module and `test` via the CLI."""

from __future__ import annotations

import pickle

import h5py
import numpy as np
import pytest
import torch

from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.h5 import H5ClipDataset, H5FormatError, read_h5_windows
from ttczoo.data.transforms import train_transform


def write_h5(
    path,
    num_windows: int = 12,
    frames: int = 6,
    size: int = 16,
    *,
    mean: float | None = 2.5,
    variance: float | None = 1.44,
    labels=None,
    rgb=None,
    skip: tuple[str, ...] = (),
):
    """Window i, frame k is filled with (i, k, 250); column 0 of every frame is 255 (for flips)."""
    if rgb is None:
        rgb = np.zeros((num_windows, frames, size, size, 3), dtype=np.uint8)
        rgb[..., 0] = np.arange(num_windows)[:, None, None, None]
        rgb[..., 1] = np.arange(frames)[None, :, None, None]
        rgb[..., 2] = 250
        rgb[:, :, :, 0, :] = 255
    if labels is None:
        labels = np.round(np.linspace(0.1, 6.0, num_windows), 1)
    with h5py.File(path, "w") as f:
        if "rgb" not in skip:
            chunks = (1, *rgb.shape[1:]) if rgb.ndim == 5 and len(rgb) else None
            f.create_dataset("rgb", data=rgb, chunks=chunks)
        if "labels" not in skip:
            f.create_dataset("labels", data=np.asarray(labels, dtype=np.float64))
        if mean is not None:
            f.create_dataset("Mean", data=np.float64(mean))
        if variance is not None:
            f.create_dataset("Variance", data=np.array([[variance]]))  # MATLAB-style 1x1
    return path


@pytest.fixture
def h5_file(tmp_path):
    return write_h5(tmp_path / "6ImageTest.h5")


def open_files() -> int:
    return h5py.h5f.get_obj_count(h5py.h5f.OBJ_ALL, h5py.h5f.OBJ_FILE)


def test_items_have_the_clip_dataset_format_and_the_newest_frames(h5_file):
    ds = H5ClipDataset(h5_file, num_frames=4)
    assert len(ds) == 12
    item = ds[5]
    assert item["clip"].dtype == torch.uint8 and item["clip"].shape == (4, 3, 16, 16)
    assert item["clip"][:, 1, 5, 5].tolist() == [2, 3, 4, 5]  # frames F-4 … F-1, oldest first
    assert set(item["clip"][:, 0, 5, 5].tolist()) == {5}
    assert float(item["ttc_s"]) == pytest.approx(read_h5_windows(h5_file).labels[5])
    assert int(item["end_frame"]) == 5 and int(item["recording"]) == -1
    assert int(item["camera"]) == 0


def test_more_frames_than_stored_is_an_error(h5_file):
    with pytest.raises(ValueError, match=r"num_frames=7 but the file stores 6 frame"):
        H5ClipDataset(h5_file, num_frames=7)


def test_resize_and_channel_order(h5_file):
    assert H5ClipDataset(h5_file, num_frames=2, image_size=8)[0]["clip"].shape == (2, 3, 8, 8)
    rgb = H5ClipDataset(h5_file, num_frames=1)[3]["clip"]
    bgr = H5ClipDataset(h5_file, num_frames=1, channel_order="bgr")[3]["clip"]
    assert int(rgb[0, 2, 5, 5]) == 250 and int(bgr[0, 0, 5, 5]) == 250
    torch.testing.assert_close(bgr, rgb.flip(1))
    with pytest.raises(ValueError, match="channel_order"):
        H5ClipDataset(h5_file, num_frames=1, channel_order="gbr")


def test_training_flip(h5_file):
    plain = H5ClipDataset(h5_file, num_frames=3)[2]["clip"]
    flipped = H5ClipDataset(h5_file, num_frames=3, transform=train_transform(1.0))[2]["clip"]
    torch.testing.assert_close(flipped, plain.flip(-1))
    assert (flipped[..., -1] == 255).all() and not (flipped[..., 0] == 255).all()


def test_construction_and_pickling_open_no_file_and_reads_are_per_window(h5_file, monkeypatch):
    before = open_files()
    ds = H5ClipDataset(h5_file, num_frames=3)
    copy = pickle.loads(pickle.dumps(ds))
    assert open_files() == before and ds._file is None and copy._file is None
    keys = []
    real = H5ClipDataset._rgb

    class Recorder:
        def __init__(self, dataset):
            self.dataset = dataset

        def __getitem__(self, key):
            keys.append(key)
            return self.dataset[key]

    monkeypatch.setattr(H5ClipDataset, "_rgb", lambda self: Recorder(real(self)))
    for i in range(len(ds)):
        ds[i]
    assert open_files() == before + 1  # one handle, kept for the next reads
    assert all(isinstance(k[0], int) and k[1] == slice(3, None) for k in keys)
    assert pickle.loads(pickle.dumps(ds))._file is None  # an open handle never travels
    ds.close()
    assert open_files() == before


def test_loader_workers_open_their_own_handle(h5_file):
    ds = H5ClipDataset(h5_file, num_frames=2)
    ds[0]  # the main process has a handle before the workers fork
    loader = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2)
    ends = torch.cat([b["end_frame"] for b in loader])
    assert ends.tolist() == list(range(12))
    ds.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"labels": np.ones(11)}, r"rgb holds 12 windows but labels has 11"),
        ({"rgb": np.zeros((12, 6, 16, 16, 3), np.float32)}, r"rgb is float32, expected uint8"),
        ({"rgb": np.zeros((12, 16, 16, 3), np.uint8)}, r"rgb has shape \(12, 16, 16, 3\)"),
        ({"labels": np.ones((12, 2))}, r"labels have shape \(12, 2\), expected \(N,\)"),
        ({"skip": ("rgb",)}, r"missing dataset\(s\) \['rgb'\]; found keys \['Mean', 'Variance'"),
    ],
)
def test_bad_files_fail_naming_the_file(tmp_path, kwargs, message):
    path = write_h5(tmp_path / "bad.h5", **kwargs)
    with pytest.raises(H5FormatError, match=message) as info:
        read_h5_windows(path)
    assert "bad.h5" in str(info.value)


def test_a_file_that_is_not_hdf5(tmp_path):
    path = tmp_path / "junk.h5"
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(H5FormatError, match="junk.h5: not a readable HDF5 file"):
        read_h5_windows(path)


def test_test_split_from_a_test_file_only(h5_file):
    data = ClipDataModule(h5_files={"test": str(h5_file)}, num_frames=6, image_size=16)
    assert data.target_mean == pytest.approx(2.5)  # the file's Mean: no training file
    assert data.target_std == pytest.approx(1.2)
    data.setup("test")
    batch = next(iter(data.test_dataloader()))
    assert batch["clip"].shape == (12, 6, 3, 16, 16)
    assert data.recording_names() == ["6ImageTest"]
    assert (batch["recording"] == 0).all()
    with pytest.raises(ValueError, match="no .h5 file for the train split"):
        data.dataset("train")


def test_validation_is_carved_from_train_by_window(tmp_path):
    path = write_h5(tmp_path / "train.h5", num_windows=40)
    kwargs = dict(h5_files={"train": str(path)}, num_frames=2, image_size=16, val_fraction=0.25)
    data = ClipDataModule(**kwargs)
    train, val = data.windows("train").end_frame, data.windows("val").end_frame
    assert len(val) == 10 and len(train) == 30
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(40))
    again = ClipDataModule(**kwargs)
    assert again.windows("val").end_frame.tolist() == val.tolist()
    other = ClipDataModule(**kwargs, split_seed=1)
    assert other.windows("val").end_frame.tolist() != val.tolist()
    labels = read_h5_windows(path).labels
    assert data.target_mean == pytest.approx(float(labels[train].mean()))
    assert data.target_std == pytest.approx(float(labels[train].std()))
    from_file = ClipDataModule(**kwargs, target_mean_from_file=True)
    assert from_file.target_mean == pytest.approx(2.5)
    assert from_file.target_std == pytest.approx(1.2)
    assert data.split_names()["val"] == ["train (25% of windows)"]
    training = data.dataset("train")
    assert len(training) == 30 and training.transform is not None
    assert data.dataset("val").transform is None


@pytest.mark.parametrize("val_fraction", [-0.2, 1.0])
def test_a_held_out_share_outside_0_1_is_refused(tmp_path, val_fraction):
    path = write_h5(tmp_path / "train.h5", num_windows=10)
    with pytest.raises(ValueError, match=r"val_fraction .* must be in \[0, 1\)"):
        ClipDataModule(h5_files={"train": str(path)}, num_frames=2, val_fraction=val_fraction)


def test_train_val_test_files(tmp_path):
    files = {
        s: str(write_h5(tmp_path / f"{s}.h5", num_windows=n))
        for s, n in [("train", 20), ("val", 8), ("test", 6)]
    }
    data = ClipDataModule(h5_files=files, num_frames=3, image_size=16, window_step=2)
    assert len(data.windows("train")) == 10 and len(data.windows("val")) == 8
    assert data.recording_names() == ["train", "val", "test"]
    assert int(data.dataset("test")[0]["recording"]) == 2


def test_missing_mean_when_asked_for(tmp_path):
    path = write_h5(tmp_path / "nomean.h5", mean=None)
    data = ClipDataModule(h5_files={"train": str(path)}, target_mean_from_file=True)
    with pytest.raises(H5FormatError, match="nomean.h5: no Mean scalar"):
        _ = data.target_mean


def test_cli_test_on_a_tiny_h5(h5_file, tmp_path, monkeypatch, capsys):
    from tests.test_cli import TINY
    from ttczoo.cli import main

    monkeypatch.chdir(tmp_path)
    main(
        [
            "test",
            "--data.h5_files",
            f"{{test: {h5_file}}}",
            *TINY,
            "--data.h5_channel_order",
            "bgr",
            "--trainer.logger",
            "false",
        ]
    )
    out = capsys.readouterr().out
    assert "MAE ± std" in out and "5-6" in out
