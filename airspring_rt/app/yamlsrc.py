"""YAML reading that remembers where every value came from.

Configuration and scenario errors must name the file and the line. PyYAML's composer keeps a
mark on every node; this module turns the node tree into plain Python values plus a map from
dotted key paths (``spring.design_height``, ``timeline[3].at``) to 1-based line numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from airspring_rt.errors import ConfigError


@dataclass
class Located:
    """A parsed YAML document and the line of each key path in it."""

    file: str
    data: Any
    lines: dict[str, int] = field(default_factory=dict)

    def line(self, path: str) -> int | None:
        # Fall back to the nearest enclosing path that has a line.
        p = path
        while p:
            if p in self.lines:
                return self.lines[p]
            cut = max(p.rfind("."), p.rfind("["))
            p = p[:cut] if cut > 0 else ""
        return self.lines.get("")  # the document itself

    def error(self, path: str, problem: str, **kw: Any) -> ConfigError:
        return ConfigError(self.file, path, problem, line=self.line(path), **kw)


_constructor = yaml.SafeLoader


def _convert(node: yaml.Node, path: str, lines: dict[str, int], file: str) -> Any:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise ConfigError(
                    file,
                    path,
                    "mapping keys must be plain words",
                    line=key_node.start_mark.line + 1,
                )
            key = str(key_node.value)
            sub = f"{path}.{key}" if path else key
            if key in out:
                raise ConfigError(file, sub, "key given twice", line=key_node.start_mark.line + 1)
            lines[sub] = key_node.start_mark.line + 1
            out[key] = _convert(value_node, sub, lines, file)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(item, f"{path}[{i}]", lines, file) for i, item in enumerate(node.value)]
    assert isinstance(node, yaml.ScalarNode)
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.dispose()


def load_yaml(path: str | Path) -> Located:
    """Read one YAML file; any syntax problem becomes a :class:`ConfigError` with its line."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(file, "", f"cannot read file ({exc.strerror})") from exc
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(file, "", f"not valid YAML: {exc}", line=line) from exc
    lines: dict[str, int] = {}
    data = {} if node is None else _convert(node, "", lines, file)
    return Located(file, data, lines)
