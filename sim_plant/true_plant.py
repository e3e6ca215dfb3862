"""Seeded true plants that differ from their config: what ``sim.true_plant`` holds for a
commissioning rehearsal (``airspringctl commission rehearse --perturb SEED``).

Each constant the commissioning identifies is drawn uniformly within ±``spread`` of the
config's value and written in the config's own keys and units, so the result can be pasted
into a YAML file's ``sim.true_plant`` section and read back by the loader.
"""

from __future__ import annotations

import numpy as np

from airspring_rt.config import IN_M, LB_KG, LB_N, StandConfig

__all__ = ["PERTURBED_KEYS", "perturbed_overrides"]

_IN2 = IN_M**2
_IN3 = IN_M**3

#: dotted key -> (attribute path, SI per written unit, written unit)
PERTURBED_KEYS: dict[str, tuple[str, float, str]] = {
    "spring.effective_area": ("spring.effective_area_m2", _IN2, "in^2"),
    "spring.area_slope": ("spring.area_slope_m", IN_M, "in"),
    "spring.volume_per_bellows": ("spring.volume_per_bellows_m3", _IN3, "in^3"),
    "spring.sidewall_damping": ("spring.sidewall_damping_n_s_per_m", LB_N / IN_M, "lbf*s/in"),
    "bleed.nozzle_coefficient": ("bleed.nozzle_coefficient_m2_s", _IN2, "in^2/s"),
    "supply.valve.flow_capacity": ("supply.valve.flow_capacity_kg_s", LB_KG, "lb/s"),
}


def _get(cfg: StandConfig, path: str) -> float:
    obj: object = cfg
    for part in path.split("."):
        obj = getattr(obj, part)
    assert isinstance(obj, float)
    return obj


def perturbed_overrides(
    cfg: StandConfig,
    seed: int,
    spread: float = 0.15,
    keys: tuple[str, ...] = tuple(PERTURBED_KEYS),
) -> dict[str, str]:
    """``{dotted key: "value unit"}``, each of ``keys`` off the config by a seeded uniform
    factor in [1 − spread, 1 + spread]."""
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread {spread} must lie in 0 .. 1")
    rng = np.random.default_rng(seed)
    out: dict[str, str] = {}
    for key in keys:
        path, per_unit, unit = PERTURBED_KEYS[key]
        factor = 1.0 + spread * (2.0 * float(rng.random()) - 1.0)
        out[key] = f"{_get(cfg, path) * factor / per_unit:.6g} {unit}"
    return out
