"""``python -m ttczoo export MODEL``: a trained model as ONNX graphs (or TorchScript modules).

    python -m ttczoo export zoo:resnet8_concat6_hazard.synth2 --out exports/hazard
    python -m ttczoo export runs/x/checkpoints/best.ckpt --format torchscript

Writes ``encoder.onnx`` (normalised frames (n, C, H, W) -> feature maps, frame-wise backbones
only: ``inception_i3d`` has none, its features depend on the whole window), ``fuser_head.onnx``
(N cached feature maps -> prediction), ``net.onnx`` (a normalised window -> prediction), the
head's weights for decoding and ``export.json`` (input spec, frames, stride, fps, horizon, target
mean, calibrated level, alarm threshold, architecture, versions, opset; also in each graph's
metadata). Every built-in part exports; a part that does not (an operator without an ONNX form,
a trace that does not generalise) is named with why. Run the graphs with
``ttczoo.export.OnnxRuntime.from_dir(DIR)`` or ``python -m ttczoo stream SRC --runtime onnx
--onnx_dir DIR``.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from ttczoo.cli.arguments import CommandParser, output_folder
from ttczoo.cli.errors import USAGE, UserError

__all__ = ["main"]

FORMATS = ("onnx", "torchscript")


def _parser() -> argparse.ArgumentParser:
    p = CommandParser(
        prog="python -m ttczoo export",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("model", help="zoo:NAME or a checkpoint (.ckpt) written by fit")
    p.add_argument("--format", choices=FORMATS, default="onnx", help="graph format (default onnx)")
    p.add_argument(
        "--out", type=Path, default=None, help="the folder to write (default runs/export/<model>)"
    )
    p.add_argument("--opset", type=int, default=None, help="ONNX opset (default 17, from 11)")
    return p


def _checkpoint_architecture(path: Path) -> dict[str, Any] | None:
    """``create_model``'s arguments as a checkpoint's hyper-parameters record them."""
    import torch

    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - load_model has read it; without a record, names only
        return None
    hparams = dict(checkpoint.get("hyper_parameters") or {})
    keys = ("backbone", "backbone_args", "fuser", "fuser_args", "head", "head_args")
    return {k: hparams.get(k) for k in keys if k in hparams}


def _size(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 2**20:.1f} MiB" if size >= 2**20 else f"{size / 2**10:.0f} KiB"


def _shape(entry: dict[str, Any]) -> str:
    return f"{entry['name']} ({', '.join(str(s) for s in entry['shape'])})"


def _check_opset(opset: int) -> None:
    """Raise UserError unless the exporter writes every built-in part at ``opset``: torch's own
    error comes after the head's weights are written, in a paragraph."""
    from ttczoo.export.onnx import ExportError, check_opset

    try:
        check_opset(opset)
    except ExportError as e:
        raise UserError(f"--opset {opset}: {e}", code=USAGE) from None


def _check(args) -> None:
    """The checks of arguments before the model is loaded."""
    if args.format == "torchscript" and args.opset is not None:
        raise UserError("--opset is for --format onnx", code=USAGE)
    if args.opset is not None:
        _check_opset(args.opset)
    if args.out is not None:
        output_folder("--out", args.out)


def main(argv: list[str]) -> None:
    args = _parser().parse_args(argv)
    _check(args)
    from ttczoo.export.common import ExportError, read_metadata
    from ttczoo.stream.model import ModelLoadError, load_model

    try:
        loaded = load_model(args.model)
    except ModelLoadError as e:
        raise SystemExit(f"error: {e}") from None
    path = Path(args.model)
    architecture = _checkpoint_architecture(path) if path.suffix == ".ckpt" else None
    out = args.out or output_folder(
        "--out", Path("runs") / "export" / re.sub(r"[^\w.-]+", "_", loaded.name)
    )
    try:
        if args.format == "onnx":
            from ttczoo.export.onnx import DEFAULT_OPSET, export_onnx

            opset = DEFAULT_OPSET if args.opset is None else args.opset
            paths = export_onnx(loaded, out, architecture=architecture, opset=opset)
        else:
            from ttczoo.export.torchscript import export_torchscript

            paths = export_torchscript(loaded, out, architecture=architecture)
    except (ExportError, OSError) as e:
        raise SystemExit(f"error: {e}") from None
    metadata = read_metadata(out)
    opset = f", opset {metadata['opset']}" if metadata["opset"] is not None else ""
    print(f"{loaded.name} -> {out} ({args.format}{opset})")
    for name, entry in metadata["graphs"].items():
        file = paths[name]
        print(
            f"  {file.name:<18} {_size(file):>9}  "
            f"{_shape(entry['input'])} -> {_shape(entry['output'])}"
        )
    for name, why in (metadata.get("skipped") or {}).items():
        print(f"  no {name}: {why}")
    head = metadata["head"]
    print(
        f"  {paths['head'].name:<18} {_size(paths['head']):>9}  the {head['name']} head's "
        "weights, to decode predictions"
    )
    spec = metadata["input"]
    h, w = spec["image_size"]
    threshold = metadata["event_threshold"]
    print(
        f"  {paths['metadata'].name:<18} {'':>9}  input {h}x{w} {spec['channel_order']}, "
        f"normalised (mean {spec['mean']}, std {spec['std']}); {metadata['num_frames']} "
        f"frames {spec['frame_stride']} apart at {spec['fps']:g} fps"
    )
    print(
        f"  {'':<18} {'':>9}  horizon {metadata['horizon_s']:g} s, level "
        f"{metadata['level']:.3g}, alarm threshold "
        f"{'-' if threshold is None else f'{threshold:.3g}'}"
    )
    print("each graph checked against PyTorch (traced on 2 windows, checked on 1)")
    if args.format == "onnx":
        print(
            f"run it: ttczoo.export.OnnxRuntime.from_dir({str(out)!r}), or "
            f"python -m ttczoo stream SOURCE --model {args.model} --runtime onnx "
            f"--onnx_dir {out}"
        )
