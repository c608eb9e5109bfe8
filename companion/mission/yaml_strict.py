"""The mission YAML parser: a safe loader that rejects duplicate keys.

It also reads 1e-3 as a float; syntax errors name the line and column.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from companion.errors import MissionError


# --------------------------------------------------------------------------- YAML
class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys and reads ``1e-3`` as a float (YAML 1.2)."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in out:
            m = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", m)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def parse_yaml(text_: str, source: str) -> Any:
    """Parse mission YAML; a syntax error or duplicate key is a MissionError naming ``source``."""
    try:
        return yaml.load(text_, Loader=_StrictLoader)  # noqa: S506 - safe loader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source} line {mark.line + 1}, column {mark.column + 1}" if mark else source
        what = exc.problem or str(exc)
        ctx = f" ({exc.context})" if exc.context else ""
        raise MissionError("", f"{where}: invalid YAML: {what}{ctx}") from exc
    except yaml.YAMLError as exc:  # pragma: no cover - non-marked errors are rare
        raise MissionError("", f"{source}: invalid YAML: {exc}") from exc
