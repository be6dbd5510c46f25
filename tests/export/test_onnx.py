"""ONNX export (ttczoo/export): parity with PyTorch for every registered part, the metadata,
the runtime, what does not export, TorchScript and the cache.

Parametrised over the registries like tests/models/test_parts.py: every backbone (at its
smallest size) with concat + regression, every fuser with ResNet-8 and the gaussian head (an
interval to compare), every head with ResNet-8 and concat; three frames, a 16-wide head.
"""

from __future__ import annotations

import json

import pytest
import torch
from torch import Tensor, nn

from tests.models.helpers import uint8_clip
from tests.models.test_parts import SAME_CLASS_DEEPER, small_kwargs
from ttczoo.export.common import ExportError, read_metadata
from ttczoo.export.onnx import MIN_OPSET, cached_export, export_onnx
from ttczoo.export.runtime import OnnxRuntime
from ttczoo.models import FrameBackbone, InputSpec, TTCNet, create_model
from ttczoo.models.forecast import decode_forecast
from ttczoo.models.fusers import ConcatFuser
from ttczoo.models.heads import RegressionHead
from ttczoo.models.parts import BACKBONES, FUSERS, HEADS
from ttczoo.stream.model import LoadedModel

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

NUM_FRAMES = 3
TOL = 1e-4  # seconds, and raw prediction units
TINY_BACKBONE = {"in_channels": 3, "image_size": 32}


def _combos() -> list:
    combos = {(b, "concat", "regression") for b in BACKBONES.names()}
    combos |= {("resnet8", f, "gaussian") for f in FUSERS.names()}
    combos |= {("resnet8", "concat", h) for h in HEADS.names()}
    return [
        pytest.param(*c, marks=pytest.mark.slow) if c[0] in SAME_CLASS_DEEPER else c
        for c in sorted(combos)
    ]


def build(backbone: str, fuser: str, head: str, seed: int = 0) -> TTCNet:
    """The backbone sweep's nets at the backbone's smallest size (ResNet-8: gray), the others on
    RGB ResNet-8."""
    kwargs = small_kwargs(backbone) if (fuser, head) == ("concat", "regression") else TINY_BACKBONE
    torch.manual_seed(seed)
    net = create_model(
        backbone,
        fuser,
        head,
        num_frames=NUM_FRAMES,
        backbone_args=kwargs,
        head_args={"hidden_features": 16},
        target_mean=2.0,  # decoded seconds inside (0, horizon): clamping would hide differences
    )
    return net.eval()


def window(net: TTCNet, batch: int, seed: int = 1) -> Tensor:
    """A normalised float window, as a forecaster gives the runtime."""
    size = net.input_spec.image_size
    return net.preprocess(uint8_clip(batch, NUM_FRAMES, 3, *size, seed=seed))


def max_diff(a: Tensor | None, b: Tensor | None) -> float:
    assert (a is None) == (b is None)
    return 0.0 if a is None else (a - b).abs().max().item()


def assert_same_forecast(got, expected) -> None:
    for field in ("ttc_s", "ttc_lo", "ttc_hi", "p_event"):
        assert max_diff(getattr(got, field), getattr(expected, field)) <= TOL, field


@pytest.mark.parametrize(("backbone", "fuser", "head"), _combos())
def test_graphs_match_pytorch(backbone: str, fuser: str, head: str, tmp_path) -> None:
    net = build(backbone, fuser, head)
    paths = export_onnx(net, tmp_path)
    runtime = OnnxRuntime.from_dir(tmp_path, threads=1)
    clip = window(net, batch=2)  # the graphs were traced on 2 and checked on 1 windows
    with torch.no_grad():
        features = net.backbone(clip)
        expected = net.head(net.fuser(features))

    prediction = runtime.whole(clip)
    assert prediction.shape == expected.shape == (2, net.head.num_outputs)
    assert max_diff(prediction, expected) <= TOL
    assert_same_forecast(
        runtime.decode(prediction), decode_forecast(net.head, expected, net.target_mean)
    )
    assert max_diff(runtime.fuse(features), expected) <= TOL

    assert runtime.frame_wise == net.backbone.frame_wise == ("encoder" in paths)
    if net.backbone.frame_wise:
        encoded = runtime.encode(clip.flatten(0, 1))
        assert torch.allclose(encoded, features.flatten(0, 1), rtol=TOL, atol=TOL)
        # Encoder + fuser_head over cached per-frame features: the whole graph's prediction.
        cached = encoded.unflatten(0, (2, NUM_FRAMES))
        assert max_diff(runtime.fuse(cached), prediction) <= TOL
    else:
        skipped = read_metadata(tmp_path)["skipped"]["encoder"]
        assert f"'{backbone}'" in skipped and "not frame-wise" in skipped
        assert not (tmp_path / "encoder.onnx").exists()
        with pytest.raises(TypeError, match="not frame-wise"):
            runtime.encode(clip[0])


@pytest.mark.parametrize("head", ["regression", "gaussian"])
def test_the_reduced_graphs_run_the_concat_fusers_conv_per_frame(head: str, tmp_path) -> None:
    net = build("resnet8", "concat", head)
    paths = export_onnx(net, tmp_path, reduced=True)
    assert {"encoder_reduced", "fuser_head_reduced"} <= set(paths)
    runtime = OnnxRuntime.from_dir(tmp_path, threads=1)
    assert runtime.reduces_frames
    clip = window(net, batch=2)
    with torch.no_grad():
        expected = net(clip)
        reduced = net.fuser.reduce_frames(net.backbone(clip).flatten(0, 1))
    cached = runtime.encode_cached(clip.flatten(0, 1))
    assert cached.shape == reduced.shape and max_diff(cached, reduced) <= TOL
    prediction = runtime.fuse_cached(cached.unflatten(0, (2, NUM_FRAMES)))
    assert max_diff(prediction, expected) <= TOL
    assert_same_forecast(
        runtime.decode(prediction), decode_forecast(net.head, expected, net.target_mean)
    )


def test_a_plain_export_or_a_fuser_without_a_per_frame_step_has_no_reduced_graphs(
    tmp_path,
) -> None:
    export_onnx(build("resnet8", "concat", "gaussian"), tmp_path, reduced=True)
    assert (tmp_path / "encoder_reduced.onnx").exists()
    # Into the same folder: a plain export, then an LSTM fuser's, leave no reduced graph behind.
    export_onnx(build("resnet8", "concat", "gaussian"), tmp_path)
    assert not (tmp_path / "encoder_reduced.onnx").exists()
    assert not OnnxRuntime.from_dir(tmp_path).reduces_frames
    net = build("resnet8", "lstm", "gaussian")
    paths = export_onnx(net, tmp_path, reduced=True)
    assert "encoder_reduced" not in paths and "fuser_head_reduced" not in paths
    runtime = OnnxRuntime.from_dir(tmp_path, threads=1)
    assert not runtime.reduces_frames
    clip = window(net, batch=1)
    with torch.no_grad():
        expected = net(clip)
    # The cached entry points fall back to encode / fuse.
    assert max_diff(runtime.fuse_cached(runtime.encode_cached(clip[0])[None]), expected) <= TOL


def test_a_stream_on_the_reduced_graphs_gives_the_recomputed_forecasts(tmp_path) -> None:
    from ttczoo.stream import StreamingForecaster

    net = build("resnet8", "concat", "gaussian")
    export_onnx(net, tmp_path, reduced=True)
    cached = StreamingForecaster.from_runtime(OnnxRuntime.from_dir(tmp_path, threads=1))
    whole = StreamingForecaster.from_runtime(OnnxRuntime.from_dir(tmp_path, threads=1), cache=False)
    torch_stream = StreamingForecaster.from_model(LoadedModel(net, name="t"))
    rng = torch.Generator().manual_seed(0)
    for _ in range(5):
        frame = torch.randint(0, 256, (24, 32, 3), dtype=torch.uint8, generator=rng).numpy()
        a, b, c = cached.push(frame), whole.push(frame), torch_stream.push(frame)
        assert (a is None) == (b is None) == (c is None)
        if a is not None:
            for key in ("ttc_s", "ttc_lo", "ttc_hi"):
                assert abs(getattr(a, key) - getattr(b, key)) <= TOL, key
                assert abs(getattr(a, key) - getattr(c, key)) <= TOL, key


# --- metadata and the runtime ---------------------------------------------------------------


@pytest.fixture(scope="module")
def hazard_export(tmp_path_factory):
    """A tiny hazard net exported as a calibrated model: (LoadedModel, folder)."""
    net = build("resnet8", "concat", "hazard")
    loaded = LoadedModel(
        net,
        name="tiny-hazard",
        level=0.8,
        event_threshold=0.4,
        fps=15.0,
        frame_stride=2,
        store_size=48,
    )
    folder = tmp_path_factory.mktemp("hazard")
    export_onnx(loaded, folder, architecture={"backbone_args": TINY_BACKBONE})
    return loaded, folder


def test_metadata_says_what_a_runtime_needs(hazard_export) -> None:
    loaded, folder = hazard_export
    meta = json.loads((folder / "export.json").read_text())
    assert meta["name"] == "tiny-hazard" and meta["opset"] == 17
    assert meta["input"] == {
        "image_size": [32, 32],
        "channels": 3,
        "channel_order": "rgb",
        "mean": [0.0, 0.0, 0.0],
        "std": [1.0, 1.0, 1.0],
        "dtype": "float32",
        "normalised": True,
        "fps": 15.0,
        "frame_stride": 2,
        "store_size": 48,
    }
    assert meta["coverage"] == 0.9
    assert meta["num_frames"] == NUM_FRAMES and meta["feature_shape"] == [3, 128, 1, 1]
    assert (meta["level"], meta["event_threshold"]) == (0.8, 0.4)
    assert meta["target_mean"] == 2.0 and meta["horizon_s"] == 6.0
    assert meta["model"] == {
        "backbone": "resnet8",
        "backbone_args": TINY_BACKBONE,
        "fuser": "concat",
        "fuser_args": None,
        "head": "hazard",
        "head_args": {
            "num_steps": 60,
            "step_s": 0.1,
            "point": "median",
            "hidden_features": 16,
            "dropout": 0.5,
        },
        "num_frames": NUM_FRAMES,
    }
    assert meta["head"]["name"] == "hazard" and meta["head"]["has_event"]
    assert meta["graphs"]["encoder"]["input"] == {"name": "frames", "shape": ["n", 3, 32, 32]}
    assert meta["graphs"]["net"]["output"] == {"name": "prediction", "shape": ["batch", 60]}
    import ttczoo

    assert meta["ttczoo_version"] == ttczoo.__version__


@pytest.mark.parametrize("graph", ["encoder", "fuser_head", "net"])
def test_each_graph_carries_the_metadata(hazard_export, graph: str) -> None:
    _, folder = hazard_export
    model = onnx.load(str(folder / f"{graph}.onnx"))
    props = {p.key: json.loads(p.value) for p in model.metadata_props}
    assert props.pop("graph") == graph
    assert props == json.loads((folder / "export.json").read_text())
    assert model.opset_import[0].version == 17
    assert model.graph.input[0].type.tensor_type.shape.dim[0].dim_param  # a dynamic first axis


def test_the_runtime_exposes_what_a_forecaster_decodes_with(hazard_export) -> None:
    loaded, folder = hazard_export
    runtime = OnnxRuntime.from_dir(folder)
    net = loaded.net
    assert (runtime.name, runtime.model_name) == ("onnx", "tiny-hazard")
    assert runtime.input_spec == net.input_spec == InputSpec((32, 32), 3, (0,) * 3, (1,) * 3)
    assert (runtime.num_frames, runtime.frame_stride, runtime.fps) == (NUM_FRAMES, 2, 15.0)
    assert (runtime.level, runtime.event_threshold, runtime.horizon_s) == (0.8, 0.4, 6.0)
    assert (runtime.coverage, runtime.store_size) == (0.9, 48)
    assert float(runtime.target_mean) == float(net.target_mean) == 2.0
    head = runtime.head
    assert type(head) is type(net.head) and not head.training
    expected = net.head.state_dict()
    assert all(torch.equal(v, expected[k]) for k, v in head.state_dict().items())
    assert torch.equal(head.centres, net.head.centres)  # a buffer rebuilt, not stored
    clip = window(net, batch=2)
    with torch.no_grad():
        assert_same_forecast(
            runtime.decode(runtime.whole(clip)),
            decode_forecast(net.head, net(clip), net.target_mean, level=0.8),
        )


def test_the_runtime_refuses_what_is_not_an_onnx_export(hazard_export, tmp_path) -> None:
    with pytest.raises(ExportError, match="not an export folder"):
        OnnxRuntime.from_dir(tmp_path)
    _, folder = hazard_export
    broken = tmp_path / "broken"
    broken.mkdir()
    meta = json.loads((folder / "export.json").read_text())
    (broken / "export.json").write_text(json.dumps(meta))
    with pytest.raises(ExportError, match="encoder.onnx is missing"):
        OnnxRuntime.from_dir(broken)
    (broken / "export.json").write_text(json.dumps({**meta, "graph_format": "torchscript"}))
    with pytest.raises(ExportError, match="holds torchscript graphs, not onnx"):
        OnnxRuntime.from_dir(broken)


# --- what does not export --------------------------------------------------------------------


class _Frames(FrameBackbone):
    """A 1x1 conv per frame, then ``post`` (what makes it unexportable)."""

    def __init__(self, post) -> None:
        super().__init__(out_channels=4, input_spec=InputSpec((8, 8)))
        self.conv = nn.Conv2d(3, 4, 1)
        self.post = post

    def forward_frames(self, x: Tensor) -> Tensor:
        return self.post(self.conv(x))


class _CummaxFuser(ConcatFuser):
    def forward(self, x: Tensor) -> Tensor:
        return torch.cummax(super().forward(x), dim=1)[0]


def _net(post=lambda y: y, fuser: type[ConcatFuser] = ConcatFuser, head=RegressionHead) -> TTCNet:
    torch.manual_seed(0)
    fused = fuser(4, 2, (8, 8), reduced_channels=2)
    return TTCNet(_Frames(post), fused, head(fused.out_features, hidden_features=8), num_frames=2)


def test_an_operator_without_an_onnx_form_names_the_part(tmp_path, capfd) -> None:
    svd = _net(lambda y: y * torch.linalg.svdvals(y).mean())
    with pytest.raises(
        ExportError,
        match=r"cannot export encoder\.onnx: backbone _Frames "
        r"\(not registered\) fails: .*'aten::linalg_svdvals'.* not supported",
    ):
        export_onnx(svd, tmp_path)
    assert "Torch IR graph" not in capfd.readouterr().out  # the exporter's dump, left out
    with pytest.raises(
        ExportError,
        match=r"cannot export fuser_head\.onnx: fuser _CummaxFuser "
        r"\(not registered\) fails: .*'aten::cummax'",
    ):
        export_onnx(_net(fuser=_CummaxFuser), tmp_path)


def test_a_failed_export_leaves_the_folder_as_it_was(tmp_path) -> None:
    export_onnx(_net(), tmp_path / "done")
    (tmp_path / "done" / "notes.txt").write_text("mine")
    before = {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()}
    # The head's weights are written before the fuser fails: neither replaces the earlier ones.
    for target in (tmp_path / "done", tmp_path / "new" / "deeper"):
        with pytest.raises(ExportError, match="aten::cummax"):
            export_onnx(_net(fuser=_CummaxFuser), target)
    assert {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()} == before
    assert OnnxRuntime.from_dir(tmp_path / "done").frame_wise, "the earlier export still runs"
    assert not (tmp_path / "new").exists(), "the folders it made are removed"


@pytest.mark.parametrize("opset", [-5, 1, 10, 99])
def test_an_opset_the_parts_do_not_export_at_is_refused_before_anything_is_written(
    opset: int, tmp_path
) -> None:
    with pytest.raises(ExportError, match=r"^opset must be (>= 11|<= \d+) "):
        export_onnx(_net(), tmp_path / "out", opset=opset)
    assert not (tmp_path / "out").exists()


def test_the_oldest_opset_allowed_exports(tmp_path) -> None:
    export_onnx(build("resnet8", "concat", "gaussian"), tmp_path, opset=MIN_OPSET, reduced=True)
    assert onnx.load(tmp_path / "net.onnx").opset_import[0].version == MIN_OPSET


def test_a_trace_that_does_not_generalise_is_caught(tmp_path) -> None:
    # .item() turns a value into a constant of the trace: right for the example only.
    value_dependent = _net(lambda y: y * y.mean().item())
    # Frames: traced on 2 windows of 2, checked on 1.
    with pytest.raises(
        ExportError,
        match=r"encoder\.onnx differs by .* from PyTorch on a batch "
        r"of 2 \(traced on 4; .*backbone _Frames .*branches on values",
    ):
        export_onnx(value_dependent, tmp_path)


def test_a_head_that_cannot_be_rebuilt_is_named(tmp_path) -> None:
    class MyHead(RegressionHead):
        pass

    with pytest.raises(ExportError, match="head MyHead is not a registered head"):
        export_onnx(_net(head=MyHead), tmp_path)


# --- TorchScript and the cache ---------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:FutureWarning")
def test_torchscript_graphs_match_pytorch(tmp_path) -> None:
    from ttczoo.export.torchscript import export_torchscript

    net = build("resnet8", "lstm", "gaussian")
    paths = export_torchscript(net, tmp_path)
    assert {p.name for p in paths.values()} == {
        "encoder.pt",
        "fuser_head.pt",
        "net.pt",
        "head.safetensors",
        "export.json",
    }
    extra = {"export.json": ""}
    traced = torch.jit.load(str(paths["net"]), _extra_files=extra)
    assert json.loads(extra["export.json"])["graph"] == "net"
    encoder = torch.jit.load(str(paths["encoder"]))
    fuser_head = torch.jit.load(str(paths["fuser_head"]))
    clip = window(net, batch=3)
    with torch.no_grad():
        expected = net(clip)
        assert max_diff(traced(clip), expected) <= TOL
        cached = torch.stack([encoder(clip[:, t]) for t in range(NUM_FRAMES)], dim=1)
        assert max_diff(fuser_head(cached), expected) <= TOL
    with pytest.raises(ExportError, match="holds torchscript graphs"):
        OnnxRuntime.from_dir(tmp_path)


def test_cached_export_exports_once_per_model(hazard_export) -> None:
    loaded, _ = hazard_export
    folder = cached_export(loaded)
    assert folder.parent.name == "exports" and folder.name.startswith("tiny-hazard-")
    # The stream's cache: with the reduced graphs its cached path runs.
    assert OnnxRuntime.from_dir(folder).reduces_frames
    stamp = (folder / "net.onnx").stat().st_mtime_ns
    assert cached_export(loaded) == folder
    assert (folder / "net.onnx").stat().st_mtime_ns == stamp
    other = LoadedModel(loaded.net, name=loaded.name, level=0.5)
    assert cached_export(other) != folder
    assert OnnxRuntime.from_dir(cached_export(other)).level == 0.5
