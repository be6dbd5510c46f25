"""ttczoo/registry.py: the generic Registry (registration, look-up errors, keyword checking,
wired values) and entry-point plugins; the part registries' built-in entries."""

from __future__ import annotations

import importlib.metadata
import inspect

import pytest

import ttczoo.models
from ttczoo import registry
from ttczoo.models.parts import BACKBONES, FUSERS, HEADS
from ttczoo.registry import Registry, UnknownPartError


@pytest.fixture
def reg() -> Registry:
    """A fresh registry, so tests never leak parts into the global ones."""
    reg = Registry("backbone")

    @reg.register("vgg16")
    def vgg16(image_size: int = 224, pretrained: str | None = None):
        return ("vgg16", image_size, pretrained)

    @reg.register()
    class TinyNet:
        def __init__(self, in_channels: int, *, width: int = 8) -> None:
            self.in_channels = in_channels
            self.width = width

    return reg


def test_register_get_names(reg: Registry) -> None:
    assert reg.names() == ["TinyNet", "vgg16"]
    assert "vgg16" in reg and "vgg19" not in reg
    assert reg.get("vgg16")() == ("vgg16", 224, None)
    net = reg.build("TinyNet", 3, width=4)
    assert (net.in_channels, net.width) == (3, 4)


def test_register_returns_the_decorated_object(reg: Registry) -> None:
    def factory() -> int:
        return 1

    assert reg.register("one")(factory) is factory


def test_duplicate_name_is_refused(reg: Registry) -> None:
    with pytest.raises(ValueError, match="'vgg16' is already registered"):
        reg.register("vgg16")(lambda: None)


def test_unknown_name_lists_close_matches_and_all_names(reg: Registry) -> None:
    with pytest.raises(UnknownPartError) as info:
        reg.get("vgg61")
    message = str(info.value)
    assert message.startswith("unknown backbone 'vgg61'; did you mean 'vgg16'?")
    assert "TinyNet, vgg16" in message
    assert "ttczoo.plugins" in message
    assert isinstance(info.value, KeyError)  # callers catching KeyError keep working


def test_unknown_name_without_close_match(reg: Registry) -> None:
    message = str(pytest.raises(UnknownPartError, reg.get, "zzzzzz").value)
    assert "did you mean" not in message and "TinyNet, vgg16" in message


def test_unexpected_kwarg_lists_accepted(reg: Registry) -> None:
    with pytest.raises(TypeError) as info:
        reg.build("vgg16", foo=1)
    assert str(info.value) == (
        "backbone 'vgg16' got unexpected keyword argument(s) 'foo'; "
        "accepted: image_size, pretrained"
    )


def test_accepted_excludes_wired_positionals(reg: Registry) -> None:
    assert reg.accepted_kwargs("TinyNet") == ["in_channels", "width"]
    with pytest.raises(TypeError, match="'depth'; accepted: width$"):
        reg.build("TinyNet", 3, depth=2)
    with pytest.raises(TypeError) as info:
        reg.build("TinyNet", 3, in_channels=4)
    assert str(info.value) == (
        "backbone 'TinyNet': 'in_channels' are wired from the other parts (and the data); "
        "leave them out of its arguments"
    )


def test_wired_keywords_reach_only_the_factories_that_name_them(reg: Registry) -> None:
    @reg.register("centred")
    def centred(in_features: int, *, target_mean: float = 0.0, width: int = 1):
        return (in_features, target_mean, width)

    wired = {"target_mean": 2.5, "horizon_s": 8.0}  # no factory here takes horizon_s
    assert reg.build("centred", 4, _wired=wired, width=2) == (4, 2.5, 2)
    assert reg.build("TinyNet", 3, _wired=wired).in_channels == 3  # takes neither
    with pytest.raises(TypeError, match="'target_mean' are wired from the other parts"):
        reg.build("centred", 4, _wired=wired, target_mean=1.0)
    # A wired keyword is not the user's to give, so it is not offered either.
    with pytest.raises(TypeError, match="'depth'; accepted: width$"):
        reg.build("centred", 4, _wired=wired, depth=1)
    # Only named keywords count: a **kwargs factory gets none of the wired ones.
    reg.register("loose")(lambda **kwargs: kwargs)
    assert reg.build("loose", _wired=wired, width=3) == {"width": 3}


def test_var_kwargs_factory_accepts_anything(reg: Registry) -> None:
    @reg.register("loose")
    def loose(**kwargs):
        return kwargs

    assert reg.build("loose", anything=1) == {"anything": 1}


def test_builtin_parts_are_registered() -> None:
    # The part registries live with the models; ttczoo.registry is generic.
    assert (ttczoo.models.BACKBONES, ttczoo.models.FUSERS, ttczoo.models.HEADS) == (
        BACKBONES,
        FUSERS,
        HEADS,
    )
    assert not hasattr(registry, "BACKBONES")
    assert {"vgg16", "resnet8", "timm"} <= set(BACKBONES.names())
    assert "timm/resnet18" not in BACKBONES  # one timm backbone, the model is its model_name
    assert {"concat", "pool"} <= set(FUSERS.names())
    assert "regression" in HEADS
    assert BACKBONES.accepted_kwargs("vgg16") == ["image_size", "pretrained"]
    assert FUSERS.accepted_kwargs("concat")[-1] == "reduced_channels"


# Every built-in part's constructor keywords and defaults; REQUIRED marks the wired ones.
REQUIRED = inspect.Parameter.empty
BUILTIN_DEFAULTS = {
    "backbone": {
        "alexnet": {"image_size": 224, "pretrained": None},
        "inception_i3d": {"image_size": 224, "pretrained": None},
        "resnet18": {"image_size": 224, "pretrained": None},
        "resnet34": {"image_size": 224, "pretrained": None},
        "resnet50": {"image_size": 224, "pretrained": None},
        "resnet8": {"in_channels": 1, "image_size": 200, "pretrained": None},
        "timm": {"model_name": "resnet18", "image_size": None, "pretrained": None},
        "vgg16": {"image_size": 224, "pretrained": None},
    },
    "fuser": {
        "concat": {"in_channels": REQUIRED, "num_frames": REQUIRED, "feature_size": REQUIRED,
                   "reduced_channels": 16},
        "conv3d": {"in_channels": REQUIRED, "num_frames": REQUIRED, "feature_size": REQUIRED,
                   "channels": 256, "kernel_time": 3, "num_layers": 1},
        "lstm": {"in_channels": REQUIRED, "num_frames": REQUIRED, "feature_size": REQUIRED,
                 "hidden_size": 256, "num_layers": 1, "reduced_features": 256, "dropout": 0.0,
                 "bidirectional": False},
        "pool": {"in_channels": REQUIRED, "num_frames": REQUIRED, "feature_size": REQUIRED},
    },
    "head": {
        "bins": {"in_features": REQUIRED, "num_bins": None, "bin_width_s": 0.1,
                 "label_smoothing": 0.0, "hidden_features": 2048, "dropout": 0.5,
                 "target_mean": 0.0, "horizon_s": 6.0},
        "gaussian": {"in_features": REQUIRED, "hidden_features": 2048, "dropout": 0.5},
        "regression": {"in_features": REQUIRED, "hidden_features": 2048, "dropout": 0.5},
    },
}  # fmt: skip


@pytest.mark.parametrize("registry", [BACKBONES, FUSERS, HEADS], ids=lambda r: r.kind)
def test_builtin_parts_keep_their_keywords_and_defaults(registry: Registry) -> None:
    expected = BUILTIN_DEFAULTS[registry.kind]
    assert set(expected) <= set(registry.names())  # plugins may add more
    for name, defaults in expected.items():
        part = registry.get(name)
        assert registry.accepted_kwargs(name) == list(defaults), name
        params = inspect.signature(part).parameters
        assert {k: params[k].default for k in defaults} == defaults, name
        # Parts register as classes, so the signature checked is the constructor's.
        assert inspect.isclass(getattr(part, "func", part)), name


def test_class_signature_is_its_init_less_self(reg: Registry) -> None:
    @reg.register("wide")
    class Wide:
        def __init__(self, in_channels: int, *, width: int = 16) -> None:
            self.args = (in_channels, width)

    @reg.register("narrow")
    class Narrow(Wide):  # inherits __init__, and with it the signature
        """A narrow net."""

    assert reg.accepted_kwargs("narrow") == ["in_channels", "width"]
    assert reg.build("narrow", 3, width=2).args == (3, 2)
    with pytest.raises(TypeError, match="'self'; accepted: width$"):
        reg.build("wide", 3, self=1)


class _FakeEntryPoint:
    def __init__(self, name: str, load) -> None:
        self.name = name
        self.value = f"fake_plugin:{name}"
        self._load = load

    def load(self):
        return self._load()


def test_plugins_load_once_and_a_broken_one_only_warns(
    monkeypatch: pytest.MonkeyPatch, reg: Registry
) -> None:
    calls: list[str] = []

    def load_good():
        calls.append("good")

        @reg.register("plugin_net")
        def plugin_net() -> str:
            return "from plugin"

    def load_broken():
        calls.append("broken")
        raise ImportError("no module named 'missing_dependency'")

    entry_points = [_FakeEntryPoint("good", load_good), _FakeEntryPoint("broken", load_broken)]
    groups: list[str] = []

    def fake_entry_points(*, group: str):
        groups.append(group)
        return entry_points

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    monkeypatch.setattr(registry, "_plugins_loaded", False)

    with pytest.warns(RuntimeWarning, match=r"plugin 'broken' \(fake_plugin:broken\)"):
        assert reg.build("plugin_net") == "from plugin"
    assert "plugin_net" in reg.names()
    registry.load_plugins()
    assert calls == ["good", "broken"]  # loaded once, however often the registry is asked
    assert groups == ["ttczoo.plugins"]
