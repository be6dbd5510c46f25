"""The paper's multi-stream VGG-16 layout (Manglik et al., IROS 2019), for the converter tests.

The original layout's state dict is built here from its key/shape description (as listed in
:mod:`ttczoo.convert.nearcollision`) with random weights; :func:`reference_seconds` runs those
tensors with ``torch.nn.functional`` the way the original model does (VGG-16 features per frame,
``conv_layer``, flatten, concatenate in frame order, ``final_layer``) and adds ``Mean``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

MEAN = 2.98
VGG_CFG = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")
VGG_CONV_INDICES = (0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28)


def original_state_dict(
    num_frames: int = 6, seed: int = 0, *, reduced: int = 16, hidden: int = 2048
) -> dict[str, torch.Tensor]:
    """The paper's layout with He-scaled random weights, so activations stay O(1).

    ``reduced`` (``conv_layer``'s channels) and ``hidden`` (``final_layer.1``'s width) other than
    the paper's 16 and 2048 give a variant of the same layout.
    """
    gen = torch.Generator().manual_seed(seed)

    def randn(*shape: int, fan_in: int) -> torch.Tensor:
        return torch.randn(*shape, generator=gen) * math.sqrt(2.0 / fan_in)

    state: dict[str, torch.Tensor] = {}
    in_ch, convs = 3, iter(VGG_CONV_INDICES)
    for item in VGG_CFG:
        if item == "M":
            continue
        i = next(convs)
        state[f"rgb_net.0.{i}.weight"] = randn(item, in_ch, 3, 3, fan_in=in_ch * 9)
        state[f"rgb_net.0.{i}.bias"] = randn(item, fan_in=200)
        in_ch = item
    width = reduced * 7 * 7 * num_frames
    state["conv_layer.weight"] = randn(reduced, 512, 3, 3, fan_in=512 * 9)
    state["conv_layer.bias"] = randn(reduced, fan_in=200)
    state["final_layer.1.weight"] = randn(hidden, width, fan_in=width)
    state["final_layer.1.bias"] = randn(hidden, fan_in=200)
    state["final_layer.4.weight"] = randn(1, hidden, fan_in=hidden)
    state["final_layer.4.bias"] = randn(1, fan_in=200)
    return state


def reference_seconds(state: dict[str, torch.Tensor], x: torch.Tensor, mean: float) -> torch.Tensor:
    """The original model in plain functional torch: x (B, F, 3, 224, 224) -> seconds (B,)."""
    per_frame = []
    for t in range(x.shape[1]):
        y, index = x[:, t], 0
        for item in VGG_CFG:
            if item == "M":
                y, index = F.max_pool2d(y, 2, 2), index + 1
            else:
                w, b = state[f"rgb_net.0.{index}.weight"], state[f"rgb_net.0.{index}.bias"]
                y, index = F.relu(F.conv2d(y, w, b, padding=1)), index + 2
        y = F.conv2d(y, state["conv_layer.weight"], state["conv_layer.bias"], padding=1)
        per_frame.append(y.reshape(y.shape[0], -1))
    y = F.relu(torch.cat(per_frame, dim=1))  # oldest frame first
    y = F.relu(F.linear(y, state["final_layer.1.weight"], state["final_layer.1.bias"]))
    y = F.linear(y, state["final_layer.4.weight"], state["final_layer.4.bias"])  # dropout off
    return y[:, 0] + mean
