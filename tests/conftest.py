from __future__ import annotations

import functools
from pathlib import Path

import pytest

from airspring_rt.app.config_loader import load_config
from airspring_rt.config import StandConfig

ROOT = Path(__file__).resolve().parents[1]
LB_N = 4.4482216152605  # one pound-force in newtons
IN_M = 0.0254
PSI_PA = 6894.757293168


@pytest.fixture(scope="session")
def langley() -> StandConfig:
    return load_config(ROOT / "config" / "langley.yaml")


@pytest.fixture(scope="session")
def sim_cfg() -> StandConfig:
    return load_config(ROOT / "config" / "sim.yaml")


@functools.cache
def canopen_cfg() -> StandConfig:
    """``config/sim-canopen.yaml``: the simulated stand behind catalogue CANopen modules."""
    return load_config(ROOT / "config" / "sim-canopen.yaml")
