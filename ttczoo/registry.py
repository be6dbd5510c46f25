"""Name -> factory registries for backbones, fusers and heads.

timm's idea at a tenth of the size: parts register themselves with a decorator,

    @BACKBONES.register("vgg16")
    class VGG16(Backbone): ...

and configs refer to them by name. ``build`` checks keyword arguments against the factory's
signature first, so a typo in a YAML file fails with the list of accepted names instead of a bare
``TypeError`` from deep inside a constructor. Third-party packages add parts through the
entry-point group ``ttczoo.plugins``: loading the entry point imports a module whose decorators
register its parts.

A whole family can register under a name prefix, with the rest of the name as the factory's first
argument (timm's models, say):

    @BACKBONES.register_prefix("timm/", exists=is_timm_model, choices=timm_models,
                               example="resnet18")
    def timm_backbone(model_name: str, *, image_size: int = 224): ...

    BACKBONES.get("timm/resnet18")  # timm_backbone bound to "resnet18"
    BACKBONES.names()               # [..., "timm/<model_name>", ...]
"""

from __future__ import annotations

import difflib
import functools
import importlib
import importlib.metadata
import inspect
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = [
    "BACKBONES",
    "FUSERS",
    "HEADS",
    "PLUGIN_GROUP",
    "Registry",
    "UnknownPartError",
    "load_plugins",
]

PLUGIN_GROUP = "ttczoo.plugins"

T = TypeVar("T", bound=Callable[..., Any])

_plugins_loaded = False
_builtins_loaded = False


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


def _ensure_builtin_and_plugins() -> None:
    """Register the built-in parts and the plugins before the first look-up."""
    global _builtins_loaded
    if not _builtins_loaded:
        # Set first: importing ttczoo.models may itself look names up.
        _builtins_loaded = True
        try:
            importlib.import_module("ttczoo.models")  # lazy: ttczoo.models imports this module
        except BaseException:
            _builtins_loaded = False
            raise
    load_plugins()


@dataclass(frozen=True)
class _Prefix:
    """A factory registered for every name ``prefix + rest``."""

    factory: Callable[..., Any]
    pattern: str  # shown by names(), e.g. "timm/<model_name>"
    exists: Callable[[str], bool] | None
    choices: Callable[[], Iterable[str]] | None
    example: str | None


class Registry:
    """A named collection of part factories (classes or functions).

    Args:
        kind: What the registry holds, e.g. ``"backbone"``; used in error messages.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Callable[..., Any]] = {}
        self._prefixes: dict[str, _Prefix] = {}

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, names={self._all_names()})"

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

    def register_prefix(
        self,
        prefix: str,
        *,
        exists: Callable[[str], bool] | None = None,
        choices: Callable[[], Iterable[str]] | None = None,
        example: str | None = None,
    ) -> Callable[[T], T]:
        """Decorator that registers a factory for every name ``prefix + rest``.

        ``get(prefix + rest)`` returns the factory with ``rest`` bound to its first parameter;
        ``names()`` lists the family once, as ``prefix + "<first parameter's name>"``. Exact
        names win over prefixes.

        Args:
            prefix: E.g. ``"timm/"``.
            exists: Whether ``rest`` names a member; default: any non-empty ``rest``.
            choices: Every member's ``rest``, for close-match suggestions in errors.
            example: A cheap member, standing in for the family in ``names(examples=True)``.

        Raises:
            ValueError: If the prefix is empty, taken, or overlaps a registered prefix.
        """

        def decorator(factory: T) -> T:
            if not prefix:
                raise ValueError(f"{self.kind} prefix must not be empty")
            clash = next(
                (p for p in self._prefixes if p.startswith(prefix) or prefix.startswith(p)), None
            )
            if clash is not None:
                existing = self._prefixes[clash].factory
                raise ValueError(
                    f"{self.kind} prefix {prefix!r} overlaps {clash!r} "
                    f"(registered by {existing.__module__}.{existing.__qualname__})"
                )
            params = _parameters(factory)
            if not params or params[0].kind not in (
                inspect.Parameter.POSITIONAL_ONLY,
                inspect.Parameter.POSITIONAL_OR_KEYWORD,
            ):
                raise ValueError(
                    f"{self.kind} prefix {prefix!r}: the factory's first parameter must be "
                    "positional; it receives the rest of the name"
                )
            pattern = f"{prefix}<{params[0].name}>"
            self._prefixes[prefix] = _Prefix(factory, pattern, exists, choices, example)
            return factory

        return decorator

    def get(self, name: str) -> Callable[..., Any]:
        """Return the factory registered under ``name``.

        Raises:
            UnknownPartError: With close matches and every registered name.
        """
        _ensure_builtin_and_plugins()
        try:
            return self._entries[name]
        except KeyError:
            pass
        prefix = self._prefix_of(name)
        if prefix is not None:
            return self._bind(prefix, name)
        names = self._all_names()
        close = difflib.get_close_matches(str(name), names, n=3)
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else "."
        raise UnknownPartError(
            f"unknown {self.kind} {name!r}{hint} Registered {self.kind}s: "
            f"{', '.join(names) or '(none)'}. Third-party parts register through the "
            f"{PLUGIN_GROUP!r} entry-point group."
        )

    def names(self, *, examples: bool = False) -> list[str]:
        """Sorted names of every registered part; a prefix family appears as its pattern.

        Args:
            examples: Show each prefix family by its ``example`` member instead (families
                without one are left out), e.g. to build one of every part in tests.
        """
        _ensure_builtin_and_plugins()
        if not examples:
            return self._all_names()
        members = [p + e.example for p, e in self._prefixes.items() if e.example is not None]
        return sorted([*self._entries, *members])

    def __contains__(self, name: object) -> bool:
        _ensure_builtin_and_plugins()
        if name in self._entries:
            return True
        prefix = self._prefix_of(name) if isinstance(name, str) else None
        return prefix is not None and self._member_exists(prefix, name.removeprefix(prefix))

    def _all_names(self) -> list[str]:
        return sorted([*self._entries, *(e.pattern for e in self._prefixes.values())])

    def _prefix_of(self, name: object) -> str | None:
        if not isinstance(name, str):
            return None
        return next((p for p in self._prefixes if name.startswith(p)), None)

    def _member_exists(self, prefix: str, rest: str) -> bool:
        check = self._prefixes[prefix].exists
        return bool(rest) and (check is None or bool(check(rest)))

    def _bind(self, prefix: str, name: str) -> Callable[..., Any]:
        entry = self._prefixes[prefix]
        rest = name.removeprefix(prefix)
        if not self._member_exists(prefix, rest):
            example = f", e.g. {prefix + entry.example!r}" if entry.example else ""
            if not rest:
                raise UnknownPartError(
                    f"unknown {self.kind} {name!r}: {entry.pattern!r} needs a name after "
                    f"{prefix!r}{example}"
                )
            choices = list(entry.choices()) if entry.choices is not None else []
            close = difflib.get_close_matches(rest, choices, n=3)
            hint = " or ".join(repr(prefix + c) for c in close)
            count = f"{len(choices)} " if choices else ""
            raise UnknownPartError(
                f"unknown {self.kind} {name!r}: {rest!r} is not one of the {count}names "
                f"{entry.pattern!r} takes" + (f"; did you mean {hint}?" if hint else f"{example}.")
            )
        bound = functools.partial(entry.factory, rest)
        # Name and docstring only: a class's __dict__ (methods, attributes) must not land on the
        # partial, and without __wrapped__ inspect.signature() is the partial's, less `rest`.
        functools.update_wrapper(bound, entry.factory, updated=())
        del bound.__wrapped__
        return bound

    def accepted_kwargs(self, name: str) -> list[str]:
        """Names the factory accepts as keyword arguments, in signature order."""
        return [p.name for p in _keyword_params(self.get(name))]

    def build(self, name: str, /, *args: Any, **kwargs: Any) -> Any:
        """Look up ``name`` and call it with ``args`` (wired values) and ``kwargs`` (user's).

        Raises:
            UnknownPartError: If ``name`` is not registered.
            TypeError: If a keyword is not in the factory's signature, or repeats a wired value.
        """
        factory = self.get(name)
        params = _parameters(factory)
        positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        wired = {p.name for p in positional[: len(args)]}
        repeated = sorted(set(kwargs) & wired)
        if repeated:
            raise TypeError(
                f"{self.kind} {name!r} got keyword argument(s) {_quoted(repeated)} that are "
                "wired from the other parts; leave them out of its arguments"
            )
        has_var_kw = any(p.kind is p.VAR_KEYWORD for p in params)
        accepted = [p.name for p in _keyword_params(factory) if p.name not in wired]
        unexpected = [k for k in kwargs if k not in accepted]
        if unexpected and not has_var_kw:
            raise TypeError(
                f"{self.kind} {name!r} got unexpected keyword argument(s) {_quoted(unexpected)}; "
                f"accepted: {', '.join(accepted) or '(none)'}"
            )
        return factory(*args, **kwargs)


def _parameters(factory: Callable[..., Any]) -> list[inspect.Parameter]:
    """The parameters a call of ``factory`` takes; for a class, its ``__init__``'s less ``self``.

    ``inspect.signature`` of a class already drops ``self`` (and follows an inherited
    ``__init__``); the name filter guards callables that still show it.
    """
    return [p for p in inspect.signature(factory).parameters.values() if p.name != "self"]


def _keyword_params(factory: Callable[..., Any]) -> list[inspect.Parameter]:
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return [p for p in _parameters(factory) if p.kind in kinds]


def _quoted(names: list[str]) -> str:
    return ", ".join(repr(n) for n in names)


BACKBONES = Registry("backbone")
FUSERS = Registry("fuser")
HEADS = Registry("head")
