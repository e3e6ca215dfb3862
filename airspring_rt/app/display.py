"""Display units, chosen once: every human-facing number (``airspringctl`` status and replies,
reports, scenario summaries, plots) goes through here.

``us`` (the default, as the paper and the stand's drawings are): in, mil, psig, lb, lb/s,
in²/s; ``si``: mm, kPa, N (kN), N/s, mm²/s. The choice comes from ``--units`` (CLI), else
``AIRSPRING_UNITS``, else the config's ``display_units``. Values inside the programme stay SI
(``height_m``); only the rendered text changes. Names shown next to a value carry the display
unit (``overshoot_in``), never the SI unit of the field it came from.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Literal

from airspring_rt.config import IN_M, LB_N, PSI_PA

Units = Literal["us", "si"]
UNITS: tuple[str, ...] = ("us", "si")


@dataclass(frozen=True)
class Unit:
    """One display unit: its label and the factor from SI (display = SI × factor)."""

    label: str
    factor: float
    digits: int  # decimals (negative: significant digits, for values spanning decades)

    def value(self, si: Any) -> Any:
        """SI -> display; a float or a numpy array."""
        return si * self.factor

    def text(self, si: float | None, *, sign: bool = False) -> str:
        if si is None or not math.isfinite(si):
            return "unknown"
        if self.digits < 0:
            return f"{si * self.factor:{'+' if sign else ''}.{-self.digits}g} {self.label}"
        fmt = f"{{:{'+' if sign else ''}.{self.digits}f}}"
        return f"{fmt.format(si * self.factor)} {self.label}"


# quantity kind -> unit, per system
_TABLE: dict[str, dict[str, Unit]] = {
    "us": {
        "length": Unit("in", 1 / IN_M, 4),
        "small_length": Unit("mil", 1000 / IN_M, 2),
        "speed": Unit("in/s", 1 / IN_M, 3),
        "pressure": Unit("psig", 1 / PSI_PA, 2),
        "pressure_diff": Unit("psi", 1 / PSI_PA, 2),
        "force": Unit("lb", 1 / LB_N, 0),
        "force_rate": Unit("lb/s", 1 / LB_N, 0),
        "leak": Unit("in^2/s", 1 / IN_M**2, -3),
        "mass_flow": Unit("lb/s", 1 / 0.45359237, 4),
        "fraction": Unit("%", 100.0, 1),
        "time": Unit("s", 1.0, 3),
        "frequency": Unit("Hz", 1.0, 3),
    },
    "si": {
        "length": Unit("mm", 1000.0, 3),
        "small_length": Unit("mm", 1000.0, 3),
        "speed": Unit("mm/s", 1000.0, 2),
        "pressure": Unit("kPa(g)", 1e-3, 2),
        "pressure_diff": Unit("kPa", 1e-3, 2),
        "force": Unit("N", 1.0, 0),
        "force_rate": Unit("N/s", 1.0, 0),
        "leak": Unit("mm^2/s", 1e6, -3),
        "mass_flow": Unit("kg/s", 1.0, 4),
        "fraction": Unit("%", 100.0, 1),
        "time": Unit("s", 1.0, 3),
        "frequency": Unit("Hz", 1.0, 3),
    },
}

# SI unit of a quantity (as the loader and the fault table spell it) -> kind
_SI_KIND = {
    "m": "length",
    "m/s": "speed",
    "Pa": "pressure",
    "N": "force",
    "N/s": "force_rate",
    "m^2/s": "leak",
    "kg/s": "mass_flow",
    "s": "time",
    "": "fraction",
}


def choose(config_units: str | None = None, flag: str | None = None) -> Units:
    """The flag, else ``AIRSPRING_UNITS``, else the config's ``display_units``, else us."""
    for cand in (flag, os.environ.get("AIRSPRING_UNITS"), config_units):
        if cand in UNITS:
            return cand  # type: ignore[return-value]
    return "us"


@dataclass(frozen=True)
class Display:
    """Rendering in one unit system."""

    units: Units = "us"

    def unit(self, kind: str) -> Unit:
        return _TABLE[self.units][kind]

    def label(self, kind: str) -> str:
        return self.unit(kind).label

    def value(self, kind: str, si: Any) -> Any:
        return self.unit(kind).value(si)

    def text(self, kind: str, si: float | None, *, sign: bool = False) -> str:
        return self.unit(kind).text(si, sign=sign)

    def si_text(self, si: float, si_unit: str) -> str:
        """A value given with its SI unit string (e.g. a fault's value in ``m^2/s``)."""
        kind = _SI_KIND.get(si_unit)
        if kind is None:
            return f"{si:.6g} {si_unit}"
        return self.text(kind, si)

    def kind_of(self, si_unit: str) -> str | None:
        return _SI_KIND.get(si_unit)

    def example(self, si_unit: str) -> str:
        """An example of what to type for a quantity of this SI unit, in the display units."""
        kind = _SI_KIND.get(si_unit, "")
        return {
            "length": "'0.1 in'" if self.units == "us" else "'2.5 mm'",
            "speed": "'0.01 in/s'" if self.units == "us" else "'0.25 mm/s'",
            "pressure": "'20 psig'" if self.units == "us" else "'140 kPa'",
            "force_rate": "'-670 lb/s'" if self.units == "us" else "'-3000 N/s'",
            "leak": "'2e-4 in^2/s'" if self.units == "us" else "'0.13 mm^2/s'",
            "time": "'5 s'",
            "fraction": "0.5 (a fraction 0..1)",
        }.get(kind, f"a value in {si_unit}")


def field_name(base: str, kind: str, d: Display) -> str:
    """``overshoot`` + length -> ``overshoot_in`` (us) / ``overshoot_mm`` (si)."""
    label = d.label(kind).replace("/", "_per_").replace("^2", "2").replace("(g)", "g")
    return f"{base}_{label.replace('%', 'pct')}"
