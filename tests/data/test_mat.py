"""Raw .mat recordings: v5 and v7.3 round trips, lazy reading, bad files."""

from __future__ import annotations

import time

import h5py
import numpy as np
import pytest
import scipy.io

from ttczoo.data.mat import RawDataError, RawRecording, write_raw_mat


def _frames(num, h=6, w=8, seed=0):
    rng = np.random.default_rng(seed)
    left = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(num)]
    right = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(num)]
    clouds = [rng.normal(size=(int(rng.integers(0, 20)), 4)) for _ in range(num)]
    if num > 1:
        clouds[1] = np.zeros((0, 3))
    return left, right, clouds


@pytest.mark.parametrize("version", ["5", "7.3"])
@pytest.mark.parametrize("num", [1, 4])
def test_round_trip(tmp_path, version, num):
    left, right, clouds = _frames(num)
    clouds[0] = np.zeros((0, 3))
    path = tmp_path / "rec.mat"
    write_raw_mat(path, left, right, clouds, version=version)
    with RawRecording(path) as rec:
        assert rec.version == version and rec.num_frames == num and rec.has_right
        for i in range(num):
            np.testing.assert_array_equal(rec.left(i), left[i])
            np.testing.assert_array_equal(rec.right(i), right[i])
            cloud = rec.cloud(i)
            assert cloud.ndim == 2 and cloud.shape[1] >= 3 and cloud.dtype == np.float64
            if len(clouds[i]):
                np.testing.assert_array_equal(cloud, clouds[i])
            else:
                assert cloud.shape[0] == 0
        assert rec.cloud(0).shape[0] == 0


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_without_right(tmp_path, version):
    left, _, clouds = _frames(2)
    write_raw_mat(tmp_path / "r.mat", left, None, clouds, version=version)
    with RawRecording(tmp_path / "r.mat") as rec:
        assert not rec.has_right and rec.right(0) is None


def test_v73_is_matlab_layout(tmp_path):
    """Cells of object references, MATLAB_class attributes, column-major images, the header."""
    left, right, clouds = _frames(2, h=6, w=8)
    path = tmp_path / "rec.mat"
    write_raw_mat(path, left, right, clouds, version="7.3")
    with h5py.File(path, "r") as f:
        cell = f["left_imgs"]
        assert cell.attrs["MATLAB_class"] == b"cell" and cell.shape == (2, 1)
        img = f[cell[0, 0]]
        assert img.shape == (3, 8, 6) and img.attrs["MATLAB_class"] == b"uint8"
        empty = f[f["clouds"][1, 0]]
        assert empty.attrs["MATLAB_empty"] == 1
    with pytest.raises(NotImplementedError):  # scipy recognises a v7.3 header
        scipy.io.loadmat(path)
    assert scipy.io.matlab.matfile_version(str(path)) == (2, 0)


def test_v5_is_readable_by_scipy(tmp_path):
    left, right, clouds = _frames(3)
    write_raw_mat(tmp_path / "r.mat", left, right, clouds, version="5")
    data = scipy.io.loadmat(tmp_path / "r.mat")
    assert data["left_imgs"].shape == (1, 3) and data["left_imgs"][0, 2].shape == (6, 8, 3)


def test_v73_reads_only_the_frame_asked_for(tmp_path, monkeypatch):
    num = 300
    left = [np.full((4, 4, 3), i % 256, np.uint8) for i in range(num)]
    clouds = [np.full((2, 3), float(i)) for i in range(num)]
    path = tmp_path / "big.mat"
    write_raw_mat(path, left, None, clouds, version="7.3")
    reads = []
    original = RawRecording._deref

    def counting(self, ref):
        reads.append(ref)
        return original(self, ref)

    monkeypatch.setattr(RawRecording, "_deref", counting)
    start = time.perf_counter()
    with RawRecording(path) as rec:
        opened = time.perf_counter() - start
        assert reads == [] and rec.num_frames == num
        assert rec.left(123)[0, 0, 0] == 123 and rec.cloud(-1)[0, 0] == num - 1
    assert len(reads) == 2 and opened < 1.0


def test_v5_holds_one_variable(tmp_path):
    left, right, clouds = _frames(3)
    write_raw_mat(tmp_path / "r.mat", left, right, clouds, version="5")
    with RawRecording(tmp_path / "r.mat") as rec:
        assert rec._v5_cells is None
        rec.left(0)
        assert rec._v5_name == "left_imgs"
        rec.cloud(2)
        assert rec._v5_name == "clouds" and len(rec._v5_cells) == 3


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_missing_keys_are_listed(tmp_path, version):
    path = tmp_path / "bad.mat"
    if version == "5":
        scipy.io.savemat(path, {"images": np.zeros((2, 2)), "points": np.zeros((2, 3))})
    else:
        with h5py.File(path, "w") as f:
            f["images"] = np.zeros((2, 2))
    with pytest.raises(RawDataError, match=r"bad\.mat.*left_imgs.*found keys: images"):
        RawRecording(path)


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_cells_of_different_lengths(tmp_path, version):
    left, right, clouds = _frames(3)
    path = tmp_path / "bad.mat"
    if version == "5":
        scipy.io.savemat(path, {"left_imgs": _cells(left), "clouds": _cells(clouds[:2])})
    else:  # write a good file, then cut the clouds cell short
        write_raw_mat(path, left, right, clouds, version="7.3")
        with h5py.File(path, "r+") as f:
            refs = f["clouds"][:2]
            del f["clouds"]
            f.create_dataset("clouds", data=refs).attrs["MATLAB_class"] = np.bytes_("cell")
    with pytest.raises(RawDataError, match=r"bad\.mat: cell arrays differ.*clouds has 2"):
        RawRecording(path)


def _cells(arrays):
    cell = np.empty((1, len(arrays)), dtype=object)
    for i, a in enumerate(arrays):
        cell[0, i] = a
    return cell


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_cloud_with_two_columns(tmp_path, version):
    left, right, clouds = _frames(3)
    clouds[2] = np.ones((5, 2))
    path = tmp_path / "bad.mat"
    write_raw_mat(path, left, right, clouds, version=version)
    with RawRecording(path) as rec:
        rec.cloud(0)
        with pytest.raises(RawDataError, match=r"bad\.mat: clouds frame 2 has shape \(5, 2\)"):
            rec.cloud(2)


def test_not_a_cell_and_not_a_mat(tmp_path):
    scipy.io.savemat(tmp_path / "a.mat", {"left_imgs": np.zeros((2, 2)), "clouds": _cells([])})
    with pytest.raises(RawDataError, match="left_imgs is a MATLAB double, expected a cell"):
        RawRecording(tmp_path / "a.mat")
    (tmp_path / "b.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(RawDataError, match=r"b\.mat: not a readable MATLAB file"):
        RawRecording(tmp_path / "b.mat")
    with pytest.raises(FileNotFoundError):
        RawRecording(tmp_path / "missing.mat")


def test_writer_rejects_mismatched_lengths(tmp_path):
    left, right, clouds = _frames(2)
    with pytest.raises(ValueError, match="differ in length"):
        write_raw_mat(tmp_path / "x.mat", left, right[:1], clouds)
    assert not list(tmp_path.iterdir())


def test_v73_extra_struct_variables_are_ignored(tmp_path):
    path = tmp_path / "rec.mat"
    img = np.zeros((4, 5, 3), np.uint8)
    write_raw_mat(path, [img, img], None, [np.ones((2, 3)), np.ones((1, 3))], version="7.3")
    with h5py.File(path, "a") as f:  # MATLAB writes a struct as a group
        group = f.create_group("meta")
        group.attrs["MATLAB_class"] = np.bytes_("struct")
        group.create_dataset("fps", data=np.array([[10.0]]))
    with RawRecording(path) as raw:
        assert raw.num_frames == 2 and raw.left(1).shape == (4, 5, 3)


def test_an_empty_cell_reads_the_same_in_v5_and_v73(tmp_path):
    img = np.zeros((4, 5, 3), np.uint8)
    v73, v5 = tmp_path / "r73.mat", tmp_path / "r5.mat"
    write_raw_mat(v73, [img, img], None, [np.ones((2, 3))] * 2, version="7.3")
    with h5py.File(v73, "a") as f:  # MATLAB's empty {}: its dims as data, MATLAB_empty set
        ds = f.create_dataset("right_imgs", data=np.zeros(2, np.uint64))
        ds.attrs["MATLAB_class"] = np.bytes_("cell")
        ds.attrs["MATLAB_empty"] = np.uint8(1)
    write_raw_mat(v5, [img, img], None, [np.ones((2, 3))] * 2, version="5")
    content = scipy.io.loadmat(v5)
    content["right_imgs"] = np.empty((0, 0), object)
    scipy.io.savemat(v5, {k: v for k, v in content.items() if not k.startswith("__")})
    messages = []
    for path in (v73, v5):
        with pytest.raises(RawDataError, match="right_imgs has 0") as err:
            RawRecording(path)
        messages.append(str(err.value).split(": ", 1)[1])
    assert messages[0] == messages[1]
