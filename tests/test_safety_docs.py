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
        assert re.match(r"^\d+\.\d{3} in$", r[6]), r
        assert re.match(r"^\d+ in \d+\.\d\d h$", r[7]), r
        assert re.match(r"^≤ \d+\.\d /h$", r[8]), r
    assert "benchmarks/bench_detection.py" in rest and "simulated hours" in rest


def test_the_poisson_bound_is_the_textbook_one() -> None:
    bench = _bench_detection()
    assert abs(bench.poisson_upper(0, 1.0) - 2.9957) < 1e-3  # -ln(0.05)
    assert abs(bench.poisson_upper(1, 1.0) - 4.7439) < 1e-3
    assert abs(bench.poisson_upper(0, 2.0) - 1.4979) < 1e-3


def test_every_row_has_operator_guidance_and_no_guidance_names_a_missing_row() -> None:
    from airspring_rt.safety.guidance import INTERLOCK_GUIDANCE, PREARM_GUIDANCE

    missing = [n for n in NAMES if n not in INTERLOCK_GUIDANCE]
    assert not missing, f"rows without guidance in airspring_rt/safety/guidance.py: {missing}"
    stray = sorted(set(INTERLOCK_GUIDANCE) - set(NAMES))
    assert not stray, f"guidance for rows that do not exist: {stray}"
    assert not set(PREARM_GUIDANCE) & set(NAMES)
    for name, g in {**INTERLOCK_GUIDANCE, **PREARM_GUIDANCE}.items():
        assert len(g.meaning) > 40 and len(g.before_reset) > 40, name
    old, _ = render()
    section = old.split("<!-- BEGIN GENERATED: guidance -->")[1].split("<!-- END GENERATED")[0]
    for name in NAMES:
        assert f"| `{name}` |" in section, name


def test_prearm_guidance_keys_are_the_prefixes_the_refusals_carry() -> None:
    """Each non-row pre-arm refusal the code produces starts with a key of PREARM_GUIDANCE,
    so the operator finds its entry by the refusal's first words."""
    import dataclasses

    from airspring_rt.app.config_loader import load_config
    from airspring_rt.app.loopproc import realtime_blockers
    from airspring_rt.app.rt import RealtimeStatus
    from airspring_rt.safety.design import design_blockers
    from airspring_rt.safety.guidance import PREARM_GUIDANCE
    from airspring_rt.supervisor import TRANSITIONS
    from tests.conftest import ROOT

    cfg = load_config(ROOT / "config" / "langley.yaml")
    rt = dataclasses.replace(cfg.daemon.realtime, require="sched_fifo,mlockall")
    rt_cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, realtime=rt))
    weak = dataclasses.replace(cfg.supply, pressure_low_gauge_pa=1e5)  # below the upper stop
    texts = [
        *(t.refusal for t in TRANSITIONS.values() if t.refusal.startswith("in fault")),
        *realtime_blockers(rt_cfg, RealtimeStatus()),
        *design_blockers(dataclasses.replace(cfg, supply=weak)),
    ]
    assert any(t.startswith("real-time") for t in texts)
    assert any(t.startswith("design") for t in texts)
    for text in texts:
        assert any(text.startswith(k) for k in PREARM_GUIDANCE), text


def test_safety_md_names_no_issue_numbers() -> None:
    import re

    old, _ = render()
    assert not re.search(r"\bissues?\s*#?\d", old, re.I), "docs/SAFETY.md refers to an issue"
    assert "final report" not in old.lower()
