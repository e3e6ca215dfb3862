"""Quantities written with units, parsed with pint at load time only.

The control loop never sees pint: values are converted to SI floats once, here. Gauge and
absolute pressure are told apart by the key they are written to; ``psig`` and ``psia`` are
accepted as spellings of ``psi`` and checked against the key (writing ``psia`` into a gauge
key is an error, not a silent 14.7 psi mistake).
"""

from __future__ import annotations

import functools
import math
import re
from typing import Any

import pint

from airspring_rt.config import STANDARD_GRAVITY_M_S2


class QuantityError(ValueError):
    """A value could not be read as the quantity a key wants; the text says why."""


@functools.cache
def registry() -> pint.UnitRegistry[Any]:
    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


_PSI_KIND = re.compile(r"psi([ga])\b")


def parse_quantity(
    text: Any, si_unit: str, *, pressure_kind: str | None = None, weight: bool = False
) -> float:
    """Return ``text`` ("7.25 in") as a float in ``si_unit`` ("m").

    ``pressure_kind`` is "gauge" or "abs" for pressure keys. ``weight`` accepts a mass and
    converts it to a force with standard gravity (the paper writes weights in lb).
    Raises :class:`QuantityError` with a plain-language reason.
    """
    ureg = registry()
    if isinstance(text, bool):
        raise QuantityError("a boolean is not a quantity")
    if isinstance(text, int | float):
        if si_unit == "":
            value = float(text)
            if not math.isfinite(value):
                raise QuantityError("not a finite number")
            return value
        raise QuantityError(
            f"a bare number has no unit; write it with one, e.g. '{text} {si_unit}'"
        )
    if not isinstance(text, str):
        raise QuantityError(f"expected a quantity such as '1.5 {si_unit or '1'}'")
    s = text.strip()
    m = _PSI_KIND.search(s)
    if m:
        kind = "gauge" if m.group(1) == "g" else "abs"
        if pressure_kind is None:
            raise QuantityError("psig/psia only make sense for a pressure")
        if kind != pressure_kind:
            want = "gauge (psig)" if pressure_kind == "gauge" else "absolute (psia)"
            raise QuantityError(f"this key is a {want} pressure")
        s = _PSI_KIND.sub("psi", s)
    try:
        qty: Any = ureg.Quantity(s)
    except Exception as exc:  # pint raises many kinds; all mean "cannot read this"
        raise QuantityError(f"cannot read {s!r} as a number with a unit") from exc
    target = ureg.Unit(si_unit) if si_unit else ureg.dimensionless
    if weight and qty.dimensionality != target.dimensionality:
        as_weight = qty * ureg.Quantity(STANDARD_GRAVITY_M_S2, "m/s^2")
        if as_weight.dimensionality == target.dimensionality:
            qty = as_weight
    if qty.dimensionality != target.dimensionality:
        raise QuantityError(
            f"wrong dimension: that is {dimension_words(qty.dimensionality)}, this wants "
            f"{dimension_words(target.dimensionality)} (e.g. {si_unit or 'a number'})"
        )
    value = float(qty.to(target).magnitude)
    if not math.isfinite(value):
        raise QuantityError("not a finite number")
    return value


_DIMENSION_WORDS = {
    "[length]": "a length",
    "[mass] / [length] / [time] ** 2": "a pressure",
    "[mass] * [length] / [time] ** 2": "a force",
    "[mass] * [length] / [time] ** 3": "a force per time (weight rate)",
    "[time]": "a time",
    "1 / [time]": "a frequency or a rate per second",
    "[length] / [time]": "a speed",
    "[length] ** 2 / [time]": "an area per time (a leak coefficient)",
    "[length] ** 2": "an area",
    "[length] ** 3": "a volume",
    "[mass]": "a mass",
    "[mass] / [time]": "a mass flow",
    "[temperature]": "a temperature",
    "dimensionless": "a plain number",
}


def dimension_words(dim: Any) -> str:
    """pint's '[mass] / [length] / [time] ** 2' in plain words: 'a pressure'."""
    text = str(dim)
    return _DIMENSION_WORDS.get(text, f"a quantity of dimension {text}")


def format_si(value: float, si_unit: str, display_unit: str, digits: int = 4) -> str:
    """Render an SI value in a display unit, e.g. ``format_si(0.184, 'm', 'in') -> '7.25 in'``."""
    ureg = registry()
    qty = ureg.Quantity(value, si_unit).to(display_unit)
    return f"{qty.magnitude:.{digits}g} {display_unit}"


def convert(value: float, si_unit: str, display_unit: str) -> float:
    ureg = registry()
    return float(ureg.Quantity(value, si_unit).to(display_unit).magnitude)
