"""The supply valve's flow characteristic and its inverse (appendix C).

Shared by the controller (which turns its flow command into an opening through the inverse)
and the simulated plant (which turns the actuator's stem position into flow), so the two can
never disagree about what an opening means.

Flow through the valve, mass per second::

    w_c = C · f(x) · (p_sup / p_sup,rated) · φ(p_spring / p_sup)

* ``C`` the full-open flow at rated supply pressure, choked (``flow_capacity``);
* ``f`` the inherent characteristic: linear ``f(x) = x``, or equal-percentage
  ``f(x) = (R^x − 1)/(R − 1)`` with rangeability R: it passes through 0 and 1 and its slope
  df/dx = ln R · (f + 1/(R−1)) is proportional to flow, which is what gives appendix C its
  gain compensation (G_c ∝ w_c);
* ``φ`` the compressible-orifice flow function with critical ratio b: 1 while choked
  (r ≤ b), the ellipse √(1 − ((r − b)/(1 − b))²) when subsonic, 0 for r ≥ 1 (a check valve:
  the spring never blows back into the supply). Pressures absolute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from airspring_rt.config import StandConfig


@dataclass(frozen=True)
class ValveModel:
    characteristic: Literal["linear", "equal_percentage"]
    rangeability: float
    flow_capacity_kg_s: float
    supply_rated_abs_pa: float
    critical_pressure_ratio: float

    @classmethod
    def from_config(cls, cfg: StandConfig) -> ValveModel:
        v = cfg.supply.valve
        return cls(
            characteristic=v.characteristic,
            rangeability=v.rangeability,
            flow_capacity_kg_s=v.flow_capacity_kg_s,
            supply_rated_abs_pa=cfg.supply.pressure_gauge_pa + cfg.air.atmospheric_pressure_abs_pa,
            critical_pressure_ratio=v.critical_pressure_ratio,
        )

    def characteristic_fraction(self, opening: float) -> float:
        """f(x), the fraction of full flow at stem position x (0..1, clipped)."""
        x = 0.0 if opening < 0.0 else opening  # min(max(opening, 0), 1): the same, NaN too
        x = 1.0 if x > 1.0 else x
        if self.characteristic == "linear":
            return x
        r = self.rangeability
        return float((r**x - 1.0) / (r - 1.0))

    def opening_for_fraction(self, fraction: float) -> float:
        """x = f⁻¹(fraction), clipped to 0..1."""
        f = 0.0 if fraction < 0.0 else fraction  # min(max(fraction, 0), 1)
        f = 1.0 if f > 1.0 else f
        if self.characteristic == "linear":
            return f
        r = self.rangeability
        return math.log1p(f * (r - 1.0)) / math.log(r)

    def flow_function(self, spring_abs_pa: float, supply_abs_pa: float) -> float:
        """φ: 1 when choked, the subsonic ellipse above the critical ratio, 0 with no Δp."""
        if supply_abs_pa <= 0.0 or spring_abs_pa >= supply_abs_pa:
            return 0.0
        r = spring_abs_pa / supply_abs_pa
        b = self.critical_pressure_ratio
        if r <= b:
            return 1.0
        z = (r - b) / (1.0 - b)
        q = 1.0 - z * z
        return math.sqrt(q if q > 0.0 else 0.0)  # max(0, q)

    def max_flow_kg_s(self, spring_abs_pa: float, supply_abs_pa: float) -> float:
        """Flow with the valve full open at these pressures."""
        return (
            self.flow_capacity_kg_s
            * (supply_abs_pa / self.supply_rated_abs_pa)
            * self.flow_function(spring_abs_pa, supply_abs_pa)
        )

    def flow_kg_s(self, opening: float, spring_abs_pa: float, supply_abs_pa: float) -> float:
        """w_c at stem position ``opening``."""
        return self.characteristic_fraction(opening) * self.max_flow_kg_s(
            spring_abs_pa, supply_abs_pa
        )

    def opening_for_flow(
        self, flow_kg_s: float, spring_abs_pa: float, supply_abs_pa: float
    ) -> float:
        """The inverse: the opening that passes ``flow_kg_s`` at these pressures (clipped 0..1;
        1 when the pressures allow no flow and flow is asked for)."""
        if flow_kg_s <= 0.0:
            return 0.0
        w_max = self.max_flow_kg_s(spring_abs_pa, supply_abs_pa)
        if w_max <= 0.0:
            return 1.0
        return self.opening_for_fraction(flow_kg_s / w_max)
