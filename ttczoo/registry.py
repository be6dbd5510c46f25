"""Name -> factory registries, the one place that checks a part's keyword arguments.

timm's idea at a tenth of the size: parts register themselves with a decorator,

    @BACKBONES.register("vgg16")
    class VGG16(Backbone): ...

and configs refer to them by name. ``build`` checks keyword arguments against the factory's
signature first, so a typo in a YAML file fails with the list of accepted names instead of a bare
``TypeError`` from deep inside a constructor, and it refuses a keyword that the other parts wire.
This module is generic: the registries themselves live with what they hold
(:mod:`ttczoo.models.parts`). Third-party packages add entries through the entry-point group
``ttczoo.plugins``: loading the entry point imports a module whose decorators register its parts.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import inspect
import warnings
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

__all__ = ["PLUGIN_GROUP", "WEIGHT_SOURCES", "Registry", "UnknownPartError", "load_plugins"]

PLUGIN_GROUP = "ttczoo.plugins"

T = TypeVar("T", bound=Callable[..., Any])

_plugins_loaded = False


class UnknownPartError(KeyError):
    """A part name that no registry entry matches."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        # KeyError's str() is the repr of its argument (quotes, escaped newlines).
        return self.message


def load_plugins() -> None:
    """Import every ``ttczoo.plugins`` entry point, once per process.

    A plugin that fails to import is reported with a warning naming it; it never stops the
    built-in parts from working.
    """
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in importlib.metadata.entry_points(group=PLUGIN_GROUP):
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001 - any plugin failure must not break ttczoo
            warnings.warn(
                f"ttczoo plugin {ep.name!r} ({ep.value}) failed to load and was skipped: "
                f"{type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )


class Registry:
    """A named collection of part factories (classes or functions).

    Args:
        kind: What the registry holds, e.g. ``"backbone"``; used in error messages.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Callable[..., Any]] = {}

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, names={sorted(self._entries)})"

    def register(self, name: str | None = None) -> Callable[[T], T]:
        """Decorator that registers a class or factory under ``name`` (default: its __name__).

        Raises:
            ValueError: If the name is already taken.
        """

        def decorator(factory: T) -> T:
            key = name if name is not None else factory.__name__
            if key in self._entries:
                existing = self._entries[key]
                raise ValueError(
                    f"{self.kind} {key!r} is already registered "
                    f"(by {existing.__module__}.{existing.__qualname__})"
                )
            self._entries[key] = factory
            return factory

        return decorator

    def get(self, name: str) -> Callable[..., Any]:
        """Return the factory registered under ``name``.

        Raises:
            UnknownPartError: With close matches and every registered name.
        """
        load_plugins()
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            pass
        names = self.names()
        close = difflib.get_close_matches(str(name), names, n=3)
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else "."
        raise UnknownPartError(
            f"unknown {self.kind} {name!r}{hint} Registered {self.kind}s: "
            f"{', '.join(names) or '(none)'}. Third-party parts register through the "
            f"{PLUGIN_GROUP!r} entry-point group."
        )

    def names(self) -> list[str]:
        """Sorted names of every registered part."""
        load_plugins()
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        load_plugins()
        return name in self._entries

    def accepted_kwargs(self, name: str) -> list[str]:
        """Names the factory accepts as keyword arguments, in signature order."""
        return [p.name for p in _keyword_params(self.get(name))]

    def build(
        self,
        name: str,
        /,
        *args: Any,
        _wired: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> Any:
        """Look up ``name`` and call it with wired values and the user's keyword arguments.

        Args:
            name: The registered name.
            *args: Values wired from the other parts, filling the first positional parameters
                (a fuser's ``in_channels, num_frames, feature_size``).
            _wired: Keyword values wired from elsewhere (a head's ``horizon_s``), passed only to
                a factory that names them.
            **kwargs: The user's keyword arguments (a config's ``*_args``).

        Raises:
            UnknownPartError: If ``name`` is not registered.
            TypeError: If a keyword is not in the factory's signature, or repeats a wired value.
        """
        factory = self.get(name)
        params = _parameters(factory)
        positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        accepted = [p.name for p in _keyword_params(factory)]
        wired_kw = {k: v for k, v in (_wired or {}).items() if k in accepted}
        wired = {p.name for p in positional[: len(args)]} | set(wired_kw)
        repeated = sorted(set(kwargs) & wired)
        if repeated:
            raise TypeError(
                f"{self.kind} {name!r}: {_quoted(repeated)} are wired from the other parts "
                "(and the data); leave them out of its arguments"
            )
        has_var_kw = any(p.kind is p.VAR_KEYWORD for p in params)
        own = [k for k in accepted if k not in wired]
        unexpected = [k for k in kwargs if k not in own]
        if unexpected and not has_var_kw:
            raise TypeError(
                f"{self.kind} {name!r} got unexpected keyword argument(s) {_quoted(unexpected)}; "
                f"accepted: {', '.join(own) or '(none)'}"
            )
        return factory(*args, **wired_kw, **kwargs)


def _parameters(factory: Callable[..., Any]) -> list[inspect.Parameter]:
    """The parameters a call of ``factory`` takes; for a class, its ``__init__``'s less ``self``."""
    return [p for p in inspect.signature(factory).parameters.values() if p.name != "self"]


def _keyword_params(factory: Callable[..., Any]) -> list[inspect.Parameter]:
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return [p for p in _parameters(factory) if p.kind in kinds]


def _quoted(names: list[str]) -> str:
    return ", ".join(repr(n) for n in names)


#: ``scheme`` -> a function ``rest -> local file`` for weights references ``scheme:rest``
#: (``zoo:NAME``, registered by :mod:`ttczoo.zoo`), read by :mod:`ttczoo.models.weights`. It lives
#: here, below both, so that the zoo can register without importing the models.
WEIGHT_SOURCES = Registry("weights source")
