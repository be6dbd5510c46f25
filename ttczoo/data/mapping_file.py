"""Reading the small YAML/JSON files a user writes by hand (calibrations, corrections).

JSON is read as JSON (YAML rejects a JSON file indented with tabs), YAML with one change from
PyYAML's YAML 1.1: a zero-padded number such as ``000012`` (a box file's frame number, a
recording named ``0001``) stays the text it is, instead of becoming the octal number 10.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml

__all__ = ["read_mapping_file"]


class _Loader(yaml.SafeLoader):
    """SafeLoader whose integers are YAML 1.2's: no octal from a leading zero, no sexagesimal."""


_INT = "tag:yaml.org,2002:int"
_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _INT]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    _INT,
    re.compile(r"^(?:[-+]?(?:0|[1-9][0-9_]*)|0x[0-9a-fA-F_]+|0o[0-7_]+)$"),
    list("-+0123456789"),
)


def read_mapping_file(path: Path) -> object:
    """The parsed content of a YAML or JSON file.

    Raises:
        ValueError: The file is neither (the message names the file and the parser's error).
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a text file ({e})") from None
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("{", "[")):
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            if path.suffix.lower() == ".json":
                raise ValueError(f"{path}: not valid JSON: {e}") from None
            # "{a: 1}" is YAML flow style, not JSON: fall through to YAML.
    try:
        return yaml.load(text, Loader=_Loader)  # a SafeLoader: no arbitrary objects
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML/JSON: {e}") from None
