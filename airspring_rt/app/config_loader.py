"""Load ``config/*.yaml`` into a frozen :class:`~airspring_rt.config.StandConfig`.

Rules (each has a test in ``tests/test_config_loader.py``):

* every key of the file must be a field of the schema (unknown key -> error, with the keys
  that are allowed at that level);
* every field without a default must be present (missing key -> error); a section declared
  with a default instance (each row of ``safety.interlocks``) may be written in part, the keys
  left out keeping that instance's values;
* every quantity is written with a unit of the right dimension and lies inside the field's
  range (wrong dimension / out of range -> error naming the range);
* ``base: other.yaml`` (relative to the file) loads another file first and overlays this one
  on it, key by key; errors still name the file and line the offending value came from;
* ``overrides`` (dotted YAML key paths -> values, from a scenario's ``set:``) are applied last;
* ``sim.true_plant`` (dotted keys of the plant's own sections -> values) builds the simulated
  stand's true constants as a second, whole config (``cfg.sim.true_plant``): the controller
  keeps the file's values. Only plant keys (:data:`TRUE_PLANT_SECTIONS`) may be overridden.
* a *named table* (a field whose metadata has ``table``: ``can.canopen.nodes``, each node's
  ``inputs``/``outputs``/``emcy``) is a mapping of free-text names to sections, each built by
  these same rules; the CANopen node table is then checked as a whole
  (:mod:`airspring_rt.app.canopen_table`).

Errors are :class:`~airspring_rt.errors.ConfigError` and name file, line, key, what was found
and what is allowed.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

from airspring_rt.app.units import QuantityError, parse_quantity, registry
from airspring_rt.app.yamlsrc import load_yaml
from airspring_rt.config import StandConfig
from airspring_rt.errors import ConfigError

T = TypeVar("T")

_MAX_BASE_DEPTH = 4

#: Key prefixes ``sim.true_plant`` may override: what the plant is, not how it is run.
TRUE_PLANT_SECTIONS = ("spring.", "bleed.", "supply.valve.", "air.temperature")
_PROJECT_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


@dataclasses.dataclass
class _Origin:
    """Where each dotted key path came from: (file, line)."""

    top_file: str
    where: dict[str, tuple[str, int | None]] = dataclasses.field(default_factory=dict)

    def of(self, path: str) -> tuple[str, int | None]:
        p = path
        while p:
            if p in self.where:
                return self.where[p]
            cut = p.rfind(".")
            p = p[:cut] if cut > 0 else ""
        return (self.top_file, None)

    def error(self, path: str, problem: str, **kw: Any) -> ConfigError:
        file, line = self.of(path)
        return ConfigError(file, path, problem, line=line, **kw)


def _overlay(
    base: dict[str, Any],
    top: Mapping[str, Any],
    prefix: str,
    origin: _Origin,
    file: str,
    lines: Mapping[str, int],
) -> None:
    for key, value in top.items():
        path = f"{prefix}.{key}" if prefix else key
        origin.where[path] = (file, lines.get(path))
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _overlay(base[key], value, path, origin, file, lines)
        else:
            base[key] = _deep_copy(value)
            _mark_all(value, path, origin, file, lines)


def _mark_all(value: Any, path: str, origin: _Origin, file: str, lines: Mapping[str, int]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            sub = f"{path}.{k}"
            origin.where[sub] = (file, lines.get(sub))
            _mark_all(v, sub, origin, file, lines)


def _deep_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value


def _read_with_bases(path: Path, origin: _Origin, depth: int = 0) -> dict[str, Any]:
    doc = load_yaml(path)
    if not isinstance(doc.data, dict):
        raise ConfigError(str(path), "", "the file must be a mapping of keys to values")
    data = dict(doc.data)
    merged: dict[str, Any] = {}
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(
                str(path), "base", "must be a file name", found=base, line=doc.line("base")
            )
        if depth >= _MAX_BASE_DEPTH:
            raise ConfigError(str(path), "base", "too many nested bases", line=doc.line("base"))
        base_path = (path.parent / base).resolve()
        if not base_path.is_file():
            raise ConfigError(
                str(path),
                "base",
                "base file not found",
                found=str(base_path),
                line=doc.line("base"),
            )
        merged = _read_with_bases(base_path, origin, depth + 1)
    _overlay(merged, data, "", origin, str(path), doc.lines)
    return merged


def apply_overrides(
    data: dict[str, Any],
    overrides: Mapping[str, Any],
    origin: _Origin,
    file: str,
    lines: Mapping[str, int] | None = None,
    line_prefix: str = "",
) -> None:
    """Set dotted YAML key paths (``bleed.nozzle_coefficient``) in ``data``."""
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        node = data
        for part in parts[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = {}
                node[part] = nxt
            node = nxt
        node[parts[-1]] = value
        line = (lines or {}).get(f"{line_prefix}.{dotted}" if line_prefix else str(dotted))
        origin.where[str(dotted)] = (file, line)


def _field_kind(tp: Any) -> tuple[str, Any]:
    """Classify an annotation: ('section', cls) | ('optional_section', cls) | ('int'|'str'|
    'bool'|'float', None) | ('choice', options)."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and dataclasses.is_dataclass(args[0]):
            return ("optional_section", args[0])
        if args == [str]:
            return ("optional_str", None)
    if origin is Literal:
        return ("choice", get_args(tp))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return ("section", tp)
    if tp is int:
        return ("int", None)
    if tp is float:
        return ("float", None)
    if tp is bool:
        return ("bool", None)
    if tp is str:
        return ("str", None)
    raise TypeError(f"unsupported config annotation {tp!r}")


def _bound(bound: str | float | None, si_unit: str) -> float | None:
    if bound is None or isinstance(bound, int | float):
        return None if bound is None else float(bound)
    return parse_quantity(bound, si_unit, pressure_kind=None if "psi" not in bound else "gauge")


def _allowed_text(meta: Mapping[str, Any], si_unit: str) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = si_unit or "a number"
    rng = f"{lo} .. {hi}" if lo is not None or hi is not None else "any value"
    return f"a quantity in {unit} units, {rng}"


def build(cls: type[T], data: Any, path: str, origin: _Origin, base: Any = None) -> T:
    """Build dataclass ``cls`` from the mapping ``data`` found at dotted ``path``.

    ``base``: the section's default instance (a section declared with one, e.g. each row of
    ``safety.interlocks``); a key the file does not write keeps ``base``'s value rather than
    the class's default, so a section whose defaults differ per use can be written in part."""
    if not isinstance(data, Mapping):
        raise origin.error(path, "must be a mapping of keys", found=data)
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if not f.metadata.get("internal")]  # type: ignore[arg-type]
    by_key = {f.metadata["key"]: f for f in fields}
    for key in data:
        if key not in by_key:
            sub = f"{path}.{key}" if path else str(key)
            raise origin.error(
                sub, "unknown key", found=key, allowed="one of " + ", ".join(sorted(by_key))
            )
    kwargs: dict[str, Any] = {}
    for f in fields:
        key = f.metadata["key"]
        sub = f"{path}.{key}" if path else key
        if key not in data and f.metadata.get("path") and f.default is not dataclasses.MISSING:
            # a default file name (not written in any file) is the project's own config/ file
            kwargs[f.name] = str((_PROJECT_CONFIG_DIR / str(f.default)).resolve())
            continue
        table = f.metadata.get("table")
        if table is not None:
            if key in data:
                kwargs[f.name] = _build_table(table, data[key], sub, origin)
            continue
        kind, extra = _field_kind(hints[f.name])
        if key not in data:
            if base is not None:
                kwargs[f.name] = getattr(base, f.name)
                continue
            if f.default is not dataclasses.MISSING:
                continue
            allowed = f.metadata.get("doc") or None
            raise origin.error(sub, "missing key", allowed=allowed)
        raw = data[key]
        if kind in ("section", "optional_section"):
            if raw is None and kind == "optional_section":
                kwargs[f.name] = None
            else:
                sec_base = getattr(base, f.name) if base is not None else f.default
                if not dataclasses.is_dataclass(sec_base):
                    sec_base = None
                kwargs[f.name] = build(extra, raw, sub, origin, sec_base)
        elif kind == "choice":
            if raw not in extra:
                raise origin.error(
                    sub, "not an allowed choice", found=raw, allowed=" | ".join(map(str, extra))
                )
            kwargs[f.name] = raw
        elif kind == "bool":
            if not isinstance(raw, bool):
                raise origin.error(sub, "must be true or false", found=raw)
            kwargs[f.name] = raw
        elif kind == "optional_str":
            if raw is not None and (not isinstance(raw, str) or not raw):
                raise origin.error(sub, "must be a non-empty string or null", found=raw)
            kwargs[f.name] = raw
        elif kind == "str":
            if not isinstance(raw, str) or not raw:
                raise origin.error(sub, "must be a non-empty string", found=raw)
            if f.metadata.get("path"):
                file, _ = origin.of(sub)
                raw = str((Path(file).parent / raw).resolve())
            kwargs[f.name] = raw
        elif kind == "int":
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise origin.error(sub, "must be a whole number", found=raw)
            lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
            if (lo is not None and raw < lo) or (hi is not None and raw > hi):
                raise origin.error(sub, "out of range", found=raw, allowed=f"{lo} .. {hi}")
            kwargs[f.name] = raw
        else:  # float quantity
            si_unit = f.metadata["unit"]
            pressure_kind = None
            if f.name.endswith("_gauge_pa"):
                pressure_kind = "gauge"
            elif f.name.endswith("_abs_pa"):
                pressure_kind = "abs"
            elif f.name.endswith("_pa"):
                pressure_kind = "gauge"  # pressure differences: psi or psig both read as psi
            try:
                value = parse_quantity(
                    raw, si_unit, pressure_kind=pressure_kind, weight=bool(f.metadata.get("weight"))
                )
            except QuantityError as exc:
                raise origin.error(
                    sub, str(exc), found=raw, allowed=_allowed_text(f.metadata, si_unit)
                ) from exc
            lo = _bound(f.metadata.get("lo"), si_unit)
            hi = _bound(f.metadata.get("hi"), si_unit)
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                raise origin.error(
                    sub, "out of range", found=raw, allowed=_allowed_text(f.metadata, si_unit)
                )
            kwargs[f.name] = value
    return cls(**kwargs)


def _build_table(cls: type[Any], data: Any, path: str, origin: _Origin) -> tuple[Any, ...]:
    """A named table: a mapping of names (free text) to sections of ``cls``; each entry keeps
    its name. An empty or null table is an empty tuple."""
    if data is None:
        return ()
    if not isinstance(data, Mapping):
        raise origin.error(path, "must be a mapping of names to entries", found=data)
    out = []
    for name, entry in data.items():
        if not isinstance(name, str | int) or isinstance(name, bool) or str(name) == "":
            raise origin.error(path, "entry names must be text", found=name)
        if isinstance(entry, Mapping):  # words and numbers alike for the free-text keys
            texts = {
                f.metadata["key"]
                for f in dataclasses.fields(cls)
                if not f.metadata.get("internal") and f.type in ("str | None",)
            }
            entry_data = {
                k: ("true" if v is True else "false" if v is False else str(v))
                if k in texts and isinstance(v, int | float)
                else v
                for k, v in entry.items()
            }
        else:
            entry_data = entry
        item = build(cls, entry_data, f"{path}.{name}", origin)
        out.append(dataclasses.replace(item, name=str(name)))
    return tuple(out)


def _cross_checks(cfg: StandConfig, origin: _Origin) -> None:
    """Relations between keys that no single range can express."""
    v, lim = cfg.vehicle, cfg.limits
    if v.weight_min_n >= v.weight_max_n:
        raise origin.error("vehicle.weight_min", "must be below vehicle.weight_max")
    if v.drain_weight_min_fraction >= v.drain_weight_max_fraction:
        raise origin.error(
            "vehicle.drain_weight_min_fraction", "must be below drain_weight_max_fraction"
        )
    if lim.exciter_travel_m > lim.stop_travel_m:
        raise origin.error("limits.exciter_travel", "must not exceed limits.stop_travel")
    if lim.relief.setpoint_gauge_pa >= lim.pressure_rating_gauge_pa:
        raise origin.error("limits.relief.setpoint", "must be below limits.pressure_rating")
    sc = cfg.safety
    if sc.feedforward_margin_m >= sc.travel_limit_fraction * lim.stop_travel_m:
        raise origin.error(
            "safety.feedforward_margin",
            "must be below the travel limit (safety.travel_limit_fraction x limits.stop_travel)",
        )
    _check_mavlink_address(cfg, origin)
    _check_realtime(cfg, origin)
    if cfg.supply.valve.slip_jump > cfg.supply.valve.stiction:
        raise origin.error("supply.valve.slip_jump", "must not exceed supply.valve.stiction")
    if cfg.supply.pressure_low_gauge_pa >= cfg.supply.pressure_gauge_pa:
        raise origin.error("supply.pressure_low", "must be below supply.pressure")
    pot = cfg.sensors.potentiometer
    if pot.voltage_at_design_height_v > pot.adc_full_scale_v:
        raise origin.error(
            "sensors.potentiometer.voltage_at_design_height", "must be inside the ADC's full scale"
        )
    if cfg.sim is not None and not (v.weight_min_n <= cfg.sim.initial_weight_n <= v.weight_max_n):
        raise origin.error(
            "sim.initial_weight", "must lie inside vehicle.weight_min .. vehicle.weight_max"
        )


def _check_mavlink_address(cfg: StandConfig, origin: _Origin) -> None:
    """Loopback, or a stand-network address with signing required and an allow-list."""
    m = cfg.daemon.mavlink
    host, _, port = m.address.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit():
        raise origin.error(
            "daemon.mavlink.address", "must be host:port", found=m.address,
            allowed="127.0.0.1:PORT, [::1]:PORT, or a stand-network address",
        )  # fmt: skip
    if not 1 <= int(port) <= 65535:
        raise origin.error("daemon.mavlink.address", "port out of range", found=port)
    try:
        nets = parse_networks(m.allow)
    except ValueError as exc:
        raise origin.error("daemon.mavlink.allow", str(exc), found=m.allow) from None
    if host == "localhost":
        return
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise origin.error(
            "daemon.mavlink.address", "host must be an IP address (or localhost)", found=host
        ) from None
    if ip.is_loopback:
        return
    if m.signing_key is None:
        raise origin.error(
            "daemon.mavlink.address",
            "a non-loopback address needs daemon.mavlink.signing_key (signed commands only)",
            found=m.address,
        )
    if not nets:
        raise origin.error(
            "daemon.mavlink.allow",
            "a non-loopback address needs an allow-list of peer networks",
            found=m.allow, allowed="e.g. '10.20.0.0/24' (the control room's network)",
        )  # fmt: skip
    if any(n.prefixlen == 0 for n in nets):
        raise origin.error("daemon.mavlink.allow", "must not allow every address", found=m.allow)


def parse_networks(text: str) -> tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]:
    """``"10.20.0.0/24, fd00::/64"`` -> networks; ValueError naming the bad item."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            out.append(ipaddress.ip_network(item, strict=True))
        except ValueError as exc:
            raise ValueError(f"not a network in CIDR form: {item!r} ({exc})") from None
    return tuple(out)


REALTIME_FEATURES = ("gc_frozen", "sched_fifo", "mlockall", "affinity", "timer_slack")


def _check_realtime(cfg: StandConfig, origin: _Origin) -> None:
    """daemon.realtime.cpus and .require: what the daemon can use, refused here rather than
    by a traceback at start-up."""
    rt = cfg.daemon.realtime
    cpus = rt.cpus.strip()
    if cpus != "all":
        parts = [c.strip() for c in cpus.split(",")]
        if not parts or not all(c.isdigit() and int(c) < 4096 for c in parts):
            raise origin.error(
                "daemon.realtime.cpus", "not a CPU list", found=rt.cpus,
                allowed="'all', or CPU numbers separated by commas, e.g. '1' or '2,3'",
            )  # fmt: skip
    req = [r.strip() for r in rt.require.split(",") if r.strip()]
    bad = [r for r in req if r not in (*REALTIME_FEATURES, "none")]
    if bad or not req or ("none" in req and len(req) > 1):
        raise origin.error(
            "daemon.realtime.require", "not a list of real-time features", found=rt.require,
            allowed="'none', or a comma list of " + ", ".join(REALTIME_FEATURES),
        )  # fmt: skip


def load_config(
    path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    *,
    overrides_file: str = "<overrides>",
    overrides_lines: Mapping[str, int] | None = None,
    overrides_prefix: str = "",
) -> StandConfig:
    """Load, validate and freeze a stand configuration. Raises :class:`ConfigError`."""
    registry()  # build pint's registry once, before any timing matters
    p = Path(path)
    origin = _Origin(str(p))
    data = _read_with_bases(p, origin)
    if overrides:
        apply_overrides(data, overrides, origin, overrides_file, overrides_lines, overrides_prefix)
    true_raw = _pop_true_plant(data, origin)
    cfg = build(StandConfig, data, "", origin)
    cfg = dataclasses.replace(cfg, source=str(p))
    _cross_checks(cfg, origin)
    if true_raw:
        cfg = _with_true_plant(cfg, data, true_raw, origin, str(p))
    if cfg.can.protocol == "canopen" or cfg.can.canopen is not None:
        from airspring_rt.app.canopen_table import check_canopen

        cfg = check_canopen(cfg, origin)
    return cfg


def _pop_true_plant(data: dict[str, Any], origin: _Origin) -> dict[str, Any]:
    sim = data.get("sim")
    if not isinstance(sim, dict) or "true_plant" not in sim:
        return {}
    raw = sim.pop("true_plant")
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise origin.error(
            "sim.true_plant", "must be a mapping of dotted keys to values", found=raw
        )
    for key in raw:
        k = str(key)
        if not any(k == pre.rstrip(".") or k.startswith(pre) for pre in TRUE_PLANT_SECTIONS):
            raise origin.error(
                f"sim.true_plant.{k}",
                "not a plant key",
                found=k,
                allowed="keys under " + ", ".join(TRUE_PLANT_SECTIONS),
            )
    return dict(raw)


def _with_true_plant(
    cfg: StandConfig, data: dict[str, Any], raw: Mapping[str, Any], origin: _Origin, file: str
) -> StandConfig:
    """Build the true plant: the merged file data with ``raw`` applied, validated by the same
    schema; an error names ``sim.true_plant.<key>``."""
    true_data = _deep_copy(data)
    true_origin = _Origin(file, dict(origin.where))
    apply_overrides(true_data, raw, true_origin, *origin.of("sim.true_plant")[:1])
    for key in raw:
        true_origin.where[str(key)] = origin.of(f"sim.true_plant.{key}")
    try:
        true_cfg = build(StandConfig, true_data, "", true_origin)
        _cross_checks(true_cfg, true_origin)
    except ConfigError as exc:
        prefixed = exc.key if exc.key.startswith("sim.") else f"sim.true_plant.{exc.key}"
        raise ConfigError(
            exc.file, prefixed, exc.problem, found=exc.found, allowed=exc.allowed, line=exc.line
        ) from exc
    true_cfg = dataclasses.replace(true_cfg, source=f"{file} (sim.true_plant)")
    assert cfg.sim is not None
    written = tuple((str(k), str(v)) for k, v in raw.items())
    sim = dataclasses.replace(cfg.sim, true_plant=true_cfg, true_plant_overrides=written)
    return dataclasses.replace(cfg, sim=sim)
