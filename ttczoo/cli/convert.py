"""``python -m ttczoo convert ...``: published weights -> ttczoo files.

convert nearcollision FILE (--mean S | --mean_from WINDOWS.h5) --out OUT.safetensors
    the paper's multi-stream VGG-16 (Manglik et al., IROS 2019) -> TTCNet weights, which
    ``--config configs/paper/msvgg6.yaml --model.init_weights OUT`` starts from
convert dronet FILE.h5 --out OUT.safetensors|OUT.pt
    DroNet's Keras 2 weights (Loquercio et al. 2018, MIT) -> a ``DroNet`` state dict, which
    ``resnet8`` with ``pretrained: OUT`` also reads
"""

from __future__ import annotations

import sys
from pathlib import Path

from ttczoo.cli.arguments import run_cli
from ttczoo.cli.errors import DATA, USAGE, UserError
from ttczoo.models.weights import UnsafeFileError, describe_os_error, write_weights

__all__ = ["main", "read_mean"]


def read_mean(path: str | Path) -> float:
    """The scalar ``Mean`` of the paper's preprocessed windows file (.h5)."""
    from ttczoo.data.h5 import read_h5_info

    info = read_h5_info(path)
    if info.mean is None:
        raise KeyError(f"{path}: no 'Mean' dataset")
    return info.mean


def nearcollision(
    file: Path,
    *,
    out: Path,
    mean: float | None = None,
    mean_from: Path | None = None,
    num_frames: int | None = None,
) -> None:
    """The paper's multi-stream VGG-16 -> TTCNet weights (.safetensors, or a .pt state dict).

    Args:
        file: The paper's state dict (.pth / .pt).
        out: The file to write.
        mean: Training label Mean, seconds (the authors' code: 2.98).
        mean_from: The paper's windows .h5 to read ``Mean`` from, instead of ``mean``.
        num_frames: Frames per window (default: read from the file).
    """
    from ttczoo.convert.nearcollision import IMAGE_SIZE, load_nearcollision_file

    if (mean is None) == (mean_from is None):
        raise UserError(
            "give --mean S or --mean_from WINDOWS.h5 (one of them)",
            hint="the authors' code trains with --mean 2.98",
            code=USAGE,
        )
    mean = mean if mean is not None else read_mean(mean_from)
    net = load_nearcollision_file(file, mean=mean, num_frames=num_frames)
    write_weights(net.state_dict(), out, {"source": Path(file).name})  # one key: a stable hash
    print(
        f"{file} -> {out}: multi-stream VGG-16, {net.num_frames} frames, {IMAGE_SIZE} px, "
        f"target_mean {mean:g} s; use it with --config configs/paper/msvgg6.yaml "
        f"--model.num_frames {net.num_frames} --model.init_weights {out}"
    )


def dronet(file: Path, *, out: Path) -> None:
    """DroNet's Keras 2 .h5 -> a DroNet state dict (.safetensors or .pt).

    Args:
        file: ``model_weights.h5``.
        out: The file to write.
    """
    from ttczoo.convert.dronet import load_dronet_h5

    state = load_dronet_h5(file)
    write_weights(state, Path(out), {"source": Path(file).name})
    print(f"{file} -> {out}: DroNet state dict ({len(state)} tensors)")


def main(argv: list[str] | None = None) -> None:
    """Run ``convert`` with ``argv`` (the arguments after ``convert``)."""
    prog = "python -m ttczoo convert"
    try:
        run_cli(
            {"nearcollision": nearcollision, "dronet": dronet},
            sys.argv[1:] if argv is None else argv,
            prog=prog,
            description="Convert published weights.",
        )
    except UnsafeFileError as e:  # refused unread: no hint makes that file safe
        raise UserError(str(e), code=DATA) from None
    except (FileNotFoundError, KeyError, ValueError) as e:
        message = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        raise UserError(message, hint=_HINT, code=DATA) from None
    except OSError as e:  # writing --out: a full disk, a folder that cannot be made
        raise UserError(describe_os_error(e), code=DATA) from None


_HINT = (
    "convert reads the authors' files as published: nearcollision the multi-stream VGG-16 "
    "(.pth), dronet the Keras model_weights.h5"
)
