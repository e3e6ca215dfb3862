"""docs/SAFETY.md's tables are generated from the code and must agree with it."""

from __future__ import annotations

import importlib.util
import re
import sys
from types import ModuleType

from airspring_rt.app.safety_docs import render
from airspring_rt.safety.docs import (
    DETECTING,
    DETECTION_COLUMNS,
    detection_table,
    parse_detection_block,
)
from airspring_rt.safety.table import NAMES
from tests.conftest import ROOT


def test_safety_md_is_generated_from_the_code() -> None:
    old, new = render()
    assert old == new, "docs/SAFETY.md is out of date: run python -m airspring_rt.app.safety_docs"
    for name in NAMES:
        assert f"`{name}`" in old


def _bench_detection() -> ModuleType:
    path = ROOT / "benchmarks" / "bench_detection.py"
    spec = importlib.util.spec_from_file_location("bench_detection", path)
    assert spec is not None and spec.loader is not None
    mod = sys.modules.get(spec.name)
    if mod is None:
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # its dataclasses look their module up
        spec.loader.exec_module(mod)
    return mod


def test_the_measured_detection_table_has_the_benchmarks_format_and_covers_every_row() -> None:
    """docs/SAFETY.md's measured block is what benchmarks/bench_detection.py --write writes:
    its header, one row per case in the benchmark's order, every detecting row covered, every
    case detected, and the footer naming the benchmark and its exposure."""
    text = (ROOT / "docs" / "SAFETY.md").read_text(encoding="utf-8")
    header, rows, rest = parse_detection_block(text)
    assert header == list(DETECTION_COLUMNS)
    bench = _bench_detection()
    assert [r[0].strip("`") for r in rows] == [c.row for c in bench.CASES]
    assert set(DETECTING) <= {c.row for c in bench.CASES}
    assert set(DETECTING) <= set(NAMES)
    # the block round-trips through the benchmark's formatter
    assert detection_table([tuple(r) for r in rows]) in text
    time_cell = re.compile(r"^(\d+ ms|\d+\.\d s)( \(`?[a-z_]+`?\))?$")
    for r, c in zip(rows, bench.CASES, strict=True):
        assert r[1] == c.fault
        direct, can = r[3], r[4]
        assert direct == "bus only" if c.can_only else time_cell.match(direct), r
        assert time_cell.match(can), r
        assert re.match(r"^\d+ in \d+\.\d\d h$", r[6]), r
        assert re.match(r"^≤ \d+\.\d /h$", r[7]), r
    assert "benchmarks/bench_detection.py" in rest and "simulated hours" in rest


def test_the_poisson_bound_is_the_textbook_one() -> None:
    bench = _bench_detection()
    assert abs(bench.poisson_upper(0, 1.0) - 2.9957) < 1e-3  # -ln(0.05)
    assert abs(bench.poisson_upper(1, 1.0) - 4.7439) < 1e-3
    assert abs(bench.poisson_upper(0, 2.0) - 1.4979) < 1e-3
