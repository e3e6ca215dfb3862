"""Fakes for the core's tests: healthy measurements with the dither a live ADC shows, and an I/O
port whose actuator feedbacks follow what was written (no plant)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from airspring_rt.io import Measurements, Outputs
from tests.conftest import PSI_PA

#: One potentiometer ADC count (16 bits over 100 V) and one spring-pressure count.
POT_LSB_V = 100.0 / 65536
P_LSB_PA = 300 * PSI_PA / 65536


def healthy(t_ns: int = 0, **kw: Any) -> Measurements:
    """A healthy stand at h = H with 41,500 lb (75 psig), every node fresh."""
    base: dict[str, Any] = dict(
        t_ns=t_ns, height_v=50.0, pot_supply_v=100.0, spring_pressure_gauge_pa=75 * PSI_PA,
        supply_pressure_gauge_pa=300 * PSI_PA, valve_position=0.05, bleed_closed=False,
        supply_isolation_open=False, estop_ok=True, zone_clear=True, relief_open=False,
        pressure_switch_high=True, exciter_on=False, height_age_ns=0, pressure_age_ns=0,
        valve_age_ns=0, io_age_ns=0, height_valid=True, pressure_valid=True,
        supply_pressure_valid=True, valve_faults=0, adc_node_ok=True, valve_node_ok=True,
        io_node_ok=True, bus_ok=True, nodes_ok=True, io_errors=0, foreign_frames=0,
        alive_anomalies=0, node_rx_errors=0,
    )  # fmt: skip
    base.update(kw)
    return Measurements(**base)


class EchoIo:
    """An IoPort that returns ``self.m`` with a count of dither on the height and pressure
    readings (a live ADC never repeats for long) and feedbacks that follow the last write."""

    def __init__(self, m: Measurements | None = None) -> None:
        self.m = m if m is not None else healthy()
        self.written: list[Outputs] = []
        self.dither = True
        self.echo = True
        self._k = 0

    def read(self, now_ns: int) -> Measurements:
        self._k += 1
        m = replace(self.m, t_ns=now_ns)
        if self.dither:
            s = 1 if self._k % 2 else -1
            m = replace(
                m,
                height_v=m.height_v + s * POT_LSB_V,
                spring_pressure_gauge_pa=m.spring_pressure_gauge_pa + s * P_LSB_PA,
            )
        if self.echo and self.written:
            o = self.written[-1]
            m = replace(
                m,
                bleed_closed=o.bleed_energised,
                supply_isolation_open=o.supply_isolation_open,
                exciter_on=o.exciter_enable,
                valve_position=o.valve_opening if o.valve_enable else 0.0,
            )
        return m

    def write(self, outputs: Outputs, now_ns: int) -> None:
        self.written.append(outputs)
