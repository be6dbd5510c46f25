"""DroNet's published Keras 2 HDF5 weights -> a PyTorch :class:`~ttczoo.models.backbones.DroNet`.

Source: Loquercio et al., *DroNet: Learning to Fly by Driving* (RA-L 2018), weights
``model_weights.h5`` and architecture ``model_struct.json`` as released by the authors under the
MIT licence. The file is read with h5py (no Keras or TensorFlow) by the weights loader, and DroNet
declares its Keras layout (:data:`~ttczoo.models.backbones.resnet8.KERAS_NAMES`, the kernel
transposes); this module adds the check that the whole file was used:

    Conv2D kernel (kh, kw, in, out)      -> weight (out, in, kh, kw)
    Dense kernel  (in, out)              -> weight (out, in)
    BatchNormalization gamma, beta,      -> weight, bias,
        moving_mean, moving_variance        running_mean, running_var
"""

from __future__ import annotations

from pathlib import Path

from torch import Tensor

from ttczoo.models.backbones.resnet8 import DroNet
from ttczoo.models.weights import load_weights, read_weights

__all__ = ["DRONET_NUM_VALUES", "dronet_from_h5", "load_dronet_h5"]

DRONET_NUM_VALUES = 321_634
"""Number of float values (weights and BN statistics) in DroNet's ``model_weights.h5``."""


def load_dronet_h5(path: str | Path) -> dict[str, Tensor]:
    """Convert DroNet's Keras 2 HDF5 weights into a state dict for ``DroNet(in_channels=1)``.

    Args:
        path: ``model_weights.h5`` (either Keras 2 layout: ``model.save`` or ``save_weights``).

    Returns:
        A complete state dict (BN ``num_batches_tracked`` set to 0), float32, contiguous.

    Raises:
        FileNotFoundError: If there is no such file.
        KeyError: If a layer or weight DroNet needs is missing (the message names it).
        ValueError: On a shape mismatch (layer, expected, found), an unknown layer with weights,
            or a total number of values other than :data:`DRONET_NUM_VALUES`.
    """
    keras = read_weights(path, what="DroNet")
    found = sum(v.numel() for v in keras.values())
    net = DroNet(in_channels=1)
    load_weights(net, keras, net.weight_layout(), source=path)
    if found != DRONET_NUM_VALUES:
        raise ValueError(
            f"{path}: expected {DRONET_NUM_VALUES:,} values in DroNet's weights, found {found:,}"
        )
    return {k: v.detach().contiguous() for k, v in net.state_dict().items()}


def dronet_from_h5(path: str | Path) -> DroNet:
    """The whole DroNet (gray 200x200 input in [0, 1]) with the published weights, in eval mode.

    ``model(x)`` returns ``(steering, collision_probability)``, each ``(B, 1)``, like Keras'
    ``[dense_1, activation_8]``.
    """
    model = DroNet(in_channels=1)
    model.load_state_dict(load_dronet_h5(path))
    return model.eval()
