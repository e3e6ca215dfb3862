"""The simulated stand: the plant model plus what acts on it (the exciter, the drain programme,
faults) and the in-memory I/O port that the control cycle reads and writes.

:class:`SimulatedStand` owns a :class:`~sim_plant.model.PlantState` and advances it in virtual
time; it is driven by a runner (lockstep in the scenario runner and CI, wall clock in the
daemon's embedded default). :class:`DirectIo` is the ``io: direct`` implementation of
:class:`airspring_rt.io.IoPort`: no frames, no latency beyond the cycle's own.

The exciter force F_e(t) = F sin(2π f t) is applied only while the controller's exciter-enable
output is on (the amplifier's interlock input), and is sampled at least 20 times per period
(the plant holds inputs over a step). The ADC is oversampled at every plant sub-step and
averaged over each control period (a boxcar, the anti-aliasing of the real ADC node).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from airspring_rt.config import StandConfig
from airspring_rt.io import Measurements, Outputs
from sim_plant import model as pm
from sim_plant.faults import Faults


@dataclass
class Exciter:
    force_n: float = 0.0
    frequency_hz: float = 0.0
    phase_rad: float = 0.0

    def force_at(self, t_s: float) -> float:
        if self.force_n == 0.0 or self.frequency_hz <= 0.0:
            return 0.0
        return self.force_n * math.sin(2.0 * math.pi * self.frequency_hz * t_s + self.phase_rad)


@dataclass
class ForcePulse:
    force_n: float
    start_s: float
    end_s: float


class SimulatedStand:
    """The plant and its surroundings in virtual time. Not thread-safe."""

    def __init__(
        self,
        cfg: StandConfig,
        weight_n: float | None = None,
        start: pm.StartMode | None = None,
        seed: int | None = None,
        params: pm.PlantParams | None = None,
    ) -> None:
        sim = cfg.sim
        self.cfg = cfg
        self.params = params or pm.plant_params_from_config(cfg)
        w = (
            weight_n
            if weight_n is not None
            else (sim.initial_weight_n if sim else cfg.vehicle.reference_weight_n)
        )
        st: pm.StartMode = start or (sim.start if sim else "at_height")
        self.state = pm.initial_state(self.params, w, st)
        self.rng = np.random.default_rng(seed if seed is not None else (sim.seed if sim else 0))
        self.inputs = pm.default_inputs(self.params, valve_command=self.state.valve_position)
        # at_height starts in equilibrium with the bleed open and the balancing opening
        self.exciter = Exciter()
        self.pulses: list[ForcePulse] = []
        self.exciter_enabled = False
        self.valve_enabled = True
        self.t_s = 0.0
        self._acc_v = 0.0
        self._acc_p = 0.0
        self._acc_s = 0.0
        self._acc_n = 0
        self._last = pm.measure(self.state, self.params, self.rng)
        self._avg = (self._last.height_voltage_v, self._last.spring_pressure_gauge_pa,
                     self._last.supply_pressure_gauge_pa)  # fmt: skip
        self.max_force_step_s = self.params.max_step_s
        self.faults = Faults()
        self.rated_supply_gauge_pa = self.params.supply_pressure_rated_gauge_pa
        self._supply_set_gauge_pa = self.rated_supply_gauge_pa
        self._valve_cmd = self.inputs.valve_command
        self._bleed_open = True
        self._frozen_v: float | None = None
        self._applied_key: tuple[float, bool, int, float] | None = None

    # -- what acts on the plant -----------------------------------------------------------

    def apply_outputs(self, out: Outputs) -> None:
        """The controller's outputs as the hardware takes them (``io: direct``)."""
        self.set_valve(out.valve_opening, out.valve_enable)
        self.set_io(out.bleed_energised, out.exciter_enable)

    def set_valve(self, opening: float, enable: bool) -> None:
        """What the valve node drives: a disabled valve closes (air-to-open, fails closed)."""
        self.valve_enabled = enable
        self._valve_cmd = opening if enable else 0.0

    def set_io(self, bleed_energised: bool, exciter_enable: bool) -> None:
        """What the I/O node drives: de-energised solenoid = bleed open."""
        self._bleed_open = not bleed_energised
        self.exciter_enabled = exciter_enable

    def _apply_faults(self) -> None:
        f = self.faults
        key = (self._valve_cmd, self._bleed_open, f.changes, self._supply_set_gauge_pa)
        if key == self._applied_key:
            return
        self._applied_key = key
        cmd = 0.0 if f.on("valve_node_silent") else self._valve_cmd
        bleed_open = True if f.on("io_node_silent") else self._bleed_open
        if f.on("io_node_silent"):
            self.exciter_enabled = False
        supply = 0.0 if f.on("supply_lost") else self._supply_set_gauge_pa
        self.inputs = replace(
            self.inputs,
            valve_command=cmd,
            bleed_open=bleed_open,
            valve_stuck=f.on("valve_stuck"),
            leak_coefficient_m2_s=f.value("leak"),
            supply_pressure_gauge_pa=supply,
        )

    def set_weight_ramp(self, rate_n_s: float, target_n: float | None) -> None:
        self.inputs = replace(self.inputs, weight_rate_n_s=rate_n_s, weight_target_n=target_n)

    def set_exciter(self, force_n: float, frequency_hz: float) -> None:
        self.exciter = Exciter(force_n, frequency_hz, 0.0)

    def add_pulse(self, force_n: float, duration_s: float) -> None:
        self.pulses.append(ForcePulse(force_n, self.t_s, self.t_s + duration_s))

    def set_supply_pressure(self, gauge_pa: float) -> None:
        self._supply_set_gauge_pa = gauge_pa

    # -- time -----------------------------------------------------------------------------

    def _external_force(self, t_s: float) -> float:
        f = self.exciter.force_at(t_s) if self.exciter_enabled else 0.0
        for p in self.pulses:
            if p.start_s <= t_s < p.end_s:
                f += p.force_n
        return f

    def _chunk_s(self) -> float:
        h = self.max_force_step_s
        if self.exciter_enabled and self.exciter.frequency_hz > 0.0 and self.exciter.force_n:
            h = min(h, 1.0 / (20.0 * self.exciter.frequency_hz))
        return h

    def advance(self, dt_s: float) -> None:
        """Integrate over ``dt_s``; the ADC samples at every chunk and is averaged."""
        self._apply_faults()
        n = max(1, math.ceil(dt_s / self._chunk_s() - 1e-9))
        h = dt_s / n
        acc_v = acc_p = acc_s = 0.0
        inputs = self.inputs
        for i in range(n):
            force = self._external_force(self.t_s + (i + 0.5) * h)
            if force != inputs.excitation_force_n:
                inputs = replace(inputs, excitation_force_n=force)
            self.state = pm.step(self.state, inputs, h, self.params)
            s = pm.measure(self.state, self.params, self.rng)
            acc_v += s.height_voltage_v
            acc_p += s.spring_pressure_gauge_pa
            acc_s += s.supply_pressure_gauge_pa
        rate = self._rate_after()
        if rate != self.inputs.weight_rate_n_s:
            self.inputs = replace(self.inputs, weight_rate_n_s=rate)
        self.t_s += dt_s
        self._avg = (acc_v / n, acc_p / n, acc_s / n)
        self.pulses = [p for p in self.pulses if p.end_s > self.t_s]

    def _rate_after(self) -> float:
        """Stop the programme's ramp once its target is reached (the model holds the weight)."""
        tgt = self.inputs.weight_target_n
        r = self.inputs.weight_rate_n_s
        if (
            tgt is not None
            and r != 0.0
            and ((r < 0 and self.state.weight_n <= tgt) or (r > 0 and self.state.weight_n >= tgt))
        ):
            return 0.0
        return r

    @property
    def weight_ramping(self) -> bool:
        return self.inputs.weight_rate_n_s != 0.0

    # -- what the sensors see ---------------------------------------------------------------

    def sensed(self) -> tuple[float, float, float]:
        """(pot voltage, spring gauge pressure, supply gauge pressure) averaged over the last
        period, as the ADC delivers them, with the sensor faults applied."""
        v, p, sup = self._avg
        f = self.faults
        if f.on("height_sensor_frozen"):
            if self._frozen_v is None:
                self._frozen_v = v
            v = self._frozen_v
        else:
            self._frozen_v = None
        if f.on("height_sensor_open"):
            v = 0.0
        if f.on("pressure_sensor_open"):
            p = 0.0
        return v, p, sup

    def sensor_flags(self) -> tuple[bool, bool, bool]:
        """What the ADC node's own diagnostics see: (pot ok, spring transducer ok, supply
        transducer ok). An open wire reads a rail and is flagged; a frozen reading is not."""
        f = self.faults
        return (not f.on("height_sensor_open"), not f.on("pressure_sensor_open"), True)

    def truth(self) -> dict[str, Any]:
        st = self.state
        p_atm = self.params.atmospheric_pressure_abs_pa
        return {
            "t_ns": st.t_ns,
            "height_m": st.height_m,
            "velocity_m_s": st.velocity_m_s,
            "pressure_gauge_pa": st.pressure_abs_pa - p_atm,
            "weight_n": st.weight_n,
            "air_mass_kg": st.air_mass_kg,
            "valve_position": st.valve_position,
            "valve_command": self.inputs.valve_command,
            "bleed_open": self.inputs.bleed_open,
            "exciter_force_n": self._external_force(self.t_s),
            "supply_pressure_gauge_pa": st.supply_pressure_gauge_pa,
        }


class DirectIo:
    """``io: direct``: the cycle reads the simulated sensors and writes the simulated actuators
    in memory. Never raises (the stand's methods do no I/O). A silent node's readings stop
    updating: their age grows and, after ``node_timeout_ns``, the node is reported lost."""

    def __init__(self, stand: SimulatedStand, node_timeout_ns: int = 300_000_000) -> None:
        self.stand = stand
        self.estop_ok = True
        self.zone_clear = True
        self.node_timeout_ns = node_timeout_ns
        self._last: dict[str, tuple[int, tuple[float, ...]]] = {}

    def _sample(
        self, node: str, now_ns: int, values: tuple[float, ...]
    ) -> tuple[int, tuple[float, ...]]:
        if not self.stand.faults.on(f"{node}_node_silent") or node not in self._last:
            self._last[node] = (now_ns, values)
        t, vals = self._last[node]
        return now_ns - t, vals

    def read(self, now_ns: int) -> Measurements:
        st = self.stand
        v, p, s = st.sensed()
        pot_ok, p_ok, s_ok = st.sensor_flags()
        p_relief = st.params.relief_setpoint_gauge_pa
        relief = st.state.pressure_abs_pa - st.params.atmospheric_pressure_abs_pa > p_relief
        adc_age, (v, p, s, pot_f, p_f, s_f) = self._sample(
            "adc", now_ns, (v, p, s, float(pot_ok), float(p_ok), float(s_ok))
        )
        valve_age, (x,) = self._sample("valve", now_ns, (st.state.valve_position,))
        io_age, io_vals = self._sample(
            "io",
            now_ns,
            (float(not st.inputs.bleed_open), float(self.estop_ok), float(self.zone_clear),
             float(relief), float(st.exciter_enabled)),
        )  # fmt: skip
        bleed_closed, estop_ok, zone_clear, relief_open, exciter_on = (b > 0.5 for b in io_vals)
        lim = self.node_timeout_ns
        adc_ok, valve_ok, io_ok = adc_age <= lim, valve_age <= lim, io_age <= lim
        return Measurements(
            t_ns=now_ns,
            height_v=v,
            pot_supply_v=st.params.pot_supply_v,
            spring_pressure_gauge_pa=p,
            supply_pressure_gauge_pa=s,
            valve_position=x,
            bleed_closed=bleed_closed,
            estop_ok=estop_ok,
            zone_clear=zone_clear,
            relief_open=relief_open,
            exciter_on=exciter_on,
            height_age_ns=adc_age,
            pressure_age_ns=adc_age,
            valve_age_ns=valve_age,
            io_age_ns=io_age,
            height_valid=pot_f > 0.5,
            pressure_valid=p_f > 0.5,
            supply_pressure_valid=s_f > 0.5,
            valve_fault=False,
            adc_node_ok=adc_ok,
            valve_node_ok=valve_ok,
            io_node_ok=io_ok,
            bus_ok=True,
            nodes_ok=adc_ok and valve_ok and io_ok,
        )

    def write(self, outputs: Outputs, now_ns: int) -> None:
        del now_ns
        self.stand.apply_outputs(outputs)
