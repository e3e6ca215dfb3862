"""The C fast path of the plant (sim_plant/_fastplant.c) against the pure-Python code it
transcribes (``sim_plant.model._step_chunks_py`` and ``_adc_boxcar_py``), bit for bit.

The C functions are called directly here, so that a test cannot pass on the Python fallback by
accident: every regime the C code is meant to run must return a state (not ``None``), and
that state, the chunk-end heights and pressures and the ADC means must have the same bits as
the Python code's (``float.hex``: sign of zero and NaN included). Where the C code hands the
call back to Python (heat transfer, the exceptions Python raises, non-float fields) the
wrapper must give Python's result or exception.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airspring_rt.config import StandConfig
from sim_plant import model as pm
from sim_plant.model import (
    PlantInputs,
    PlantParams,
    PlantState,
    initial_state,
    plant_params_from_config,
)
from sim_plant.stand import SimulatedStand
from tests.conftest import IN_M, LB_N, PSI_PA, ROOT

fast = getattr(pm, "_fastplant", None) if pm.FAST_PATH else None
needs_c = pytest.mark.skipif(
    fast is None,
    reason="sim_plant._fastplant is not built (no C compiler at install time) or "
    "AIRSPRING_PURE_PLANT is set: the plant runs its pure-Python code, nothing to compare",
)


@pytest.fixture(scope="module")
def params(sim_cfg: StandConfig) -> PlantParams:
    return plant_params_from_config(sim_cfg)


def _hex(x: object) -> str:
    return float(x).hex() if isinstance(x, float) else repr(x)  # type: ignore[arg-type]


def _bits(s: PlantState) -> tuple[str, ...]:
    return tuple(_hex(getattr(s, f)) for f in PlantState.__dataclass_fields__)


def _types(s: PlantState) -> tuple[type, ...]:
    return tuple(type(getattr(s, f)) for f in PlantState.__dataclass_fields__)


# ---------------------------------------------------------------------------------------------
# Regimes

_REGIME = st.fixed_dictionaries(
    {
        "weight_lb": st.sampled_from([300.0, 2_000.0, 8_000.0, 8_700.0, 41_500.0, 100_000.0]),
        "start": st.sampled_from(["at_height", "on_stops"]),
        # free floating, on either stop, in and beyond the damping ramp, just off an edge
        "dh_in": st.one_of(
            st.just(None),
            st.sampled_from([0.0, 0.499, 0.5, 0.5001, 0.5039, 0.504, 0.51, 0.6]),
            st.floats(-0.62, 0.62),
        ),
        "dh_sign": st.sampled_from([1.0, -1.0]),
        "velocity": st.one_of(
            st.sampled_from([0.0, 0.01, -0.01, -0.3, 0.5, 2.0]), st.floats(-1.0, 1.0)
        ),
        # pressure offset from the state's: relief open (high), vented, below atmospheric
        "dp_psi": st.sampled_from([0.0, 0.0, 3.0, 40.0, 90.0, -1.0]),
        "vented": st.sampled_from([None, 1.0, 1.0004, 0.9996, 0.8, 1.5, 2.2]),
        "stem": st.one_of(st.none(), st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0])),
        "command": st.one_of(
            st.sampled_from([0.0, 1.0, 0.05, 0.3, math.nan, -0.2, 1.3]), st.floats(0.0, 1.0)
        ),
        "bleed_open": st.booleans(),
        "isolation_open": st.booleans(),
        "force_lbf": st.sampled_from([0.0, 5_000.0, -20_000.0]),
        "forces": st.sampled_from(["none", "same", "per_chunk", "zeros"]),
        "rate_lb_s": st.sampled_from([0.0, -670.0, 670.0, -1e5, 1e5]),
        "target_frac": st.sampled_from([None, 0.5, 1.0, 1.5, 0.999]),
        "leak": st.sampled_from([0.0, 1.0, -1.0, 0.3]),
        "relief": st.booleans(),
        "stuck": st.booleans(),
        "supply_frac": st.sampled_from([1.0, 0.0, 0.15, -2.0]),
        "chunk_ms": st.sampled_from([1.0, 0.8, 0.37, 4.0, 35.0]),
        "n_chunks": st.integers(1, 6),
        "valve": st.sampled_from(
            ["ideal", "eq%", "deadband", "stiction", "hysteresis", "no_lag", "slow"]
        ),
        "max_step_ms": st.sampled_from([1.0, 0.25, 4.0]),
        "stops": st.sampled_from(["config", "stiff", "soft", "no_ramp"]),
        "floor_frac": st.sampled_from([None, 0.9, 1.0]),
    }
)


def _regime(
    params: PlantParams, r: dict[str, object]
) -> tuple[PlantParams, PlantState, PlantInputs, float, int, list[float] | None]:
    kw: dict[str, object] = {"max_step_s": float(r["max_step_ms"]) * 1e-3}  # type: ignore[arg-type]
    valve = r["valve"]
    if valve == "eq%":
        kw["valve_characteristic"] = "equal_percentage"
    elif valve == "deadband":
        kw.update(valve_deadband=0.02, valve_hysteresis=0.01)
    elif valve == "hysteresis":
        kw.update(valve_hysteresis=0.03)
    elif valve == "stiction":
        kw.update(valve_stiction=0.02, valve_slip_jump=0.01)
    elif valve == "no_lag":
        kw["valve_actuator_time_constant_s"] = 0.0
    elif valve == "slow":
        kw.update(valve_actuator_time_constant_s=0.5, valve_actuator_rate_limit_per_s=0.05)
    stops = r["stops"]
    if stops == "stiff":
        kw["stop_stiffness_n_m"] = 100.0 * params.stop_stiffness_n_m
    elif stops == "soft":
        kw["stop_stiffness_n_m"] = 0.01 * params.stop_stiffness_n_m
    elif stops == "no_ramp":
        kw["stop_damping_ramp_m"] = 0.0
    w = float(r["weight_lb"]) * LB_N  # type: ignore[arg-type]
    if r["floor_frac"] is not None:
        kw["weight_floor_n"] = float(r["floor_frac"]) * w  # type: ignore[arg-type]
    p = replace(params, **kw)  # type: ignore[arg-type]
    s = initial_state(p, w, r["start"])  # type: ignore[arg-type]
    s = replace(s, velocity_m_s=float(r["velocity"]))  # type: ignore[arg-type]
    if r["dh_in"] is not None:
        h = p.design_height_m + float(r["dh_sign"]) * float(r["dh_in"]) * IN_M  # type: ignore[arg-type]
        s = replace(
            s,
            height_m=h,
            air_mass_kg=s.air_mass_kg * pm.volume_m3(h, p) / pm.volume_m3(s.height_m, p),
        )
    if r["vented"] is not None:
        s = replace(s, pressure_abs_pa=float(r["vented"]) * p.atmospheric_pressure_abs_pa)  # type: ignore[arg-type]
    else:
        s = replace(s, pressure_abs_pa=s.pressure_abs_pa + float(r["dp_psi"]) * PSI_PA)  # type: ignore[arg-type]
    if r["stem"] is not None:
        s = replace(s, valve_position=r["stem"], valve_actuator_position=r["stem"])
    tf = r["target_frac"]
    fe = float(r["force_lbf"]) * LB_N  # type: ignore[arg-type]
    inputs = PlantInputs(
        valve_command=float(r["command"]),  # type: ignore[arg-type]
        supply_pressure_gauge_pa=float(r["supply_frac"]) * p.supply_pressure_rated_gauge_pa,  # type: ignore[arg-type]
        bleed_open=bool(r["bleed_open"]),
        excitation_force_n=fe,
        weight_rate_n_s=float(r["rate_lb_s"]) * LB_N,  # type: ignore[arg-type]
        weight_target_n=None if tf is None else float(tf) * w,  # type: ignore[arg-type]
        leak_coefficient_m2_s=float(r["leak"]) * p.bleed_coefficient_m2_s,  # type: ignore[arg-type]
        relief_enabled=bool(r["relief"]),
        valve_stuck=bool(r["stuck"]),
        supply_isolation_open=bool(r["isolation_open"]),
    )
    n = int(r["n_chunks"])  # type: ignore[call-overload]
    mode = r["forces"]
    forces: list[float] | None = None
    if mode == "same":
        forces = [fe] * n
    elif mode == "zeros":
        forces = [0.0] * n
    elif mode == "per_chunk":
        forces = [fe * math.sin(1.0 + i) + 3_000.0 * LB_N * (i % 2) for i in range(n)]
    return p, s, inputs, float(r["chunk_ms"]) * 1e-3, n, forces  # type: ignore[arg-type]


def _both(
    p: PlantParams,
    s: PlantState,
    inputs: PlantInputs,
    chunk_s: float,
    n: int,
    forces: list[float] | None,
) -> tuple[object, object]:
    """(C, Python) results: (state bits, field types, heights, pressures) each, or the type of
    the exception raised (a negative base to ** is complex in Python 3: TypeError further on);
    C's None (fall back) is returned as None."""
    assert fast is not None
    out: list[object] = []
    for fn in (fast.step_chunks, pm._step_chunks_py):
        hs: list[float] = []
        ps: list[float] = []
        try:
            res = fn(s, inputs, chunk_s, n, p, forces, hs, ps)
        except (ArithmeticError, ValueError, TypeError) as e:
            out.append(type(e))
            continue
        if res is None:
            assert hs == [] and ps == []  # a fallback leaves the lists alone
            out.append(None)
        else:
            out.append((_bits(res), _types(res), [x.hex() for x in hs], [x.hex() for x in ps]))
    return out[0], out[1]


@needs_c
@settings(max_examples=400, deadline=None)
@given(r=_REGIME)
def test_c_step_chunks_is_bit_identical_to_python(
    params: PlantParams, r: dict[str, object]
) -> None:
    """C against Python over states and inputs: free flight, both stops and their damping ramp
    (touch-down, lift-off, end of the ramp: the contact-edge splits), relief open, bleed and
    leaks choked, subsonic, laminar and reversed, supply lost or isolated, the weight ramp with
    targets and floors both ways, per-chunk exciter forces, a stuck valve, NaN commands, the
    non-ideal positioner (deadband, backlash, stiction, no lag), equal-percentage valves,
    shortened sub-steps; 40 consecutive calls each, so the state moves through them."""
    p, s, inputs, chunk_s, n, forces = _regime(params, r)
    for _ in range(40):
        c, py = _both(p, s, inputs, chunk_s, n, forces)
        if isinstance(py, type):
            assert c is None, (c, py)  # C declined; the wrapper runs Python, which raises
            with pytest.raises(py):  # type: ignore[call-overload]
                pm.step_chunks(s, inputs, chunk_s, n, p, forces, [], [])
            return
        if c is None:
            # only where Python itself would raise or compute outside the C path's domain
            reasons = {k: v for k, v in fast.stats()["step_chunks"].items() if v}  # type: ignore[union-attr]
            pytest.fail(f"C fell back on a common regime: {reasons}")
        assert c == py
        s = pm._step_chunks_py(s, inputs, chunk_s, n, p, forces)


@needs_c
def test_c_runs_the_common_regimes_without_falling_back(sim_cfg: StandConfig) -> None:
    """The plant of the lockstep runs: a drain with the exciter, a pulse into the stops, a
    vent onto the stops, faults (leak, supply lost, isolation shut, stuck valve, NaN command):
    every step_chunks and adc_boxcar call stays in C, and some sub-steps are split at contact
    edges (in C)."""
    assert fast is not None
    fast.reset_stats()
    st_ = SimulatedStand(sim_cfg, 41_500 * LB_N, seed=4)
    x0 = st_.state.valve_position
    for k in range(3_000):
        st_.set_valve(x0 * (1.0 + 0.2 * math.sin(0.01 * k)) if k < 2_000 else 0.0, True)
        if k == 10:
            st_.set_exciter(800 * LB_N, 4.0)
        if k == 100:
            st_.add_pulse(15_000 * LB_N, 0.1)
        if k == 300:
            st_.set_weight_ramp(-670 * LB_N, 30_000 * LB_N)
        if k == 900:
            st_.faults.set("leak", st_.params.bleed_coefficient_m2_s)
        if k == 1_200:
            st_.set_io(True, True, supply_isolation_open=False)
        if k == 1_500:
            st_.set_valve(math.nan, True)
        if k == 2_500:
            st_.set_weight_ramp(670 * LB_N, 45_000 * LB_N)
        st_.advance(0.004)
    stats = fast.stats()
    step_s, adc_s = stats["step_chunks"], stats["adc_boxcar"]
    assert step_s["calls"] == adc_s["calls"] == 3_000
    assert {k: v for k, v in step_s.items() if k not in ("calls", "splits") and v} == {}
    assert {k: v for k, v in adc_s.items() if k != "calls" and v} == {}
    assert step_s["splits"] > 0


@needs_c
def test_the_comparison_can_fail(params: PlantParams) -> None:
    """A one-ulp change of the height or of the velocity, or a 1 N change of the exciter force,
    changes C's bits (and Python's the same way): the equality above is not vacuous."""
    assert fast is not None
    s = replace(initial_state(params, 41_500 * LB_N), velocity_m_s=0.2)
    inputs = pm.default_inputs(params, 0.4)
    base = _both(params, s, inputs, 0.001, 4, None)
    assert base[0] is not None and base[0] == base[1]
    for other_s, other_in in (
        (replace(s, height_m=math.nextafter(s.height_m, 1.0)), inputs),
        (replace(s, velocity_m_s=math.nextafter(0.2, 1.0)), inputs),
        (s, replace(inputs, excitation_force_n=1.0)),
    ):
        other = _both(params, other_s, other_in, 0.001, 4, None)
        assert other[0] == other[1]
        assert other[0] != base[0]


@needs_c
def test_c_falls_back_where_python_raises_or_must_run(params: PlantParams) -> None:
    """None (Python runs the whole call, with the same result or exception) for heat transfer,
    an int weight (Python would keep it an int), an odd forces length, chunk_s <= 0, a negative
    air mass (** of a negative base); the wrapper gives Python's result or exception."""
    assert fast is not None
    s = initial_state(params, 41_500 * LB_N)
    inputs = pm.default_inputs(params, 0.3)
    heat = replace(params, heat_transfer_time_constant_s=20.0)
    assert fast.step_chunks(s, inputs, 0.001, 4, heat, None, None, None) is None
    assert _bits(pm.step_chunks(s, inputs, 0.001, 4, heat)) == _bits(
        pm._step_chunks_py(s, inputs, 0.001, 4, heat)
    )
    s_int = replace(s, weight_n=185_000)
    assert fast.step_chunks(s_int, inputs, 0.001, 4, params, None, None, None) is None
    got = pm.step_chunks(s_int, inputs, 0.001, 4, params)
    assert type(got.weight_n) is int and _bits(got) == _bits(
        pm._step_chunks_py(s_int, inputs, 0.001, 4, params)
    )
    assert fast.step_chunks(s, inputs, 0.001, 2, params, [0.0], None, None) is None
    with pytest.raises(ValueError, match="forces"):
        pm.step_chunks(s, inputs, 0.001, 2, params, [0.0])
    assert fast.step_chunks(s, inputs, 0.0, 2, params, None, None, None) is None
    assert fast.step_chunks(s, inputs, -1e-3, 2, params, None, None, None) is None
    with pytest.raises(ValueError):
        pm.step_chunks(s, inputs, -1e-3, 1, params)
    # (-x) ** γ is complex in Python 3, and comparing it raises TypeError
    neg = replace(s, air_mass_kg=-s.air_mass_kg)
    assert fast.step_chunks(neg, inputs, 0.001, 1, params, None, None, None) is None
    with pytest.raises(TypeError):
        pm._step_chunks_py(neg, inputs, 0.001, 1, params)
    with pytest.raises(TypeError):
        pm.step_chunks(neg, inputs, 0.001, 1, params)


# ---------------------------------------------------------------------------------------------
# ADC boxcar


def _adc_both(
    p: PlantParams,
    heights: list[float],
    pressures: list[float],
    sup: float,
    normals: list[float] | None,
    start: int,
) -> tuple[object, object]:
    assert fast is not None
    out: list[object] = []
    for fn in (fast.adc_boxcar, pm._adc_boxcar_py):
        try:
            res = fn(p, heights, pressures, sup, normals, start)
        except (ArithmeticError, ValueError, IndexError) as e:
            out.append(type(e))
            continue
        out.append(None if res is None else tuple(x.hex() for x in res))
    return out[0], out[1]


@needs_c
@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(1, 20),
    data=st.data(),
    noisy=st.booleans(),
    start=st.integers(0, 5),
    sup_frac=st.sampled_from([1.0, 0.0, -0.1, 1.7, 0.5]),
)
def test_c_adc_boxcar_is_bit_identical_to_python(
    params: PlantParams, n: int, data: st.DataObject, noisy: bool, start: int, sup_frac: float
) -> None:
    """Heights and pressures around the design point, at exact half codes (round half to even),
    saturating at both ends of the ADCs; with and without normals and an offset into them."""
    H = params.design_height_m
    lsb_h = params.pot_adc_full_scale_v / (1 << params.pot_adc_bits) / params.pot_gain_v_per_m
    lsb_p = params.spring_sensor_range_gauge_pa / (1 << params.spring_sensor_adc_bits)
    e0 = params.pot_voltage_at_design_height_v
    half_code_h = [
        H + ((k + 0.5) * lsb_h * params.pot_gain_v_per_m - e0) / params.pot_gain_v_per_m
        for k in range(30_000, 30_004)
    ]
    patm = params.atmospheric_pressure_abs_pa
    h_el = st.one_of(
        st.floats(H - 0.05, H + 0.05), st.sampled_from([H, H - 10.0, H + 10.0, *half_code_h])
    )
    p_el = st.one_of(
        st.floats(patm - 1e5, patm + 2e6),
        st.sampled_from([patm, patm + 0.5 * lsb_p, patm + 1.5 * lsb_p, patm - 0.4 * lsb_p, 1e12]),
    )
    heights = data.draw(st.lists(h_el, min_size=n, max_size=n))
    pressures = data.draw(st.lists(p_el, min_size=n, max_size=n))
    normals = (
        data.draw(st.lists(st.floats(-4.0, 4.0), min_size=3 * n + start, max_size=3 * n + start))
        if noisy
        else None
    )
    sup = sup_frac * params.supply_sensor_range_gauge_pa
    c, py = _adc_both(params, heights, pressures, sup, normals, start if noisy else 0)
    assert c is not None
    assert c == py


@needs_c
def test_c_adc_boxcar_falls_back_where_python_raises(params: PlantParams) -> None:
    """NaN or infinite readings (round() raises), no samples, too few normals: None, and the
    wrapper raises Python's exception."""
    assert fast is not None
    H = params.design_height_m
    patm = params.atmospheric_pressure_abs_pa
    for hs, ps, normals in (
        ([H], [math.nan], None),
        ([H], [math.inf], None),
        ([], [], None),
        ([H, H], [patm, patm], [0.0] * 5),
    ):
        assert fast.adc_boxcar(params, hs, ps, 0.0, normals, 0) is None
        with pytest.raises((ValueError, OverflowError, ZeroDivisionError, IndexError)):
            pm._adc_boxcar_py(params, hs, ps, 0.0, normals, 0)
        with pytest.raises((ValueError, OverflowError, ZeroDivisionError, IndexError)):
            pm.adc_boxcar(params, hs, ps, 0.0, normals, 0)
    # a NaN height is clipped to... NaN by the ternaries, and round(nan) raises
    assert fast.adc_boxcar(params, [math.nan], [patm], 0.0, None, 0) is None


# ---------------------------------------------------------------------------------------------
# The switch


def _fast_path_in_subprocess(env_value: str | None) -> str:
    env = dict(os.environ)
    env.pop(pm.PURE_PLANT_ENV, None)
    if env_value is not None:
        env[pm.PURE_PLANT_ENV] = env_value
    code = (
        "import sim_plant.model as m, sys; "
        "print(m.FAST_PATH, m._c_step_chunks is None, m._c_adc_boxcar is None, "
        "'sim_plant._fastplant' in sys.modules)"
    )
    return subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()


def test_env_variable_forces_the_python_path() -> None:
    """AIRSPRING_PURE_PLANT=1 at import: FAST_PATH False, the C module not even imported, so
    step_chunks and adc_boxcar run the Python code; "0" or unset: the C path if it is built."""
    assert _fast_path_in_subprocess("1") == "False True True False"
    built = fast is not None or pm.PURE_PLANT_ENV in os.environ
    default = _fast_path_in_subprocess(None)
    assert default == _fast_path_in_subprocess("0")
    if built and os.environ.get(pm.PURE_PLANT_ENV, "") in ("", "0"):
        assert default == "True False False True"


def test_pure_python_stand_gives_the_same_bits(sim_cfg: StandConfig) -> None:
    """A stand on the Python path (the wrappers' C hooks off) and one on the default path: the
    same states and ADC means over a drain with the exciter (the closed-loop check,
    benchmarks/bench_lockstep.py --check, does this for whole scenarios)."""
    a = SimulatedStand(sim_cfg, 41_500 * LB_N, seed=9)
    b = SimulatedStand(sim_cfg, 41_500 * LB_N, seed=9)
    saved = pm._c_step_chunks, pm._c_adc_boxcar
    for s in (a, b):
        s.set_exciter(1_500 * LB_N, 6.0)
        s.set_weight_ramp(-670 * LB_N, 20_000 * LB_N)
    try:
        for k in range(800):
            for s in (a, b):
                s.set_valve(0.3 + 0.2 * math.sin(0.02 * k), True)
            a.advance(0.004)
            pm._c_step_chunks = pm._c_adc_boxcar = None
            try:
                b.advance(0.004)
            finally:
                pm._c_step_chunks, pm._c_adc_boxcar = saved
            assert _bits(a.state) == _bits(b.state)
            assert tuple(x.hex() for x in a._avg) == tuple(x.hex() for x in b._avg)
    finally:
        pm._c_step_chunks, pm._c_adc_boxcar = saved
    assert np.isfinite(a.state.height_m)


@needs_c
def test_a_stale_build_is_not_used() -> None:
    """The extension carries the sha256 of the _fastplant.c it was compiled from; a different
    source next to model.py (edited, not rebuilt) would make the import use Python."""
    assert fast is not None
    assert len(fast.SOURCE_SHA256) == 64
    assert not pm._stale_build(fast.SOURCE_SHA256)
    assert pm._stale_build("0" * 64)
