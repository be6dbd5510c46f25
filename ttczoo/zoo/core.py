"""Finding, fetching, verifying and loading zoo entries by name.

    zoo/<name>.yaml ──info──► Manifest ──entry_file──► verified local .safetensors ──load──► module

Where an entry's file comes from, in order: ``file.path`` inside the zoo folder (shipped with
ttczoo), the cache ``$TTCZOO_HOME/zoo/<name>/`` (downloaded or imported before), ``file.url``
(downloaded into the cache, unless offline). Every file is hashed before it is used; nothing is
unpickled: the file must be safetensors.
"""

from __future__ import annotations

import builtins
import difflib
import json
import os
import sysconfig
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.manifest import Manifest, read_manifest
from ttczoo.zoo.store import fetch, normal_sha256, sha256_file, verify_file, zoo_cache_dir

if TYPE_CHECKING:  # torch is imported when a file is loaded, so listing the zoo stays light
    import torch
    from torch import Tensor, nn

__all__ = [
    "ARCHITECTURE_KEYS",
    "FITTED_KEYS",
    "architecture_of",
    "IMPORTED",
    "build_model",
    "cached_file",
    "entry_config",
    "entry_config_yaml",
    "fitted_of",
    "entry_file",
    "get",
    "import_record",
    "info",
    "list",
    "load",
    "load_into",
    "load_state",
    "manifests",
    "record_import",
    "resolve_weights",
    "verify",
    "zoo_dirs",
]

#: A ttcnet manifest's model fields that are TTCModule arguments (the entry's config).
ARCHITECTURE_KEYS = (
    "backbone",
    "backbone_args",
    "fuser",
    "fuser_args",
    "head",
    "head_args",
    "num_frames",
    "horizon_s",
)

#: A ttcnet manifest's model fields fitted on validation after training (TTCModule arguments
#: too): the calibrated interval level and the alarm threshold, for heads that have them.
FITTED_KEYS = ("calibrated_level", "event_threshold")


def fitted_of(config: dict) -> dict:
    """The fitted keywords (:data:`FITTED_KEYS`) a config holds, where set."""
    return {k: config[k] for k in FITTED_KEYS if config.get(k) is not None}


def architecture_of(config: dict) -> dict:
    """The architecture keywords (``create_model``'s, under the same names) a config holds."""
    return {k: config[k] for k in ARCHITECTURE_KEYS if k in config}


#: Side file of an imported entry: the hash recorded when the user converted their copy.
IMPORTED = "imported.json"
_SAFETENSORS_SUFFIX = ".safetensors"


#: The shipped zoo in a source checkout (``zoo/`` beside the package).
SOURCE_ZOO = Path(__file__).resolve().parents[2] / "zoo"
#: Where a wheel puts it, under an installation prefix (pyproject's ``data-files``).
INSTALLED_ZOO = Path("share", "ttczoo", "zoo")


def _installed_zoos() -> builtins.list[Path]:
    """Candidate ``<prefix>/share/ttczoo/zoo`` folders of an installed ttczoo."""
    prefixes = [sysconfig.get_path("data"), sysconfig.get_path("data", f"{os.name}_user")]
    here = Path(__file__).resolve().parents
    # <prefix>/lib/pythonX.Y/site-packages/ttczoo/zoo/core.py, or <prefix>/Lib/site-packages/...
    prefixes += [str(here[5]) if len(here) > 5 else None, str(here[4]) if len(here) > 4 else None]
    return [Path(p) / INSTALLED_ZOO for p in prefixes if p]


def zoo_dirs() -> builtins.list[Path]:
    """Folders holding manifests: ``$TTCZOO_ZOO_DIR`` (``os.pathsep``-separated), else the
    shipped zoo (``zoo/`` of a source checkout, or ``<prefix>/share/ttczoo/zoo`` of a wheel)."""
    env = os.environ.get("TTCZOO_ZOO_DIR")
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p]
    if SOURCE_ZOO.is_dir():
        return [SOURCE_ZOO]
    found = next((p for p in _installed_zoos() if p.is_dir()), None)
    return [found or SOURCE_ZOO]  # none: the source path, for the messages


def manifests(
    *, strict: bool = False, skipped: builtins.list[str] | None = None
) -> dict[str, Manifest]:
    """Every manifest of the zoo folders by name (the first folder wins a duplicate name).

    A manifest that cannot be read is skipped, so one broken file in ``$TTCZOO_ZOO_DIR`` does not
    hide the rest: its error (file and field) is appended to ``skipped`` when given, else
    issued as a warning; ``strict`` raises it instead.
    """
    out: dict[str, Manifest] = {}
    broken: set[str] = set()  # a broken first copy still wins its name, as in info()
    for folder in zoo_dirs():
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.yaml")):
            name = path.name.removesuffix(".yaml")
            if name in out or name in broken:
                continue
            try:
                out[name] = read_manifest(path)
            except ZooError as e:
                if strict:
                    raise
                broken.add(name)
                if skipped is None:
                    warnings.warn(f"skipped a zoo manifest: {e}", stacklevel=2)
                else:
                    skipped.append(str(e))
    return out


def list() -> builtins.list[str]:  # noqa: A001 - the zoo's API is ttczoo.zoo.list()
    """Names of all zoo entries, sorted."""
    return sorted(manifests())


def info(name: str) -> Manifest:
    """The manifest of entry ``name``; an unknown name lists close matches."""
    for folder in zoo_dirs() if _is_plain_name(name) else []:
        path = folder / f"{name}.yaml"
        if path.is_file():
            return read_manifest(path)
    known = list()
    close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ZooError(
        f"unknown zoo entry {name!r}{hint} (entries: {', '.join(known) or 'none'}; "
        "python -m ttczoo zoo list)"
    )


def _is_plain_name(name: str) -> bool:
    """An entry name, not a path: ``info("../x")`` must not read a manifest outside the zoo."""
    seps = [s for s in ("/", os.sep, os.altsep) if s]
    return bool(name) and not str(name).startswith(".") and not any(s in name for s in seps)


def _cache_dir(manifest: Manifest) -> Path:
    if not _is_plain_name(manifest.name):  # validated manifests never get here
        raise ZooError(f"zoo entry name {manifest.name!r} is not a plain name")
    return zoo_cache_dir() / manifest.name


def cached_file(manifest: Manifest) -> Path:
    """Where the entry's file lives in the cache (it may not be there yet)."""
    ref = manifest.file.get("url") or manifest.file.get("path") or f"{manifest.name}.safetensors"
    filename = Path(str(ref).split("?")[0]).name or f"{manifest.name}{_SAFETENSORS_SUFFIX}"
    if manifest.needs_import:
        filename = f"{manifest.name}{_SAFETENSORS_SUFFIX}"
    return _cache_dir(manifest) / filename


def _shipped_file(manifest: Manifest) -> Path | None:
    path = manifest.file.get("path")
    if not path or manifest.source is None:
        return None
    folder = manifest.source.parent.resolve()
    shipped = (folder / path).resolve()
    if not shipped.is_relative_to(folder):
        raise ZooError(
            f"{manifest.source}: 'file.path' {path!r} leaves the manifest's folder; a shipped "
            "file sits beside its manifest (use 'file.url' for anything else)"
        )
    return shipped


def import_record(manifest: Manifest) -> dict | None:
    """What ``zoo import`` recorded for the entry's cached file (source, hash, mean), if any.

    Raises:
        ZooError: The record exists but is not a JSON object.
    """
    record = _cache_dir(manifest) / IMPORTED
    if not record.is_file():
        return None
    try:
        data = json.loads(record.read_text())
    except ValueError as e:
        data, problem = None, e
    else:
        problem = f"holds a {type(data).__name__}, not an object"
    if not isinstance(data, dict):
        raise ZooError(_bad_record(manifest, record, problem))
    return data


def _bad_record(manifest: Manifest, record: Path, problem: object) -> str:
    return (
        f"zoo entry {manifest.name!r}: its import record {record} is unreadable ({problem}); "
        "import the file again (python -m ttczoo zoo import ...)"
    )


def _imported_hash(manifest: Manifest) -> tuple[str, int] | None:
    data = import_record(manifest)
    if data is None:
        return None
    record = _cache_dir(manifest) / IMPORTED
    try:
        sha, size = normal_sha256(data["sha256"]), int(data["size"])
    except (ValueError, KeyError, TypeError) as e:
        raise ZooError(_bad_record(manifest, record, repr(e))) from e
    if sha is None:
        raise ZooError(
            _bad_record(manifest, record, f"sha256 {data['sha256']!r} is not 64 hex digits")
        )
    return sha, size


def entry_file(name: str | Manifest, *, download: bool = True, progress: bool = True) -> Path:
    """A local, hash-verified copy of the entry's file.

    Args:
        name: Entry name or its manifest.
        download: Fetch a missing file from ``file.url`` into the cache.
        progress: Show a download progress bar.

    Raises:
        ZooError: No file (says where to put one, or how to import it), a hash mismatch (a bad
            cached copy is deleted), offline with nothing cached.
    """
    manifest = name if isinstance(name, Manifest) else info(name)
    sha, size = manifest.file.get("sha256"), manifest.file.get("size")
    shipped = _shipped_file(manifest)
    if shipped is not None and shipped.is_file():
        verify_file(shipped, sha, entry=manifest.name, size=size)  # never delete a shipped file
        return shipped
    target = cached_file(manifest)
    if manifest.needs_import:
        recorded = _imported_hash(manifest)
        if recorded is None or not target.is_file():
            imp = manifest.file["import"]
            raise ZooError(
                f"zoo entry {manifest.name!r} is not redistributable: download it from the "
                f"authors ({imp.get('source', 'see the manifest')}), then run "
                f"`python -m ttczoo zoo import {imp['converter']} FILE"
                + (f" --mean {imp['mean']}" if "mean" in imp else "")
                + f" --name {manifest.name}` (it converts it into {target})"
            )
        verify_file(target, recorded[0], entry=manifest.name, size=recorded[1], delete_bad=True)
        return target
    url = manifest.file.get("url")
    if target.is_file() and (url is None or not download):
        verify_file(target, sha, entry=manifest.name, size=size, delete_bad=True)
        return target
    if url is None:
        where = shipped if shipped is not None else target
        raise ZooError(f"zoo entry {manifest.name!r}: its file is missing; put it at {where}")
    if not download:
        raise ZooError(
            f"zoo entry {manifest.name!r} is not in the cache ({target}); "
            f"run `python -m ttczoo zoo get {manifest.name}`"
        )
    # fetch returns a good cached copy at once and replaces a bad one.
    return fetch(url, target, sha256=sha, entry=manifest.name, size=size, progress=progress)


def get(name: str, *, progress: bool = True) -> Path:
    """Fetch entry ``name`` into the cache (or find its shipped file) and verify it."""
    return entry_file(name, download=True, progress=progress)


def _require_safetensors(path: Path, entry: str) -> None:
    """Refuse, unread, an entry's file that is not safetensors (by its content, not its name)."""
    from ttczoo.models.weights import weights_format

    if weights_format(path) != "safetensors":
        raise ZooError(
            f"zoo entry {entry!r}: {path} is not a safetensors file; zoo files are never "
            "unpickled. Convert a checkpoint with `python -m ttczoo zoo add` or "
            "`python -m ttczoo zoo import`"
        )


def load_state(path: Path, entry: str) -> dict[str, Tensor]:
    """The tensors of an entry's safetensors file; anything else (a pickle) is refused unread."""
    from ttczoo.models.weights import read_weights

    _require_safetensors(path, entry)
    try:
        return read_weights(path, what=f"zoo entry {entry!r}")
    except ValueError as e:
        raise ZooError(
            f"zoo entry {entry!r}: {e}; zoo files are never unpickled. Convert a checkpoint "
            "with `python -m ttczoo zoo add` or `python -m ttczoo zoo import`"
        ) from e


def entry_config(name: str | Manifest) -> dict:
    """Zoo entry ``name`` as a config: its architecture and ``init_weights: zoo:NAME``.

    The ``model`` section of a TTCModule config, as ``--config zoo:NAME`` reads it; a later config
    or dotted override changes any of it (the weights must still fit).

    Raises:
        ZooError: For an entry that is not a whole TTCNet (a backbone or DroNet).
    """
    manifest = name if isinstance(name, Manifest) else info(name)
    if manifest.kind != "ttcnet":
        raise ZooError(
            f"zoo entry {manifest.name!r} holds a {manifest.kind}, not a whole TTCNet; use it "
            "as a backbone initialisation: "
            f"model.backbone_args: {{pretrained: zoo:{manifest.name}}}"
        )
    m = manifest.model
    return {"model": {**architecture_of(m), **fitted_of(m), "init_weights": f"zoo:{manifest.name}"}}


def entry_config_yaml(name: str | Manifest) -> str:
    """:func:`entry_config` as YAML text, with a comment naming the entry."""
    manifest = name if isinstance(name, Manifest) else info(name)
    header = f"# zoo entry {manifest.name}: {manifest.description}\n"
    return header + yaml.safe_dump(entry_config(manifest), sort_keys=False, width=100)


def build_model(manifest: Manifest) -> nn.Module:
    """The entry's architecture, randomly initialised (no file read)."""
    from ttczoo.models import BACKBONES, create_model
    from ttczoo.models.backbones.resnet8 import DroNet

    m = manifest.model
    try:
        if manifest.kind == "ttcnet":
            return create_model(target_mean=m["target_mean"], **architecture_of(m))
        if manifest.kind == "backbone":
            return BACKBONES.build(m["backbone"], **(m.get("backbone_args") or {}))
        return DroNet(**(m.get("backbone_args") or {}))
    except (KeyError, TypeError, ValueError) as e:
        raise ZooError(f"zoo entry {manifest.name!r}: cannot build its architecture: {e}") from e


def load_into(module: nn.Module, state: dict[str, Tensor], manifest: Manifest, path: Path) -> None:
    """Load an entry's tensors into its architecture; every key and shape must fit."""
    from ttczoo.models.weights import WeightLayout, load_weights

    layout = WeightLayout(what=f"{manifest.kind} {_describe(manifest)}", strict=True)
    try:
        load_weights(module, state, layout, source=path)
    except ValueError as e:
        raise ZooError(f"zoo entry {manifest.name!r}: {e}") from e


def _describe(manifest: Manifest) -> str:
    m = manifest.model
    if manifest.kind == "ttcnet":
        return f"{m['backbone']} + {m['fuser']} + {m['head']}, {m['num_frames']} frames"
    return m.get("backbone", "DroNet")


def load(
    name: str, *, device: str | torch.device | None = None, progress: bool = True
) -> nn.Module:
    """The entry's model with its weights, in eval mode.

    ``ttcnet`` entries give a :class:`~ttczoo.models.TTCNet` ready for ``(B, T, C, H, W)``
    uint8 or normalised float clips (``net.input_spec``, ``net.num_frames``); ``backbone``
    entries the backbone; ``dronet`` DroNet's steering + collision net. The manifest is attached
    as ``model.zoo_manifest``.
    """
    manifest = info(name)
    path = entry_file(manifest, progress=progress)
    model = build_model(manifest)
    load_into(model, load_state(path, manifest.name), manifest, path)
    model.zoo_manifest = manifest
    model.eval()
    return model.to(device) if device is not None else model


def resolve_weights(name: str) -> str:
    """``zoo:NAME`` -> the verified local safetensors file of entry NAME (a weights source)."""
    path = entry_file(info(name))
    _require_safetensors(path, name)
    return str(path)


def verify(*, progress: bool = False) -> builtins.list[tuple[str, Path | None, str]]:
    """Re-hash every shipped and cached file of every entry.

    Returns:
        ``(entry, file, status)`` per entry: ``ok``, ``missing`` (nothing local yet),
        ``deleted: ...`` (a cached copy that no longer matched), or ``BAD: ...`` (a shipped file).
    """
    rows = []
    for name, manifest in sorted(manifests(strict=True).items()):
        shipped = _shipped_file(manifest)
        target = cached_file(manifest)
        path = shipped if shipped is not None and shipped.is_file() else target
        if not path.is_file():
            rows.append((name, None, "missing"))
            continue
        try:
            if manifest.needs_import:
                recorded = _imported_hash(manifest)
                if recorded is None:
                    # Nothing to check it against: like a bad copy, it goes (the cache's own).
                    path.unlink(missing_ok=True)
                    raise ZooError(
                        f"zoo entry {name}: {path} has no import record ({IMPORTED}); it was "
                        "deleted; import it again"
                    )
                verify_file(path, recorded[0], entry=name, size=recorded[1], delete_bad=True)
            else:
                verify_file(
                    path,
                    manifest.file["sha256"],
                    entry=name,
                    size=manifest.file.get("size"),
                    delete_bad=path != shipped,
                )
            rows.append((name, path, "ok"))
        except ZooError as e:
            # A bad cached copy is deleted; a shipped file, or one behind a broken record, stays.
            rows.append((name, path, ("BAD: " if path.exists() else "deleted: ") + str(e)))
    return rows


def record_import(manifest: Manifest, path: Path, source: Path, **details) -> None:
    """Remember the hash of a file converted into the cache by ``zoo import``."""
    from ttczoo.models.weights import write_atomically

    record = {"sha256": sha256_file(path), "size": path.stat().st_size, "source": str(source)}
    record.update(details)
    text = json.dumps(record, indent=2)
    write_atomically(path.parent / IMPORTED, lambda tmp: tmp.write_text(text), what="import record")
