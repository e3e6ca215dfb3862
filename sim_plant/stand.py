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
from typing import Any, cast

import numpy as np

from airspring_rt.config import StandConfig
from airspring_rt.io import (
    AGE_NEVER_NS,
    VALVE_FAULT_NO_SUPPLY,
    VALVE_FAULT_STUCK,
    Measurements,
    Outputs,
)
from sim_plant import model as pm
from sim_plant.diagnostics import (
    PressureSwitch,
    StuckMonitor,
    no_instrument_air,
    pot_at_rail,
    pot_counts,
)
from sim_plant.faults import Faults

# ADC noise draws per batch (SimulatedStand._normals): 256 periods of 4 samples of 3 channels.
_NORMAL_BATCH = 3072

# Sensor faults whose effect depends on when they began (sensed()).
_ONSET_FAULTS = (
    "height_sensor_stuck",
    "height_sensor_drift",
    "height_sensor_jump",
    "pressure_sensor_drift",
)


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
        # the true plant, when the config names one (``sim.true_plant``), else the config
        true_cfg = sim.true_plant if sim is not None and sim.true_plant is not None else cfg
        self.params = params or pm.plant_params_from_config(true_cfg)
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
        # The ADC noise: self.rng's standard normals drawn in batches (_normals()).
        self._normal_rng = self.rng
        self._normal_buf: list[float] = []
        self._normal_i = 0
        self._avg = (self._last.height_voltage_v, self._last.spring_pressure_gauge_pa,
                     self._last.supply_pressure_gauge_pa)  # fmt: skip
        self.max_force_step_s = self.params.max_step_s
        self.faults = Faults()
        self.rated_supply_gauge_pa = self.params.supply_pressure_rated_gauge_pa
        self._supply_set_gauge_pa = self.rated_supply_gauge_pa
        self._valve_cmd = self.inputs.valve_command
        self._bleed_open = True
        # The supply isolation valve starts as the hardware was left: open (at_height starts in
        # equilibrium on the balancing opening); the first command that does not open it closes it.
        self._isolation_open = self.inputs.supply_isolation_open
        self._frozen_v: float | None = None
        self._applied_key: tuple[float, bool, bool, int, float] | None = None
        # Sensor-fault state (sensed()): onsets (time, value), the stuck reading, and their own
        # noise generator, so the plant's noise sequence is the same with or without them.
        self._fault_changes = -1
        self._onset: dict[str, tuple[float, float]] = {}
        self._stuck_v = 0.0
        seed_seq = cast(np.random.SeedSequence, self.rng.bit_generator.seed_seq)
        self._fault_rng = np.random.default_rng(seed_seq.spawn(1)[0])
        self._noise_t_s: float | None = None
        self._noise = (0.0, 0.0)
        # The independent spring pressure switch (personnel pressure, 0.5 psi dead band).
        self.pressure_switch = PressureSwitch.at(
            cfg.limits.personnel_pressure_gauge_pa,
            self.state.pressure_abs_pa - self.params.atmospheric_pressure_abs_pa,
        )

    # -- what acts on the plant -----------------------------------------------------------

    def apply_outputs(self, out: Outputs) -> None:
        """The controller's outputs as the hardware takes them (``io: direct``)."""
        self.set_valve(out.valve_opening, out.valve_enable)
        self.set_io(
            out.bleed_energised,
            out.exciter_enable,
            supply_isolation_open=out.supply_isolation_open,
        )

    def set_valve(self, opening: float, enable: bool) -> None:
        """What the valve node drives: a disabled valve closes (air-to-open, fails closed)."""
        self.valve_enabled = enable
        self._valve_cmd = opening if enable else 0.0

    def set_io(
        self, bleed_energised: bool, exciter_enable: bool, *, supply_isolation_open: bool = False
    ) -> None:
        """What the I/O node drives: de-energised solenoid = bleed open; de-energised supply
        isolation valve = closed."""
        self._bleed_open = not bleed_energised
        self.exciter_enabled = exciter_enable or "exciter_stuck_on" in self.faults.active
        self._isolation_open = supply_isolation_open

    def _apply_faults(self) -> None:
        f = self.faults
        key = (
            self._valve_cmd,
            self._bleed_open,
            self._isolation_open,
            f.changes,
            self._supply_set_gauge_pa,
        )
        if key == self._applied_key:
            return
        self._applied_key = key
        if f.changes != self._fault_changes:
            self._note_fault_onsets()
        active = f.active
        inp = self.inputs
        if not active:  # no fault: the commands as they are (the general path's values)
            self.inputs = pm.PlantInputs(
                self._valve_cmd, self._supply_set_gauge_pa, self._bleed_open,
                inp.excitation_force_n, inp.weight_rate_n_s, inp.weight_target_n, 0.0,
                inp.relief_enabled, False, self._isolation_open,
            )  # fmt: skip
            return
        cmd = 0.0 if f.on("valve_node_silent") else self._valve_cmd
        if f.on("supply_valve_stuck_open"):  # the stem goes there and stays, whatever commanded
            cmd = f.value("supply_valve_stuck_open")
        io_dead = f.on("io_node_silent")
        bleed_open = True if io_dead else self._bleed_open
        if f.on("bleed_stuck_closed"):
            bleed_open = False
        isolation_open = False if io_dead else self._isolation_open
        if f.on("isolation_stuck_open"):
            isolation_open = True
        if io_dead and not f.on("exciter_stuck_on"):
            self.exciter_enabled = False
        if f.on("exciter_stuck_on"):
            self.exciter_enabled = True
        supply = 0.0 if f.on("supply_lost") else self._supply_set_gauge_pa
        # (PlantInputs in field order: dataclasses.replace's values, without its introspection)
        self.inputs = pm.PlantInputs(
            cmd, supply, bleed_open, inp.excitation_force_n, inp.weight_rate_n_s,
            inp.weight_target_n, f.value("leak"), inp.relief_enabled, f.on("valve_stuck"),
            isolation_open,
        )  # fmt: skip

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
        """Integrate over ``dt_s``; the ADC samples at every chunk and is averaged.

        One :func:`~sim_plant.model.step_chunks` call: bit-for-bit the chunk-by-chunk
        ``step`` + ``measure`` loop (external force at each chunk's midpoint, one ADC sample
        at each chunk's end with ``measure``'s three normal draws), without its per-chunk
        objects."""
        self._apply_faults()
        n = max(1, math.ceil(dt_s / self._chunk_s() - 1e-9))
        h = dt_s / n
        heights: list[float] = []
        pressures: list[float] = []
        self.state = pm.step_chunks(
            self.state, self.inputs, h, n, self.params, self._chunk_forces(n, h), heights, pressures
        )
        normals, i0 = self._normals(3 * n)
        self._avg = pm.adc_boxcar(
            self.params, heights, pressures, self.state.supply_pressure_gauge_pa, normals, i0
        )
        rate = self._rate_after()
        if rate != self.inputs.weight_rate_n_s:
            self.inputs = replace(self.inputs, weight_rate_n_s=rate)
        self.t_s += dt_s
        if self.pulses:
            self.pulses = [p for p in self.pulses if p.end_s > self.t_s]

    def _chunk_forces(self, n: int, h: float) -> list[float] | None:
        """F_e at the midpoints of the ``n`` chunks of ``h`` from now; ``None`` when it is the
        inputs' (0) throughout: exciter off, or no force or frequency, and no pulse."""
        ex = self.exciter
        if not self.pulses and not (
            self.exciter_enabled and ex.force_n != 0.0 and ex.frequency_hz > 0.0
        ):
            return None if self.inputs.excitation_force_n == 0.0 else [0.0] * n
        t0 = self.t_s
        return [self._external_force(t0 + (i + 0.5) * h) for i in range(n)]

    def _normals(self, count: int) -> tuple[list[float], int]:
        """``count`` standard normals from ``self.rng`` (a list and the index of the first):
        the very values that ``count / 3`` ``rng.standard_normal(3)`` calls would return, drawn
        ``_NORMAL_BATCH`` at a time, so the generator runs up to one batch ahead of them."""
        buf = self._normal_buf
        i = self._normal_i
        if self._normal_rng is not self.rng:  # a new generator: its draws from now on
            self._normal_rng = self.rng
            buf = []
            i = 0
        if i + count > len(buf):
            buf = buf[i:] + self.rng.standard_normal(max(count, _NORMAL_BATCH)).tolist()
            i = 0
        self._normal_buf = buf
        self._normal_i = i + count
        return buf, i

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
        if f.changes != self._fault_changes:
            self._note_fault_onsets()
        if f.on("height_sensor_frozen"):
            if self._frozen_v is None:
                self._frozen_v = v
            v = self._frozen_v
        else:
            self._frozen_v = None
        if self._onset or "pressure_sensor_stuck" in f.active:
            v, p = self._stuck_drift_jump(v, p)
        if f.on("height_sensor_open"):
            v = 0.0
        if f.on("pressure_sensor_open"):
            p = 0.0
        return v, p, sup

    def _note_fault_onsets(self) -> None:
        """Record when each time-dependent sensor fault began (the stand's time when it first
        notices it: the next reading or plant step after ``Faults.set``); a new value restarts
        it. Called from :meth:`sensed` and from every plant step, so the onset is the same
        whichever I/O path reads the sensors, and whether or not the ADC node is alive."""
        f = self.faults
        self._fault_changes = f.changes
        for name in _ONSET_FAULTS:
            value = f.active.get(name)
            if value is None:
                self._onset.pop(name, None)
                continue
            onset = self._onset.get(name)
            if onset is None or onset[1] != value:
                self._onset[name] = (self.t_s, value)
                if name == "height_sensor_stuck":
                    self._stuck_v = self._avg[0]

    def _fault_noise(self) -> tuple[float, float]:
        """Noise for a stuck sensor, one draw per period (repeated readings agree)."""
        if self._noise_t_s != self.t_s:
            self._noise_t_s = self.t_s
            n_pot, n_spring = self._fault_rng.standard_normal(2)
            self._noise = (float(n_pot), float(n_spring))
        return self._noise

    def _stuck_drift_jump(self, v: float, p: float) -> tuple[float, float]:
        """``height_sensor_stuck`` / ``_drift`` / ``_jump``, ``pressure_sensor_drift`` and
        ``pressure_sensor_stuck``: no flag, the readings stay inside the ADC's input ranges (a
        gauge transducer reads no lower than 0), the noise is each sensor's configured RMS."""
        prm = self.params
        onset = self._onset
        if onset:
            if "height_sensor_stuck" in onset:
                v = self._stuck_v + prm.pot_noise_rms_v * self._fault_noise()[0]
            drift = onset.get("height_sensor_drift")
            if drift is not None:
                v += prm.pot_gain_v_per_m * drift[1] * (self.t_s - drift[0])
            jump = onset.get("height_sensor_jump")
            if jump is not None:
                v += prm.pot_gain_v_per_m * jump[1]
            v = min(max(v, 0.0), prm.pot_adc_full_scale_v)
            p_drift = onset.get("pressure_sensor_drift")
            if p_drift is not None:
                p += p_drift[1] * (self.t_s - p_drift[0])
                p = min(max(p, 0.0), prm.spring_sensor_range_gauge_pa)
        stuck_p = self.faults.active.get("pressure_sensor_stuck")
        if stuck_p is not None:
            p = stuck_p + prm.spring_sensor_noise_rms_pa * self._fault_noise()[1]
            p = min(max(p, 0.0), prm.spring_sensor_range_gauge_pa)
        return v, p

    def pressure_switch_high(self) -> bool:
        """The independent spring pressure switch as the I/O node reads it: True = above the
        personnel pressure (up at the set-point, down 0.5 psi below), from the true spring
        pressure; ``pressure_switch_stuck_low`` makes it read below. Idempotent within a
        period, so every reader sees the same."""
        p_gauge = self.state.pressure_abs_pa - self.params.atmospheric_pressure_abs_pa
        high = self.pressure_switch.update(p_gauge)
        return high and "pressure_switch_stuck_low" not in self.faults.active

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
            "supply_isolation_open": self.inputs.supply_isolation_open,
            "exciter_force_n": self._external_force(self.t_s),
            "supply_pressure_gauge_pa": st.supply_pressure_gauge_pa,
        }


class DirectIo:
    """``io: direct``: the cycle reads the simulated sensors and writes the simulated actuators
    in memory. Never raises (the stand's methods do no I/O). A silent node's readings stop
    updating: their age grows; its data are no longer valid after ``data_timeout_ns`` (the
    DBC's 20 ms ``RxTimeoutMs`` of the cyclic frames, as through CAN) and, after
    ``node_timeout_ns``, the node is reported lost. A node silent from the start reports the
    fail-safe values of :meth:`Measurements.never` (and :data:`AGE_NEVER_NS`), as the CAN driver
    does before a node's first frame.

    The node-side diagnostics are the simulated nodes' own rules (:mod:`sim_plant.diagnostics`):
    ``valve_faults`` carries ``FaultStuck`` (the stem does not follow the last command) and
    ``FaultNoSupply`` (no instrument air); there is no node watchdog and no over-temperature
    here, so those bits stay 0. ``height_valid`` also drops when the reading is within 16 counts
    of a rail (``PotAtRail``). There is no bus: ``io_errors``, ``foreign_frames``,
    ``alive_anomalies`` and ``node_rx_errors`` are 0, ``bus_ok`` is True."""

    def __init__(
        self,
        stand: SimulatedStand,
        node_timeout_ns: int = 300_000_000,
        data_timeout_ns: int = 20_000_000,
    ) -> None:
        self.stand = stand
        self.estop_ok = True
        self.zone_clear = True
        self.node_timeout_ns = node_timeout_ns
        self.data_timeout_ns = data_timeout_ns
        self._last: dict[str, tuple[int, tuple[float, ...]]] = {}
        self._valve_target = 0.0  # the opening the positioner was last told (0: disabled)
        self._stuck = StuckMonitor()

    def _sample(
        self, node: str, now_ns: int, values: tuple[float, ...], never: tuple[float, ...]
    ) -> tuple[int, tuple[float, ...]]:
        if not self.stand.faults.on(f"{node}_node_silent"):
            self._last[node] = (now_ns, values)
        last = self._last.get(node)
        if last is None:  # silent since the start: nothing was ever received
            return AGE_NEVER_NS, never
        t, vals = last
        return now_ns - t, vals

    def read(self, now_ns: int) -> Measurements:
        st = self.stand
        if st.faults.active:
            return self._read_faulted(now_ns)
        # No fault: every node is alive and reports now (age 0), nothing is flagged but a pot
        # at a rail; the same values as the general path (_read_faulted), without its tuples.
        v, p, s = st.sensed()
        pot_ok = not pot_at_rail(pot_counts(v))
        prm = st.params
        state = st.state
        relief = state.pressure_abs_pa - prm.atmospheric_pressure_abs_pa > (
            prm.relief_setpoint_gauge_pa
        )
        x = state.valve_position
        faults = 0
        if self._stuck.update(self._valve_target, x, round(st.t_s * 1e9)):  # plant time
            faults |= VALVE_FAULT_STUCK
        if no_instrument_air(state.supply_pressure_gauge_pa):
            faults |= VALVE_FAULT_NO_SUPPLY
        inp = st.inputs
        bleed_closed = not inp.bleed_open
        exciter_on = st.exciter_enabled
        isolation_open = inp.supply_isolation_open
        switch = st.pressure_switch_high()
        estop_ok = self.estop_ok
        zone_clear = self.zone_clear
        last = self._last
        last["adc"] = (now_ns, (v, p, s, float(pot_ok), 1.0, 1.0))
        last["valve"] = (now_ns, (x, float(faults)))
        last["io"] = (now_ns, (float(bleed_closed), float(estop_ok), float(zone_clear),
                               float(relief), float(exciter_on), float(isolation_open),
                               float(switch)))  # fmt: skip
        lim = self.node_timeout_ns
        ok = lim >= 0  # age 0
        fresh = self.data_timeout_ns > 0  # age 0
        return Measurements(
            now_ns, v, prm.pot_supply_v, p, s, x, bleed_closed, isolation_open,
            float(estop_ok) > 0.5, float(zone_clear) > 0.5, relief, switch, exciter_on, 0, 0, 0, 0,
            fresh and pot_ok, fresh, fresh, faults, ok, ok, ok, True, ok, 0, 0, 0, 0,
        )  # fmt: skip

    def _read_faulted(self, now_ns: int) -> Measurements:
        st = self.stand
        v, p, s = st.sensed()
        pot_ok, p_ok, s_ok = st.sensor_flags()
        pot_ok = pot_ok and not pot_at_rail(pot_counts(v))
        p_relief = st.params.relief_setpoint_gauge_pa
        relief = st.state.pressure_abs_pa - st.params.atmospheric_pressure_abs_pa > p_relief
        adc_age, (v, p, s, pot_f, p_f, s_f) = self._sample(
            "adc", now_ns, (v, p, s, float(pot_ok), float(p_ok), float(s_ok)), _NEVER_ADC
        )
        x = st.state.valve_position
        faults = 0
        if not st.faults.on("valve_node_silent"):  # the node's diagnostics die with it
            if self._stuck.update(self._valve_target, x, round(st.t_s * 1e9)):  # plant time
                faults |= VALVE_FAULT_STUCK
            if no_instrument_air(st.state.supply_pressure_gauge_pa):
                faults |= VALVE_FAULT_NO_SUPPLY
        valve_age, (x, valve_faults) = self._sample(
            "valve", now_ns, (x, float(faults)), _NEVER_VALVE
        )
        io_age, io_vals = self._sample(
            "io",
            now_ns,
            (float(not st.inputs.bleed_open), float(self.estop_ok), float(self.zone_clear),
             float(relief), float(st.exciter_enabled), float(st.inputs.supply_isolation_open),
             float(st.pressure_switch_high())),
            _NEVER_IO,
        )  # fmt: skip
        bleed_closed, estop_ok, zone_clear, relief_open, exciter_on, isolation_open, switch = (
            b > 0.5 for b in io_vals
        )
        lim = self.node_timeout_ns
        adc_ok, valve_ok, io_ok = adc_age <= lim, valve_age <= lim, io_age <= lim
        adc_fresh = adc_age < self.data_timeout_ns
        return Measurements(
            t_ns=now_ns,
            height_v=v,
            pot_supply_v=st.params.pot_supply_v if adc_age != AGE_NEVER_NS else 0.0,
            spring_pressure_gauge_pa=p,
            supply_pressure_gauge_pa=s,
            valve_position=x,
            bleed_closed=bleed_closed,
            supply_isolation_open=isolation_open,
            estop_ok=estop_ok,
            zone_clear=zone_clear,
            relief_open=relief_open,
            pressure_switch_high=switch,
            exciter_on=exciter_on,
            height_age_ns=adc_age,
            pressure_age_ns=adc_age,
            valve_age_ns=valve_age,
            io_age_ns=io_age,
            height_valid=adc_fresh and pot_f > 0.5,
            pressure_valid=adc_fresh and p_f > 0.5,
            supply_pressure_valid=adc_fresh and s_f > 0.5,
            valve_faults=int(valve_faults),
            adc_node_ok=adc_ok,
            valve_node_ok=valve_ok,
            io_node_ok=io_ok,
            bus_ok=True,
            nodes_ok=adc_ok and valve_ok and io_ok,
            io_errors=0,
            foreign_frames=0,
            alive_anomalies=0,
            node_rx_errors=0,
        )

    def write(self, outputs: Outputs, now_ns: int) -> None:
        del now_ns
        x = outputs.valve_opening
        if not 0.0 <= x <= 1.0:  # as the CAN driver clamps it (NaN: 0)
            x = 1.0 if x > 1.0 else 0.0
        if self.stand.faults.on("valve_node_silent"):  # a dead positioner: de-energised
            self._valve_target = 0.0
        else:
            self._valve_target = x if outputs.valve_enable else 0.0
        self.stand.apply_outputs(outputs)


# DirectIo's readings of a node silent from the start (Measurements.never's fail-safe values).
_NEVER_ADC = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_NEVER_VALVE = (0.0, 0.0)
# bleed closed, E-stop ok, zone clear, relief open, exciter on, isolation open, switch high
_NEVER_IO = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
