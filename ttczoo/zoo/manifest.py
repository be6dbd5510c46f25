"""Zoo manifests: one YAML file per checkpoint, validated, versioned, migrated.

A manifest says everything needed to rebuild, verify and judge a checkpoint without opening it:

    format_version: 3
    name: resnet8_concat6.synth          # architecture.tag
    description: one line
    kind: ttcnet                          # ttcnet | backbone | dronet
    model: {backbone, backbone_args, fuser, fuser_args, head, head_args, num_frames,
            target_mean, horizon_s, parameters,    # other kinds: KIND_MODEL_FIELDS
            calibrated_level, event_threshold}     # fitted on validation, where the head has them
                                          # (backbone_args hold the input's image_size)
    input: {image_size: [H, W], fps, frame_stride, channels, channel_order, mean, std}
    file: {path: X.safetensors | url: https://..., sha256, size, format: safetensors,
           import: {converter, mean, source}}          # import: converted from an authors' release
    trained_on: {data, config, ttczoo_version, commit}
    metrics: {benchmark, split, samples, mae_s, std_s, baseline_mae_s, buckets: {"0-1": ...},
              nll, coverage90, coverage90_calibrated, concordance,
              detection: {auroc, average_precision, threshold, recall, precision,
                          false_alarms_per_min, event_windows, event_free_windows}}
                                                       # computed by `zoo add`, never typed
    licence: MIT
    citation: ...

A ttcnet entry's ``model`` section is a TTCModule config (``zoo config NAME`` prints it with
``init_weights: zoo:NAME``); ``input`` describes the same input for a reader. Format 1 (the
first, flat layout: ``backbone``, ``num_frames``, ``file`` as a string, ``sha256``, ``mae_s`` at
the top level) and format 2 (the image size in ``input`` only) are read through :func:`migrate`.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ttczoo.task import FPS, HORIZON_S
from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.store import normal_sha256

__all__ = [
    "FORMAT_VERSION",
    "KINDS",
    "Manifest",
    "migrate",
    "read_manifest",
    "validate",
    "write_manifest",
]

FORMAT_VERSION = 3
KINDS = ("ttcnet", "backbone", "dronet")

_TOP_REQUIRED = ("name", "description", "kind", "model", "input", "file", "licence", "citation")
_TOP_OPTIONAL = ("format_version", "trained_on", "metrics")
KIND_MODEL_FIELDS = {
    "ttcnet": ("backbone", "fuser", "head", "num_frames", "target_mean", "parameters"),
    "backbone": ("backbone", "parameters"),
    "dronet": ("parameters",),
}
_INPUT_REQUIRED = ("image_size", "channels", "mean", "std")
_FILE_REQUIRED = ("sha256", "format")
_METRICS_REQUIRED = ("benchmark", "split", "samples", "mae_s")
#: An entry name: it names the manifest file and the cache folder, so no path characters.
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
#: Metrics that are a number or null (a run whose MAE is NaN publishes null).
_METRIC_NUMBERS = (
    "mae_s",
    "std_s",
    "baseline_mae_s",
    "nll",
    "coverage90",
    "coverage90_calibrated",
    "concordance",
)


@dataclass
class Manifest:
    """A validated manifest (current format) and where it came from.

    Attributes:
        data: The manifest's fields, current format.
        source: The YAML file it was read from (None when built in memory).
        migrated_from: The format version of the file when it was older, else None.
    """

    data: dict[str, Any]
    source: Path | None = None
    migrated_from: int | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def kind(self) -> str:
        return self.data["kind"]

    @property
    def model(self) -> dict[str, Any]:
        return self.data["model"]

    @property
    def input(self) -> dict[str, Any]:
        return self.data["input"]

    @property
    def file(self) -> dict[str, Any]:
        return self.data["file"]

    @property
    def metrics(self) -> dict[str, Any] | None:
        return self.data.get("metrics")

    @property
    def description(self) -> str:
        return self.data["description"]

    @property
    def licence(self) -> str:
        return self.data["licence"]

    @property
    def num_frames(self) -> int:
        return int(self.model.get("num_frames", 1))

    @property
    def image_size(self) -> tuple[int, int]:
        size = self.input["image_size"]
        return (int(size), int(size)) if isinstance(size, int) else (int(size[0]), int(size[1]))

    @property
    def needs_import(self) -> bool:
        """The file is not redistributable: a user converts the authors' release into the cache."""
        return "import" in self.file and not self.file.get("sha256")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.data, sort_keys=False, allow_unicode=True, width=100)


def _where(source: Path | str | None) -> str:
    return f"manifest {source}" if source else "manifest"


def validate(data: Any, source: Path | str | None = None) -> dict[str, Any]:
    """Check a current-format manifest; raise ZooError naming the first missing or bad field."""
    where = _where(source)
    if not isinstance(data, dict):
        raise ZooError(f"{where}: expected a mapping of fields, got {type(data).__name__}")
    for key in _TOP_REQUIRED:
        if key not in data or data[key] is None:
            raise ZooError(f"{where}: missing field '{key}'")
    unknown = sorted(set(data) - set(_TOP_REQUIRED) - set(_TOP_OPTIONAL))
    if unknown:
        raise ZooError(f"{where}: unknown field(s) {', '.join(map(repr, unknown))}")
    name = data["name"]
    if not isinstance(name, str) or not NAME_RE.fullmatch(name) or name.endswith("."):
        raise ZooError(
            f"{where}: 'name' must be letters, digits and . _ + - (not starting with . or "
            f"ending with it), got {name!r}"
        )
    if data["kind"] not in KINDS:
        raise ZooError(
            f"{where}: field 'kind' must be one of {', '.join(KINDS)}, got {data['kind']!r}"
        )
    for section in ("model", "input", "file"):
        if not isinstance(data[section], dict):
            raise ZooError(f"{where}: field '{section}' must be a mapping")
    for key in KIND_MODEL_FIELDS[data["kind"]]:
        if key not in data["model"]:
            raise ZooError(f"{where}: missing field 'model.{key}'")
    for key in _INPUT_REQUIRED:
        if key not in data["input"]:
            raise ZooError(f"{where}: missing field 'input.{key}'")
    file = data["file"]
    if "path" not in file and "url" not in file and "import" not in file:
        raise ZooError(f"{where}: missing field 'file.path' (or 'file.url', or 'file.import')")
    for key in _FILE_REQUIRED:
        if key not in file:
            raise ZooError(f"{where}: missing field 'file.{key}'")
    if file["format"] != "safetensors":
        raise ZooError(f"{where}: 'file.format' must be safetensors, got {file['format']!r}")
    if not file["sha256"] and "import" not in file:
        raise ZooError(f"{where}: field 'file.sha256' is empty (only imported entries may omit it)")
    sha = file["sha256"]
    if sha and normal_sha256(sha) is None:
        raise ZooError(f"{where}: 'file.sha256' must be a sha256 (64 hex digits), got {sha!r}")
    size = file.get("size")
    if size is not None and (not isinstance(size, int) or isinstance(size, bool) or size < 0):
        raise ZooError(f"{where}: 'file.size' must be a number of bytes, got {size!r}")
    args = data["model"].get("backbone_args")
    if args is not None and not isinstance(args, dict):
        raise ZooError(f"{where}: 'model.backbone_args' must be a mapping, got {args!r}")
    size = (args or {}).get("image_size")
    if size is not None:
        listed = data["input"]["image_size"]
        listed = listed if isinstance(listed, int) else listed[0]
        if size != listed:
            raise ZooError(
                f"{where}: 'model.backbone_args.image_size' is {size} but 'input.image_size' "
                f"says {listed}"
            )
    level, threshold = data["model"].get("calibrated_level"), data["model"].get("event_threshold")
    if level is not None and not (_is_number(level) and 0.0 < level <= 1.0):
        raise ZooError(f"{where}: 'model.calibrated_level' must be in (0, 1], got {level!r}")
    if threshold is not None and not (_is_number(threshold) and 0.0 <= threshold <= 1.0):
        raise ZooError(f"{where}: 'model.event_threshold' must be in [0, 1], got {threshold!r}")
    parameters = data["model"]["parameters"]  # required for every kind
    if not _is_count(parameters):
        raise ZooError(f"{where}: 'model.parameters' must be a count, got {parameters!r}")
    metrics = data.get("metrics")
    if metrics is not None:
        if not isinstance(metrics, dict):
            raise ZooError(f"{where}: field 'metrics' must be a mapping")
        for key in _METRICS_REQUIRED:
            if key not in metrics:
                raise ZooError(f"{where}: missing field 'metrics.{key}'")
        if metrics["samples"] is not None and not _is_count(metrics["samples"]):  # None: unknown
            raise ZooError(
                f"{where}: 'metrics.samples' must be a count, got {metrics['samples']!r}"
            )
        for key in _METRIC_NUMBERS:
            value = metrics.get(key)
            if value is not None and not _is_number(value):
                raise ZooError(f"{where}: 'metrics.{key}' must be a number, got {value!r}")
        detection = metrics.get("detection")
        if detection is not None:
            if not isinstance(detection, dict):
                raise ZooError(f"{where}: 'metrics.detection' must be a mapping")
            for key, value in detection.items():
                if key != "threshold_from" and value is not None and not _is_number(value):
                    raise ZooError(
                        f"{where}: 'metrics.detection.{key}' must be a number, got {value!r}"
                    )
        buckets = metrics.get("buckets") or {}
        if not isinstance(buckets, dict):
            raise ZooError(f"{where}: 'metrics.buckets' must be a mapping")
        for label, bucket in buckets.items():
            ok = isinstance(bucket, dict) and _is_count(bucket.get("samples"))
            if not ok or not (bucket.get("mae_s") is None or _is_number(bucket["mae_s"])):
                raise ZooError(
                    f"{where}: 'metrics.buckets.{label}' must hold samples (a count) and "
                    f"mae_s (a number or null), got {bucket!r}"
                )
    return data


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def migrate(data: dict[str, Any], source: Path | str | None = None) -> tuple[dict[str, Any], int]:
    """Bring a manifest of any known format to the current one.

    Returns:
        The current-format fields and the format version the input had.
    """
    where = _where(source)
    version = data.get("format_version", 1)
    # bool is an int to Python, but `format_version: true` is no version.
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ZooError(f"{where}: 'format_version' must be a positive integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise ZooError(
            f"{where}: format_version {version} is newer than this ttczoo reads "
            f"({FORMAT_VERSION}); upgrade ttczoo"
        )
    out = copy.deepcopy(data)
    if version == 1:
        out = _from_v1(out, where)
    if version <= 2:
        _image_size_into_backbone_args(out)
    # First, as write_manifest puts it, so a migrated manifest shows like a current one.
    out = {
        "format_version": FORMAT_VERSION,
        **{k: v for k, v in out.items() if k != "format_version"},
    }
    return out, version


def _from_v1(old: dict[str, Any], where: str) -> dict[str, Any]:
    """Format 1 was flat: architecture, file and one MAE at the top level."""
    for key in ("name", "backbone", "num_frames", "image_size", "file", "sha256"):
        if key not in old:
            hint = ""
            if "model" in old or "kind" in old:
                hint = (
                    f" (it has no format_version, so it was read as format 1; a manifest of "
                    f"the current format says format_version: {FORMAT_VERSION})"
                )
            raise ZooError(f"{where} (format 1): missing field '{key}'{hint}")
    size = int(old["image_size"])
    model = {
        "backbone": old["backbone"],
        "backbone_args": dict(old.get("backbone_args") or {}),
        "fuser": old.get("fuser", "concat"),
        "fuser_args": dict(old.get("fuser_args") or {}),
        "head": old.get("head", "regression"),
        "head_args": dict(old.get("head_args") or {}),
        "num_frames": int(old["num_frames"]),
        "target_mean": float(old.get("target_mean", 0.0)),
        "horizon_s": float(old.get("horizon_s", HORIZON_S)),
    }
    file_ref = str(old["file"])
    is_url = "://" in file_ref
    file = {"url" if is_url else "path": file_ref, "sha256": old["sha256"]}
    file.update(size=old.get("size"), format="safetensors")
    new: dict[str, Any] = {
        "name": old["name"],
        "description": old.get("description", ""),
        "kind": "ttcnet",
        "model": model,
        # Format 1 did not record the input spec: it is the backbone's own, filled in on load.
        "input": {
            "image_size": [size, size],
            "fps": float(old.get("fps", FPS)),
            "frame_stride": 1,
        },
        "file": file,
        "licence": old.get("licence", "unknown"),
        "citation": old.get("citation", ""),
    }
    if "trained_on" in old:
        new["trained_on"] = {"data": old["trained_on"]}
    if "mae_s" in old:
        new["metrics"] = {
            "benchmark": old.get("benchmark", old.get("trained_on", "unknown")),
            "split": "test",
            "samples": old.get("samples"),
            "mae_s": float(old["mae_s"]),
        }
    return new


def _image_size_into_backbone_args(data: dict[str, Any]) -> None:
    """Format 3 keeps the input size where the backbone takes it: ``backbone_args.image_size``."""
    model, size = data.get("model"), (data.get("input") or {}).get("image_size")
    if not isinstance(model, dict) or size is None:
        return
    args = model.get("backbone_args")
    args = dict(args) if isinstance(args, dict) else {}
    args.setdefault("image_size", int(size if isinstance(size, int) else size[0]))
    model["backbone_args"] = args


def complete_input(data: dict[str, Any], spec) -> None:
    """Fill the input fields format 1 lacked from the built model's ``InputSpec``."""
    inp = data["input"]
    inp.setdefault("channels", spec.channels)
    inp.setdefault("channel_order", "rgb" if spec.channels == 3 else "gray")
    inp.setdefault("mean", list(spec.mean))
    inp.setdefault("std", list(spec.std))


def read_manifest(path: Path | str) -> Manifest:
    """Read, migrate and validate one manifest file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        raise ZooError(f"manifest {path}: not valid YAML: {e}") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ZooError(f"manifest {path}: cannot be read: {e}") from e
    if not isinstance(data, dict):
        raise ZooError(f"manifest {path}: expected a mapping of fields")
    try:
        data, version = migrate(data, path)
        if version < 2:
            _fill_from_model(data, path)
    except ZooError:
        raise
    except Exception as e:  # a format-1 value of the wrong type, an architecture that fails
        raise ZooError(f"manifest {path} (format 1): cannot migrate it: {e!r}") from e
    validate(data, path)
    expected = path.name.removesuffix(".yaml")
    if data["name"] != expected:
        raise ZooError(f"manifest {path}: name {data['name']!r} differs from its file name")
    return Manifest(data, source=path, migrated_from=version if version < FORMAT_VERSION else None)


def _fill_from_model(data: dict[str, Any], path: Path) -> None:
    """Parameters and the input spec of a migrated entry, from its architecture."""
    from ttczoo.models import create_model
    from ttczoo.zoo.core import architecture_of

    try:
        net = create_model(**architecture_of(data["model"]))
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise ZooError(f"manifest {path}: cannot build its architecture: {e}") from e
    data["model"].setdefault("parameters", sum(p.numel() for p in net.parameters()))
    complete_input(data, net.input_spec)


def write_manifest(manifest: Manifest | dict[str, Any], path: Path | str) -> Path:
    """Validate and write a manifest atomically (a temporary file, then a rename).

    Raises:
        ZooError: The manifest is not valid.
        OSError: The write failed (a full disk), naming the file; a manifest already there is
            unchanged and no temporary file is left.
    """
    from ttczoo.models.weights import write_atomically  # torch: only when writing

    data = manifest.data if isinstance(manifest, Manifest) else manifest
    data = {
        "format_version": FORMAT_VERSION,
        **{k: v for k, v in data.items() if k != "format_version"},
    }
    validate(data, path)
    text = Manifest(data).to_yaml()
    return write_atomically(
        path, lambda tmp: tmp.write_text(text, encoding="utf-8"), what="manifest"
    )
