"""``docs/SAFETY.md``'s tables, generated from the code (the table rows, the reactions and
their context rules, the command bounds, the design checks), for one configuration.

``python -m airspring_rt.app.safety_docs`` rewrites the generated blocks of docs/SAFETY.md
between ``<!-- BEGIN GENERATED: name -->`` and ``<!-- END GENERATED: name -->``;
``tests/test_safety_docs.py`` fails when the file and the code disagree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from airspring_rt.commands import CommandBounds
from airspring_rt.config import (
    IN_M,
    ClearingInterlockConfig,
    InterlocksConfig,
    LatchedInterlockConfig,
    ProtectingInterlockConfig,
    SafetyConfig,
    StandConfig,
)
from airspring_rt.safety.actions import BASE_REACTION, CONTEXT_RULES, ISOLATION_RULE, Action
from airspring_rt.safety.design import design_checks
from airspring_rt.safety.guidance import INTERLOCK_GUIDANCE, PREARM_GUIDANCE
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import build_table


def _ms(ns: int) -> str:
    if ns == 0:
        return "0"
    ms = ns / 1e6
    return f"{ms:.0f} ms" if ms < 10_000 else f"{ms / 1e3:.0f} s"


def _esc(text: str) -> str:
    return text.replace("|", "\\|")


def interlock_table(cfg: StandConfig) -> str:
    p = SafetyParams.from_config(cfg)
    rows = [
        "| interlock | condition | debounce | action | clear | scope | arming | loop trusted "
        "| bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for il in build_table(p):
        clear = il.clear.value + (f" ({_ms(il.clear_ns)} clear)" if il.clear_ns else "")
        rows.append(
            f"| `{il.name}` | {_esc(il.condition)} | {_ms(il.debounce_ns)} | {il.action.label} | "
            f"{clear} | {il.scope.value} | {il.arming.value} | "
            f"{'yes' if il.trusts_control else 'no'} | {_ms(il.bound_ns)} |"
        )
    return "\n".join(rows)


#: The named timing thresholds of ``safety`` (besides each row's debounce and clear).
TIMING_KEYS: tuple[str, ...] = (
    "force_balance_time_s", "weight_change_time_s", "feedforward_margin_m",
    "feedforward_lead_s", "damper_settle_s", "land_still_rate_m_s",
)  # fmt: skip


def _quantity(value: float, unit: str, us: bool) -> str:
    if unit == "s":
        return f"{value * 1e3:g} ms" if value < 0.1 else f"{value:g} s"
    if unit == "m":
        return f"{value / IN_M:g} in" if us else f"{value * 1e3:g} mm"
    if unit == "m/s":
        return f"{value * 1e3:g} mm/s"
    return f"{value:g} {unit}".strip()


def _range(meta: Mapping[str, Any]) -> str:
    return f"{meta['lo']} … {meta['hi']}"


def timing_table(cfg: StandConfig) -> str:
    """The timing keys of the ``safety`` section: the named thresholds with this stand's
    values, then the per-row keys ``safety.interlocks.<row>.debounce`` / ``.clear`` with
    their ranges (the rows' values are the interlock table's debounce and clear columns)."""
    sc = cfg.safety
    us = cfg.display_units == "us"
    by_name = {f.name: f for f in dataclasses.fields(SafetyConfig)}
    rows = ["| key | value | range | meaning |", "|---|---|---|---|"]
    for name in TIMING_KEYS:
        meta = by_name[name].metadata
        value = _quantity(getattr(sc, name), meta["unit"], us)
        rows.append(f"| `safety.{meta['key']}` | {value} | {_range(meta)} | {_esc(meta['doc'])} |")
    rows += ["", "| key | rows | range | meaning |", "|---|---|---|---|"]
    for cls in (ProtectingInterlockConfig, LatchedInterlockConfig, ClearingInterlockConfig):
        names = ", ".join(
            f"`{f.name}`" for f in dataclasses.fields(InterlocksConfig) if f.type == cls.__name__
        )
        for f in dataclasses.fields(cls):
            meta = f.metadata
            rows.append(
                f"| `safety.interlocks.<row>.{meta['key']}` | {names} | {_range(meta)} | "
                f"{_esc(meta['doc'])} |"
            )
    return "\n".join(rows)


def reaction_table(cfg: StandConfig) -> str:
    p = SafetyParams.from_config(cfg)
    rows = ["| trip | action | why |", "|---|---|---|"]
    for il in build_table(p):
        rows.append(f"| `{il.name}` | {il.action.label} | {_esc(il.why)} |")
    return "\n".join(rows)


def context_table() -> str:
    rows = [
        "| action | base reaction | in this situation | reaction | why |",
        "|---|---|---|---|---|",
    ]
    for rule in CONTEXT_RULES:
        when = rule.when.replace("!", "not ")
        rows.append(
            f"| {rule.action.label} | {BASE_REACTION[rule.action].value} | {when} | "
            f"{rule.reaction.value} | {_esc(rule.why)} |"
        )
    covered = {r.action for r in CONTEXT_RULES}
    for a in Action:
        if a not in covered:
            rows.append(f"| {a.label} | {BASE_REACTION[a].value} | (any) | "
                        f"{BASE_REACTION[a].value} | |")  # fmt: skip
    return "\n".join(rows)


def isolation_table() -> str:
    rows = ["| reaction | supply isolation valve (`actions.ISOLATION_RULE`) |", "|---|---|"]
    for reaction, rule in ISOLATION_RULE.items():
        rows.append(f"| {reaction.value} | {_esc(rule)} |")
    return "\n".join(rows)


def bounds_table(cfg: StandConfig) -> str:
    rows = ["| command | value | bound |", "|---|---|---|"]
    for b in CommandBounds.from_config(cfg).table():
        rows.append(f"| {b.command} | {b.quantity} | {_esc(b.rule)} |")
    return "\n".join(rows)


def design_table(cfg: StandConfig) -> str:
    rows = ["| check | blocks arming | result for this stand |", "|---|---|---|"]
    for c in design_checks(cfg):
        res = ("PASS" if c.ok else "FAIL") + ": " + c.detail
        rows.append(f"| `{c.name}` | {'yes' if c.blocking else 'no (advisory)'} | {_esc(res)} |")
    return "\n".join(rows)


def guidance_table(cfg: StandConfig) -> str:
    """Per trip: what it means and what to check before the reset; then the pre-arm refusals
    that are not rows. A row without guidance is an error (the test says which)."""
    p = SafetyParams.from_config(cfg)
    rows = [
        "| trip | action | clear | what it means | before `airspringctl reset` |",
        "|---|---|---|---|---|",
    ]
    for il in build_table(p):
        g = INTERLOCK_GUIDANCE.get(il.name)
        if g is None:
            raise ValueError(f"airspring_rt/safety/guidance.py has no entry for {il.name!r}")
        before = g.before_reset if il.action.latches else f"(does not latch) {g.before_reset}"
        rows.append(
            f"| `{il.name}` | {il.action.label} | {il.clear.value} | {_esc(g.meaning)} | "
            f"{_esc(before)} |"
        )
    rows += ["", "| refusal starting with | what it means | what to do |", "|---|---|---|"]
    for prefix, g in PREARM_GUIDANCE.items():
        rows.append(f"| `{prefix}` | {_esc(g.meaning)} | {_esc(g.before_reset)} |")
    return "\n".join(rows)


def generated_blocks(cfg: StandConfig) -> dict[str, str]:
    return {
        "guidance": guidance_table(cfg),
        "interlocks": interlock_table(cfg),
        "timing": timing_table(cfg),
        "reactions": reaction_table(cfg),
        "context": context_table(),
        "isolation": isolation_table(),
        "bounds": bounds_table(cfg),
        "design": design_table(cfg),
    }


def apply_blocks(text: str, blocks: dict[str, str]) -> str:
    """``text`` with every generated block replaced; a missing marker is an error."""
    for name, body in blocks.items():
        begin = f"<!-- BEGIN GENERATED: {name} -->"
        end = f"<!-- END GENERATED: {name} -->"
        i = text.find(begin)
        j = text.find(end)
        if i < 0 or j < i:
            raise ValueError(f"docs/SAFETY.md has no generated block {name!r}")
        text = text[: i + len(begin)] + "\n" + body + "\n" + text[j:]
    return text


# -- the measured detection table (benchmarks/bench_detection.py writes it) -----------------

DETECTION_BEGIN = "<!-- BEGIN MEASURED: detection (benchmarks/bench_detection.py --write) -->"
DETECTION_END = "<!-- END MEASURED: detection -->"
DETECTION_COLUMNS: tuple[str, ...] = (
    "interlock", "injected fault (case)", "from", "trip, direct", "trip, can", "bound",
    "vehicle moved before the trip", "false trips / normal time",
    "false-alarm rate (95 % upper)",
)  # fmt: skip

#: The rows that detect a lying or failing part (the measured table must cover each).
DETECTING: tuple[str, ...] = (
    "height_sensor", "pressure_sensor", "gas_balance", "force_balance", "node_lost",
    "bus_integrity", "valve_feedback", "valve_fault", "bleed_feedback", "isolation_feedback",
    "leak", "weight_change", "exciter_window", "pressure_switch", "personnel_zone",
)  # fmt: skip


def _row(cells: tuple[str, ...] | list[str]) -> str:
    return "| " + " | ".join(_esc(c) for c in cells) + " |"


def detection_table(rows: list[tuple[str, ...]]) -> str:
    """The measured table: one row per case, cells in :data:`DETECTION_COLUMNS` order."""
    n = len(DETECTION_COLUMNS)
    out = [_row(DETECTION_COLUMNS), "|" + "---|" * n]
    for r in rows:
        if len(r) != n:
            raise ValueError(f"a detection row has {n} cells, not {len(r)}: {r!r}")
        out.append(_row(r))
    return "\n".join(out)


def parse_detection_block(text: str) -> tuple[list[str], list[list[str]], str]:
    """(header cells, row cells, the text after the table) of SAFETY.md's measured block."""
    i = text.find(DETECTION_BEGIN)
    j = text.find(DETECTION_END)
    if i < 0 or j < i:
        raise ValueError("docs/SAFETY.md has no measured detection block")
    body = text[i + len(DETECTION_BEGIN) : j].strip("\n").splitlines()
    table = [ln for ln in body if ln.startswith("|")]
    rest = "\n".join(ln for ln in body if not ln.startswith("|")).strip()
    if len(table) < 2:
        raise ValueError("the measured detection block holds no table")

    def cells(line: str) -> list[str]:
        parts = line.strip().strip("|").replace("\\|", "\x00").split("|")
        return [c.strip().replace("\x00", "|") for c in parts]

    return cells(table[0]), [cells(ln) for ln in table[2:]], rest


def replace_detection_block(text: str, body: str) -> str:
    i = text.find(DETECTION_BEGIN)
    j = text.find(DETECTION_END)
    if i < 0 or j < i:
        raise ValueError("docs/SAFETY.md has no measured detection block")
    return text[: i + len(DETECTION_BEGIN)] + "\n" + body + "\n" + text[j:]
