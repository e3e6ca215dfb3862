"""What a recording keeps of the configuration: every source file (the ``base:`` chain) with
its text, and the resolved values (after the chain and any overrides), each with its unit."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml


def source_chain(path: Path, limit: int = 16) -> list[tuple[str, str]]:
    """(absolute path, text) of ``path`` and each file its ``base:`` names, top file first."""
    out: list[tuple[str, str]] = []
    p: Path | None = path.resolve()
    while p is not None and p.is_file() and len(out) < limit:
        text = p.read_text()
        out.append((str(p), text))
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError:
            break
        base = data.get("base") if isinstance(data, dict) else None
        p = (p.parent / base).resolve() if isinstance(base, str) else None
    return out


def resolved_values(cfg: Any, prefix: str = "") -> list[dict[str, Any]]:
    """Every leaf of a config dataclass: ``{"key", "value", "unit"}`` (SI units as stored;
    "" when dimensionless, null when not a quantity)."""
    rows: list[dict[str, Any]] = []
    for f in dataclasses.fields(cfg):
        meta = f.metadata
        if meta.get("internal"):
            continue
        key = meta.get("key", f.name)
        name = f"{prefix}{key}"
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            rows += resolved_values(v, name + ".")
        elif isinstance(v, tuple | list) and v and dataclasses.is_dataclass(v[0]):
            for i, item in enumerate(v):
                rows += resolved_values(item, f"{name}[{i}].")
        else:
            value = v if isinstance(v, bool | int | float | str) or v is None else repr(v)
            rows.append({"key": name, "value": value, "unit": meta.get("unit")})
    return rows
