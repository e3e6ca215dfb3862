"""Checks and resolution of the CANopen node table (``can.canopen``), part of loading a config.

What a table must satisfy (each refusal names file, line and key; the refusals are tested in
``tests/test_canopen.py``):

* ``can.protocol: canopen`` needs ``can.canopen`` with at least one node; node ids are unique
  and differ from ``controller_node_id``;
* a signal name is one the port knows (``CANOPEN_*`` in :mod:`airspring_rt.config`), inputs
  among the inputs, outputs among the outputs; each appears once in the whole table; every
  measurement and every command the cycle needs is carried (the positioner's alarm contacts are
  optional);
* ``object`` is ``0xINDEX:SUB``; a discrete signal gives a ``bit`` and no scaling, an
  analogue one no ``bit`` and a scaling ``raw_min``/``raw_max`` -> ``min``/``max`` in the
  signal's unit that scales (two different raw values, two different values);
* no two outputs on one bit (or one analogue object), no two inputs on one bit, and no input
  read from an object that is an output of the same node;
* every output names its ``error_value`` (what the device applies on a communication error)
  and it is the fail-safe one: valve closed and disabled, bleed solenoid de-energised (bleed
  open), supply isolation closed, exciter off (the beacon may be either);
* timings agree: each node's ``heartbeat_timeout`` exceeds its ``heartbeat_period``,
  ``consumer_time`` exceeds the controller's ``heartbeat_period``, ``pdo_timeout`` and a
  non-zero ``rpdo_deadline`` exceed the control period; the times written to the devices are
  whole milliseconds within their 16-bit objects;
* EMCY codes are ``0x0001`` .. ``0xFFFF`` meaning one of ``CANOPEN_EMCY_FAULTS``;
* and what only the EDS can say (:func:`drivers.canopen_io.build_node_plans`): the EDS file
  exists and loads, it has each object, a bit lies inside its object, an input object is
  readable and an output object writable, the PDOs needed exist, the error mode/value objects
  exist, every value fits its object.
"""

from __future__ import annotations

import dataclasses
import re
from typing import TYPE_CHECKING

from airspring_rt.app.units import QuantityError, parse_quantity
from airspring_rt.config import (
    CANOPEN_ANALOG_INPUTS,
    CANOPEN_ANALOG_OUTPUTS,
    CANOPEN_DIGITAL_INPUTS,
    CANOPEN_DIGITAL_OUTPUTS,
    CANOPEN_EMCY_FAULTS,
    CANOPEN_OPTIONAL_INPUTS,
    CanopenConfig,
    CanopenEmcyConfig,
    CanopenNodeConfig,
    CanopenSignalConfig,
    StandConfig,
)
from airspring_rt.io import Outputs

if TYPE_CHECKING:
    from airspring_rt.app.config_loader import _Origin

_OBJECT = re.compile(r"^\s*0x([0-9A-Fa-f]{4})\s*:\s*(0x[0-9A-Fa-f]{1,2}|\d{1,3})\s*$")
_CODE = re.compile(r"^0x([0-9A-Fa-f]{1,4})$")


def _ms_ok(seconds: float) -> bool:
    ms = seconds * 1000.0
    return abs(ms - round(ms)) < 1e-6 and 0 <= round(ms) <= 0xFFFF


def _signal(
    sig: CanopenSignalConfig, key: str, output: bool, origin: _Origin
) -> CanopenSignalConfig:
    analog_roles = CANOPEN_ANALOG_OUTPUTS if output else CANOPEN_ANALOG_INPUTS
    digital_roles = CANOPEN_DIGITAL_OUTPUTS if output else CANOPEN_DIGITAL_INPUTS
    if sig.name not in analog_roles and sig.name not in digital_roles:
        inputs = (*CANOPEN_DIGITAL_INPUTS, *CANOPEN_ANALOG_INPUTS)
        outputs = (*CANOPEN_DIGITAL_OUTPUTS, *CANOPEN_ANALOG_OUTPUTS)
        hint = ""
        if output and sig.name in inputs:
            hint = " (that is an input)"
        elif not output and sig.name in outputs:
            hint = " (that is an output)"
        raise origin.error(
            key,
            f"unknown {'output' if output else 'input'} signal{hint}",
            found=sig.name,
            allowed="one of " + ", ".join((*analog_roles, *digital_roles)),
        )
    m = _OBJECT.match(sig.object)
    if m is None:
        raise origin.error(
            f"{key}.object", "not an object address", found=sig.object, allowed="'0x6402:1'"
        )
    index = int(m.group(1), 16)
    subindex = int(m.group(2), 0)
    if subindex > 0xFF:
        raise origin.error(f"{key}.object", "sub-index out of range", found=sig.object)
    analog = sig.name in analog_roles
    out = dataclasses.replace(sig, index=index, subindex=subindex)
    if analog:
        if sig.bit != -1:
            raise origin.error(f"{key}.bit", "an analogue signal has no bit", found=sig.bit)
        if sig.min is None or sig.max is None:
            raise origin.error(
                f"{key}.{'min' if sig.min is None else 'max'}", "missing key (analogue scaling)"
            )
        unit = analog_roles[sig.name]
        kind = "gauge" if unit == "Pa" else None

        def parse(text: str, k: str) -> float:
            try:
                return parse_quantity(_number(text), unit, pressure_kind=kind)
            except QuantityError as exc:
                raise origin.error(
                    f"{key}.{k}", str(exc), found=text, allowed=f"a quantity in {unit or '1'}"
                ) from exc

        lo_v, hi_v = parse(sig.min, "min"), parse(sig.max, "max")
        if sig.raw_min == sig.raw_max:
            raise origin.error(
                f"{key}.raw_max", "a scaling that does not scale: raw_max equals raw_min",
                found=sig.raw_max,
            )  # fmt: skip
        if lo_v == hi_v:
            raise origin.error(
                f"{key}.max", "a scaling that does not scale: max equals min", found=sig.max
            )
        out = dataclasses.replace(out, value_min=lo_v, value_max=hi_v)
        if output:
            if sig.error_value is None:
                raise origin.error(f"{key}.error_value", "missing key (outputs need one)")
            ev = parse(sig.error_value, "error_value")
            lo, hi = sorted((lo_v, hi_v))
            if not lo <= ev <= hi:
                raise origin.error(
                    f"{key}.error_value", "outside the scaling", found=sig.error_value,
                    allowed=f"{lo:g} .. {hi:g}",
                )  # fmt: skip
            out = dataclasses.replace(out, error_value_si=ev)
    else:
        if sig.bit < 0:
            raise origin.error(f"{key}.bit", "missing key (a discrete signal is one bit)")
        for k in ("min", "max"):
            if getattr(sig, k) is not None:
                raise origin.error(f"{key}.{k}", "a discrete signal has no scaling")
        if sig.raw_min or sig.raw_max:
            raise origin.error(f"{key}.raw_min", "a discrete signal has no scaling")
        if output:
            text = sig.error_value
            if text is None:
                raise origin.error(f"{key}.error_value", "missing key (outputs need one)")
            if text.lower() not in ("true", "false", "on", "off", "1", "0"):
                raise origin.error(f"{key}.error_value", "must be true or false", found=text)
            out = dataclasses.replace(
                out, error_value_si=1.0 if text.lower() in ("true", "on", "1") else 0.0
            )
    if output:
        safe = Outputs.safe()
        if sig.name != "beacon":
            want = float(getattr(safe, sig.name))
            if out.error_value_si != want:
                raise origin.error(
                    f"{key}.error_value",
                    "not fail-safe: on a lost controller this output must go to its safe state",
                    found=sig.error_value,
                    allowed=str(want if analog else bool(want)).lower(),
                )
    return out


def _number(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


def check_canopen(cfg: StandConfig, origin: _Origin) -> StandConfig:
    """Check and resolve ``cfg.can.canopen`` (see the module doc). Raises ConfigError."""
    from drivers.canopen_io import CanopenPlanError, build_node_plans

    co = cfg.can.canopen
    if co is None:
        raise origin.error("can.canopen", "missing key (protocol canopen needs a node table)")
    if not co.nodes:
        raise origin.error("can.canopen.nodes", "no nodes")
    period_s = cfg.control.period_ns * 1e-9
    if co.consumer_time_s <= co.heartbeat_period_s:
        raise origin.error(
            "can.canopen.consumer_time",
            "contradictory timings: must exceed can.canopen.heartbeat_period",
            found=f"{co.consumer_time_s * 1e3:g} ms",
        )
    for k, v in (
        ("consumer_time", co.consumer_time_s),
        ("heartbeat_period", co.heartbeat_period_s),
    ):
        if not _ms_ok(v):
            raise origin.error(f"can.canopen.{k}", "must be whole milliseconds up to 65535 ms")
    seen_ids: dict[int, str] = {co.controller_node_id: "can.canopen.controller_node_id"}
    seen_signals: dict[str, str] = {}
    nodes: list[CanopenNodeConfig] = []
    for node in co.nodes:
        key = f"can.canopen.nodes.{node.name}"
        if node.node_id in seen_ids:
            raise origin.error(
                f"{key}.node_id", f"node id already used by {seen_ids[node.node_id]}",
                found=node.node_id,
            )  # fmt: skip
        seen_ids[node.node_id] = key
        if node.heartbeat_timeout_s <= node.heartbeat_period_s:
            raise origin.error(
                f"{key}.heartbeat_timeout",
                "contradictory timings: must exceed the node's heartbeat_period",
                found=f"{node.heartbeat_timeout_s * 1e3:g} ms",
            )
        if node.pdo_timeout_s <= period_s:
            raise origin.error(
                f"{key}.pdo_timeout",
                "contradictory timings: must exceed the control period (one SYNC per period)",
                found=f"{node.pdo_timeout_s * 1e3:g} ms",
            )
        if 0 < node.rpdo_deadline_s <= period_s:
            raise origin.error(
                f"{key}.rpdo_deadline",
                "contradictory timings: must exceed the control period (or be 0 s: none)",
                found=f"{node.rpdo_deadline_s * 1e3:g} ms",
            )
        for k, v in (("heartbeat_period", node.heartbeat_period_s),
                     ("rpdo_deadline", node.rpdo_deadline_s)):  # fmt: skip
            if not _ms_ok(v):
                raise origin.error(f"{key}.{k}", "must be whole milliseconds up to 65535 ms")
        inputs = tuple(_signal(s, f"{key}.inputs.{s.name}", False, origin) for s in node.inputs)
        outputs = tuple(_signal(s, f"{key}.outputs.{s.name}", True, origin) for s in node.outputs)
        for sigs, kind in ((inputs, "inputs"), (outputs, "outputs")):
            for s in sigs:
                where = f"{key}.{kind}.{s.name}"
                prev = seen_signals.get(f"{kind}:{s.name}")
                if prev is not None:
                    raise origin.error(where, f"already carried by {prev}")
                seen_signals[f"{kind}:{s.name}"] = where
        _no_overlap(inputs, f"{key}.inputs", "inputs", origin)
        _no_overlap(outputs, f"{key}.outputs", "outputs", origin)
        out_objects = {(s.index, s.subindex): s.name for s in outputs}
        for s in inputs:
            if (s.index, s.subindex) in out_objects:
                raise origin.error(
                    f"{key}.inputs.{s.name}.object",
                    "an input read from an output object "
                    f"(outputs.{out_objects[(s.index, s.subindex)]})",
                    found=s.object,
                )
        emcy: list[CanopenEmcyConfig] = []
        for e in node.emcy:
            m = _CODE.match(e.name)
            where = f"{key}.emcy.{e.name}"
            if m is None:
                raise origin.error(where, "an EMCY code is written 0xHHHH", found=e.name)
            code = int(m.group(1), 16)
            if code == 0:
                raise origin.error(where, "0x0000 is the error reset, not a fault", found=e.name)
            if e.fault not in CANOPEN_EMCY_FAULTS:
                raise origin.error(
                    f"{where}.fault", "unknown fault", found=e.fault,
                    allowed="one of " + ", ".join(CANOPEN_EMCY_FAULTS),
                )  # fmt: skip
            emcy.append(dataclasses.replace(e, code=code))
        nodes.append(dataclasses.replace(node, inputs=inputs, outputs=outputs, emcy=tuple(emcy)))
    carried_in = {s.name for n in nodes for s in n.inputs}
    carried_out = {s.name for n in nodes for s in n.outputs}
    for name in (*CANOPEN_ANALOG_INPUTS, *CANOPEN_DIGITAL_INPUTS):
        if name not in carried_in and name not in CANOPEN_OPTIONAL_INPUTS:
            raise origin.error("can.canopen.nodes", f"no node carries the input {name}")
    for name in (*CANOPEN_ANALOG_OUTPUTS, *CANOPEN_DIGITAL_OUTPUTS):
        if name not in carried_out:
            raise origin.error("can.canopen.nodes", f"no node carries the output {name}")
    co2: CanopenConfig = dataclasses.replace(co, nodes=tuple(nodes))
    cfg = dataclasses.replace(cfg, can=dataclasses.replace(cfg.can, canopen=co2))
    try:
        build_node_plans(cfg)
    except CanopenPlanError as exc:
        raise origin.error(exc.key, exc.problem) from exc
    return cfg


def _no_overlap(
    sigs: tuple[CanopenSignalConfig, ...], key: str, kind: str, origin: _Origin
) -> None:
    """No two signals on one bit; an analogue signal owns its whole object."""
    used: dict[tuple[int, int], list[CanopenSignalConfig]] = {}
    for s in sigs:
        for other in used.get((s.index, s.subindex), []):
            if s.analog or other.analog or other.bit == s.bit:
                what = "object" if s.analog or other.analog else f"bit ({s.object} bit {s.bit})"
                raise origin.error(
                    f"{key}.{s.name}", f"two {kind} on one {what}: already {other.name}",
                    found=s.object,
                )  # fmt: skip
        used.setdefault((s.index, s.subindex), []).append(s)
