"""Converters from published weights into ttczoo models (local files only, nothing downloads).

- :mod:`ttczoo.convert.dronet`: DroNet's Keras 2 HDF5 ResNet-8 (Loquercio et al. 2018, MIT).
- :mod:`ttczoo.convert.nearcollision`: the multi-stream VGG-16 of Manglik et al. (IROS 2019).

Both import :mod:`ttczoo.models` only; ``python -m ttczoo convert`` is :mod:`ttczoo.cli.convert`.
"""

from ttczoo.convert.dronet import dronet_from_h5, load_dronet_h5
from ttczoo.convert.nearcollision import convert_nearcollision, load_nearcollision_file

__all__ = ["convert_nearcollision", "dronet_from_h5", "load_dronet_h5", "load_nearcollision_file"]
