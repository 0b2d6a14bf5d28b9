"""Reading the YAML files the project reads (study files, the intervention spaces, a run's config.yaml) with
PyYAML's safe loader, except that a key given twice in one mapping is an error instead of the last one
silently winning: a copied block with one setting changed must not replace the block it was copied from.

    load_yaml(path)   # YamlFileError("conf/study/x.yaml: line 12: duplicate key 'scratch' (first on line 4)")
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class YamlFileError(ValueError):
    """A YAML file that cannot be read: bad syntax, a duplicate key, or unreadable bytes; names the file and line."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first_line: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *base` may be overridden key by key
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                seen = key in first_line
            except TypeError:  # an unhashable key: the base class reports it
                break
            if seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {first_line[key] + 1})", key_node.start_mark)
            first_line[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _UniqueKeyLoader.construct_mapping)


def parse_yaml(text: str, name: str = "<string>") -> Any:
    """The YAML document in `text`; YamlFileError naming `name` and the line on bad syntax or a duplicate key."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = f"line {mark.line + 1}: " if mark is not None else ""
        raise YamlFileError(f"{name}: {line}{err.problem or err.context}") from None
    except yaml.YAMLError as err:
        raise YamlFileError(f"{name}: not valid YAML: {err}") from None


def load_yaml(path: str | Path) -> Any:
    """The YAML document in the file at `path` (see parse_yaml); OSError if it cannot be opened."""
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError as err:
        raise YamlFileError(f"{path}: not a text file ({err.reason} at byte {err.start})") from None
    return parse_yaml(text, str(path))
