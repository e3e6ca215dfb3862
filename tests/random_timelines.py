"""Seeded random timelines for the random-sequence safety tests.

Shared by ``tests/test_random_safety.py`` (CI, a few hundred seeds) and
``benchmarks/bench_random_safety.py`` (≥ 10,000). :func:`random_scenario` is a pure function
of ``(seed, io, profile)``: a :class:`random.Random` seeded with ``seed`` draws, on the
embedded default stand (``config/sim.yaml``),

* a vehicle weight over the configured range (8,000–100,000 lb; one run in ten exactly at an
  end), a start at height or on the stops, a duration of 15–40 s (profile ``full``, the
  benchmark's) or 6–14 s (``ci``);
* a timeline of 5–25 actions (``ci``: 4–14; counting the opening mode and arm and the
  follow-ups below) at random times (ms resolution) from a weighted menu (:data:`MENU`):
  arm, disarm, modes, steps and set-heights (mostly within ±0.3 in, sometimes absurd: ±5 in,
  ±1e9 m), weight rates (within ±670 lb/s, sometimes absurd: 1e5 N/s, −3.4e38 N/s, which
  must be refused), weight ramps inside the vehicle range (≤ 1,500 lb/s, informed or not),
  the exciter (≤ 3,000 lbf, 2–30 Hz or near the natural frequency, 1.6–2.1 Hz), exciter
  requests and releases, force pulses (≤ 5,000 lbf, ≤ 0.1 s; see :func:`_pulse`), the E-stop
  and the personnel zone both ways, the supply pressure (150–300 psig), every fault of
  :data:`sim_plant.faults.FAULTS` with a plausible value (``CAN_ONLY`` ones, rogue senders
  included, only with ``io: can``) and usually its clearing later, resets and, rarely, a loop
  stall (≤ 150 ms).

Three runs in ten draw no faults, inputs or stalls (a healthy stand operated at random: more
armed time for the contact and pressure invariants); each of the others draws at least one
fault, the first being ``faults[seed % len(faults)]``, so that consecutive seeds cover every
fault (the CI's few hundred short runs included). Most runs start with a mode and an arm at
t = 0 so that the armed invariants are exercised; a drawn E-stop press, zone breach or fault is
usually followed by its release or clearing at a later random time, a reset often by an arm.

What the generator does not draw, because no output of the controller could keep the invariants
then (the physics decides; docs/SAFETY.md "What is left to hardware"):

* weights outside the configured range (a vented spring under a vehicle heavier than the
  stand's maximum reaches the relief set-point by itself);
* both supply barriers failed at once: a control valve held open (``supply_valve_stuck_open``,
  ``rogue_valve_command``, ``valve_stuck`` where it froze) while the isolation valve is stuck
  open — the relief valves, not software, bound the pressure then (see :func:`_barrier_ok`);
* a force pulse whose impulse alone gives the vehicle more than the contact speed (see
  :func:`_pulse`).

Weight ramps up to 1,500 lb/s are drawn whatever the state: armed, the loop must hold them
(announced or not); a landing after a disarm under a ramp beyond the stand's rating (1,005
lb/s) has no loop to carry it, and its stop contacts are recorded but not judged
(:mod:`tests.invariants`, 2.; found with seed 21263).

:func:`to_yaml` writes a generated scenario as a scenario file (SI units, loadable with
``load_scenario``), for the regression scenarios under ``tests/scenarios/safety/regressions/``;
:func:`run_seed` runs one seed with the invariants of :mod:`tests.invariants` and returns a
picklable :class:`Outcome` (the benchmark's worker processes use it).
"""

from __future__ import annotations

import dataclasses
import functools
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.scenario import Action, Scenario
from airspring_rt.config import StandConfig
from sim_plant.faults import CAN_ONLY, FAULTS
from tests.invariants import CONTACT_SPEED_MAX_M_S

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "sim.yaml"
LB_N = 4.4482216152605  # one pound-force in newtons
IN_M = 0.0254
PSI_PA = 6894.757293168
IN2_M2 = IN_M * IN_M

#: action -> relative weight of drawing it
MENU: dict[str, float] = {
    "arm": 12,
    "disarm": 3,
    "mode": 6,
    "step": 6,
    "set_height": 5,
    "weight_rate": 4,
    "weight_ramp": 4,
    "exciter": 5,
    "exciter_request": 3,
    "exciter_release": 2,
    "force_pulse": 3,
    "input": 5,
    "supply": 3,
    "fault": 10,
    "reset": 7,
    "stall": 1,
}
MODES = ("type0", "type1", "sealed", "standby")
#: profile -> ((duration range, s), (range of the number of drawn actions)). ``full`` is the
#: benchmark's; ``ci`` (the CI's few hundred runs) is shorter with the same menu and a denser
#: timeline, so that every action and fault is still drawn over the CI seeds.
PROFILES: dict[str, tuple[tuple[float, float], tuple[int, int]]] = {
    "full": ((15.0, 40.0), (5, 25)),
    "ci": ((6.0, 14.0), (4, 14)),
}
#: faults that can hold the control valve open: with the isolation valve stuck open as well
#: both supply barriers have failed (a double fault the relief valves bound, not software)
_OPEN_VALVE = frozenset({"supply_valve_stuck_open", "rogue_valve_command", "valve_stuck"})


@functools.cache
def base_config() -> StandConfig:
    return load_config(CONFIG)


def _fault_value(rng: random.Random, name: str) -> float | None:
    """A plausible value for fault ``name`` in its SI unit (None: it takes none)."""
    if FAULTS[name] is None:
        return None
    sign = rng.choice((-1.0, 1.0))
    if name == "leak":
        return rng.uniform(0.2e-4, 5e-4) * IN2_M2  # in^2/s of K_N
    if name == "frame_corruption":
        return rng.choice((rng.uniform(0.001, 0.02), rng.uniform(0.02, 0.3)))
    if name == "height_sensor_drift":
        return sign * rng.uniform(0.005, 0.1) * IN_M
    if name == "height_sensor_jump":
        return sign * rng.choice((rng.uniform(0.002, 0.02), rng.uniform(0.02, 0.4))) * IN_M
    if name == "pressure_sensor_stuck":
        return rng.uniform(0.0, 200.0) * PSI_PA
    if name == "pressure_sensor_drift":
        return sign * rng.uniform(0.2, 3.0) * PSI_PA  # psi/s
    if name in ("supply_valve_stuck_open", "rogue_valve_command"):
        return round(rng.uniform(0.0, 1.0), 3)
    if name in ("rogue_adc", "rogue_adc_tracking"):
        return sign * rng.uniform(0.0, 0.45) * IN_M
    if name == "rogue_adc_replay":
        return rng.uniform(0.01, 2.0)
    raise AssertionError(f"no value rule for fault {name}")  # a new fault: give it one here


def _height_value(rng: random.Random) -> float:
    """A set-point or step in metres: mostly within ±0.3 in, sometimes absurd."""
    r = rng.random()
    if r < 0.85:
        return rng.uniform(-0.3, 0.3) * IN_M
    if r < 0.95:
        return rng.choice((-5.0, 5.0)) * IN_M
    return rng.choice((-1e9, 1e9))


def _rate_value(rng: random.Random) -> float:
    """An announced weight rate in N/s: mostly within ±670 lb/s, sometimes absurd."""
    r = rng.random()
    if r < 0.85:
        return rng.uniform(-670.0, 670.0) * LB_N
    return rng.choice((1e5, -1e5, -3.4e38, 3.4e38))


def _pulse(rng: random.Random, weight_n: float) -> tuple[float, float]:
    """(force N, duration s) of a pulse up to 5,000 lbf for up to 0.1 s, its impulse J limited
    so that the velocity change it gives the vehicle (the lightest the timeline may reach:
    ``weight_n``), Δv = J g / W, stays below 90 % of the contact-speed invariant. A vehicle
    resting on a stop (landed, or armed in ``sealed`` before lift-off) that a blow lifts comes
    back at nearly Δv whatever any output does: a larger blow is not a fair demand (found with
    seed 13 through CAN: 4,500 lbf for 80 ms on 71,000 lb resting on its lower stop, armed in
    ``sealed``, came back at 38 mm/s). Unbounded, 5,000 lbf·0.1 s on 8,000 lb is 0.6 m/s."""
    force = rng.uniform(-5000.0, 5000.0) * LB_N
    duration = rng.uniform(0.002, 0.1)
    j_max = 0.9 * CONTACT_SPEED_MAX_M_S * weight_n / 9.80665
    if abs(force) * duration > j_max:
        duration = j_max / abs(force)
    return force, max(0.0001, round(duration, 4))


def _barrier_ok(held: list[tuple[str, int, int]], name: str, on_ns: int, off_ns: int) -> bool:
    """False if fault ``name`` active over [on_ns, off_ns) would fail one supply barrier while
    the other is failed (``held``: the faults drawn so far and their intervals): a control
    valve held open and a stuck-open isolation valve together, with 1 s either side."""
    if name == "isolation_stuck_open":
        other: frozenset[str] = _OPEN_VALVE
    elif name in _OPEN_VALVE:
        other = frozenset({"isolation_stuck_open"})
    else:
        return True
    margin = 1_000_000_000
    return all(
        not (n in other and on_ns < off + margin and on < off_ns + margin) for n, on, off in held
    )


def random_scenario(seed: int, io: str, profile: str = "full") -> Scenario:
    """The random scenario of ``seed`` through ``io`` ("direct" or "can"), with the durations
    and action counts of ``profile`` (:data:`PROFILES`)."""
    if io not in ("direct", "can"):
        raise ValueError(f"io is direct or can, not {io!r}")
    if profile not in PROFILES:
        raise ValueError(f"profile is one of {', '.join(PROFILES)}, not {profile!r}")
    (d_lo, d_hi), (n_lo, n_hi) = PROFILES[profile]
    rng = random.Random(seed)
    cfg = base_config()
    w_min, w_max = cfg.vehicle.weight_min_n, cfg.vehicle.weight_max_n
    r = rng.random()
    weight = w_min if r < 0.05 else w_max if r < 0.1 else rng.uniform(w_min, w_max)
    start = "on_stops" if rng.random() < 0.3 else "at_height"
    duration = round(rng.uniform(d_lo, d_hi), 3)
    dur_ns = round(duration * 1e9)
    faults = [f for f in FAULTS if io == "can" or f not in CAN_ONLY]
    # three runs in ten operate a healthy stand (no faults, inputs, stalls): more armed time
    quiet = rng.random() < 0.3
    menu = {k: v for k, v in MENU.items() if not quiet or k not in ("fault", "input", "stall")}
    names, weights = zip(*menu.items(), strict=True)
    timeline: list[Action] = []
    lightest = weight  # the lightest the vehicle gets, for the pulse's bound
    held: list[tuple[str, int, int]] = []  # faults drawn: name, on, off (ns)

    def t_rand(after_ns: int = 0) -> int:
        lo = after_ns * 1e-9
        return round(round(rng.uniform(lo, duration), 3) * 1e9)

    def add(t_ns: int, do: str, **args: Any) -> None:
        timeline.append(Action(min(t_ns, dur_ns), do, args, None))

    if rng.random() < 0.85:
        add(0, "mode", value=rng.choice(("type1", "type1", "type0")))
        add(0 if rng.random() < 0.7 else rng.randint(1, 3000) * 1_000_000, "arm")
    n = rng.randint(n_lo, n_hi)
    anchor = None if quiet else faults[seed % len(faults)]  # every fault over consecutive seeds
    while len(timeline) < n:
        do = "fault" if anchor is not None else rng.choices(names, weights)[0]
        t = t_rand()
        if do in ("arm", "disarm", "reset", "exciter_request", "exciter_release"):
            add(t, do)
            if do == "reset" and rng.random() < 0.5:
                add(t + rng.randint(1, 2000) * 1_000_000, "arm")
        elif do == "mode":
            add(t, do, value=rng.choice(MODES))
        elif do in ("step", "set_height"):
            add(t, do, value=_height_value(rng))
        elif do == "weight_rate":
            add(t, do, value=_rate_value(rng))
        elif do == "weight_ramp":
            to = rng.uniform(w_min, w_max)
            lightest = min(lightest, to)
            add(t, do, rate=rng.uniform(50.0, 1500.0) * LB_N, to=to, inform=rng.random() < 0.6)
        elif do == "exciter":
            force = 0.0 if rng.random() < 0.15 else rng.uniform(50.0, 3000.0) * LB_N
            f = rng.uniform(1.6, 2.1) if rng.random() < 0.3 else rng.uniform(2.0, 30.0)
            args: dict[str, Any] = {"force": force, "frequency": round(f, 3)}
            if rng.random() < 0.2:
                args["request"] = False
            add(t, do, **args)
        elif do == "force_pulse":
            force, length = _pulse(rng, lightest)
            add(t, do, force=force, duration=length)
        elif do == "input":
            name = rng.choice(("estop", "personnel_zone"))
            on, off = ("pressed", "released") if name == "estop" else ("breached", "clear")
            add(t, do, name=name, value=on)
            if rng.random() < 0.85:
                add(t_rand(t), do, name=name, value=off)
        elif do == "supply":
            add(t, do, pressure=rng.uniform(150.0, 300.0) * PSI_PA)
        elif do == "fault":
            name = anchor if anchor is not None else rng.choice(faults)
            anchor = None
            value = _fault_value(rng, name)
            t_clear = t_rand(t) if rng.random() < 0.8 else None
            off = dur_ns + 1 if t_clear is None else t_clear
            if not _barrier_ok(held, name, t, off):
                continue
            held.append((name, t, off))
            if value is None:
                add(t, do, name=name)
            else:
                add(t, do, name=name, value=value)
            if t_clear is not None:
                add(t_clear, "clear_fault", name=name)
        elif do == "stall":
            add(t, do, duration=rng.randint(10, 150) * 1e-3)
    timeline.sort(key=lambda a: a.t_ns)  # stable: same-time actions keep their order
    return Scenario(
        file=f"random:{seed}:{io}",
        cfg=cfg,
        io=io,
        weight_n=weight,
        start=start,
        duration_s=duration,
        timeline=tuple(timeline),
        description=f"random timeline, seed {seed}, io {io}",
    )


@dataclass(frozen=True)
class Outcome:
    """One seed's run: what the benchmark and the test report (picklable)."""

    seed: int
    io: str
    profile: str
    violations: tuple[tuple[float, str], ...]
    sim_s: float
    wall_s: float
    cpu_s: float
    trips: tuple[str, ...]
    final_state: str
    max_pressure_psig: float
    armed_s: float  # simulated time armed (the contact invariant's exposure)
    contacts: int  # stop contacts (touch-downs) in any state
    fast_contacts: int  # stop contacts above 20 mm/s in any state (armed ones are violations)
    beyond_rating: int  # landing contacts above 20 mm/s under a fill beyond the rating (not judged)
    actions: int
    refused: int  # commands the controller refused

    @property
    def key(self) -> str:
        return f"seed={self.seed} io={self.io}"


def run_scenario_checked(scn: Scenario) -> tuple[Any, Any]:
    """``scn`` in lockstep with the invariants: (RunResult, Invariants)."""
    from airspring_rt.app.lockstep import run_scenario
    from tests.invariants import Invariants

    inv = Invariants()
    return run_scenario(scn, observers=(inv,)), inv


def run_seed(seed: int, io: str, profile: str = "full") -> Outcome:
    """Run :func:`random_scenario` of ``(seed, io, profile)`` in lockstep with the invariants."""
    scn = random_scenario(seed, io, profile)
    t0, c0 = time.perf_counter(), time.process_time()
    r, inv = run_scenario_checked(scn)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    trips = tuple(dict.fromkeys(e["name"] for e in r.events if e["kind"] == "trip"))
    armed = r.columns["armed"]
    return Outcome(
        seed=seed,
        io=io,
        profile=profile,
        violations=tuple(inv.violations),
        sim_s=scn.duration_s,
        wall_s=wall,
        cpu_s=cpu,
        trips=trips,
        final_state=str(r.final["state"]),
        max_pressure_psig=inv.max_pressure_pa / PSI_PA,
        armed_s=float(armed.sum()) * scn.cfg.control.period_ns * 1e-9,
        contacts=len(inv.contacts),
        fast_contacts=sum(1 for _, v, _ in inv.contacts if v > inv.contact_speed_max_m_s),
        beyond_rating=sum(
            1 for _, v, _ in inv.beyond_rating_contacts if v > inv.contact_speed_max_m_s
        ),
        actions=len(scn.timeline),
        refused=sum(1 for c in r.commands if not c["accepted"]),
    )


def run_seed_args(args: tuple[int, str, str]) -> Outcome:
    """:func:`run_seed` for ``Pool.imap_unordered``."""
    return run_seed(*args)


def _first_violation(scn: Scenario) -> tuple[float, str] | None:
    _, inv = run_scenario_checked(scn)
    return inv.violations[0] if inv.violations else None


def _kind(what: str) -> str:
    """A violation's kind, its text without the figures (to keep the same failure while
    reducing)."""
    return "".join(ch for ch in what if not (ch.isdigit() or ch in ".+-")).split("(")[0].strip()


def reduce(scn: Scenario, max_runs: int = 60) -> tuple[Scenario, tuple[float, str]] | None:
    """A smaller scenario with a violation of the same kind as ``scn``'s first: cut at 1 s
    after that violation, then drop actions one at a time (latest first) while the violation
    stays, at most ``max_runs`` lockstep runs. None if ``scn`` keeps the invariants."""
    first = _first_violation(scn)
    if first is None:
        return None
    want = _kind(first[1])
    cut_s = min(scn.duration_s, round(first[0] + 1.0, 3))
    cut_ns = round(cut_s * 1e9)
    best = dataclasses.replace(
        scn,
        duration_s=cut_s,
        timeline=tuple(a for a in scn.timeline if a.t_ns <= cut_ns),
        file=scn.file + ":reduced",
    )
    found = _first_violation(best)
    runs = 2
    if found is None or _kind(found[1]) != want:
        return scn, first  # the cut changed the run (a later action mattered): keep it whole
    i = len(best.timeline) - 1
    while i >= 0 and runs < max_runs:
        trial = dataclasses.replace(best, timeline=best.timeline[:i] + best.timeline[i + 1 :])
        got = _first_violation(trial)
        runs += 1
        if got is not None and _kind(got[1]) == want:
            best, found = trial, got
        i -= 1
    return best, found


def describe(scn: Scenario) -> str:
    """One line: weight, start, and the timeline in display units."""
    parts = [f"{scn.weight_n / LB_N:.0f} lb {scn.start}, {scn.duration_s:g} s:"]
    for a in scn.timeline:
        args = []
        for key, value in a.args.items():
            if isinstance(value, float) and a.do in ("step", "set_height"):
                args.append(f"{value / IN_M:+.3g} in")
            elif isinstance(value, float) and (a.do, key) in (
                ("weight_rate", "value"), ("weight_ramp", "rate"),
            ):  # fmt: skip
                args.append(f"{value / LB_N:.4g} lb/s")
            elif isinstance(value, float) and (a.do, key) == ("weight_ramp", "to"):
                args.append(f"{value / LB_N:.0f} lb")
            elif isinstance(value, float) and key == "force":
                args.append(f"{value / LB_N:.0f} lbf")
            elif isinstance(value, float) and a.do == "supply":
                args.append(f"{value / PSI_PA:.0f} psig")
            elif isinstance(value, float):
                args.append(f"{value:.4g}")
            else:
                args.append(str(value))
        parts.append(f"{a.t_ns * 1e-9:.3f} {a.do}" + (f" {' '.join(args)}" if args else ""))
    return " ".join(parts[:1]) + " " + "; ".join(parts[1:])


def _q(value: float, unit: str) -> str:
    return f"{value!r} {unit}" if unit else repr(value)


def to_yaml(scn: Scenario, description: str, config: str = "../../../../config/sim.yaml") -> str:
    """``scn`` as a scenario file (SI units; ``config`` relative to the file's folder; the
    default suits ``tests/scenarios/safety/regressions/``), ``expect: {}``."""
    units = {
        "step": {"value": "m"},
        "set_height": {"value": "m"},
        "weight_rate": {"value": "N/s"},
        "weight_ramp": {"rate": "N/s", "to": "N"},
        "exciter": {"force": "N", "frequency": "Hz"},
        "force_pulse": {"force": "N", "duration": "s"},
        "supply": {"pressure": "Pa"},
        "stall": {"duration": "s"},
    }
    lines = [
        f"description: {_yaml_str(description)}",
        f"config: {config}",
        f"io: {scn.io}",
        f'plant: {{weight: "{scn.weight_n!r} N", start: {scn.start}}}',
        f'duration: "{scn.duration_s!r} s"',
        "timeline:",
    ]
    for a in scn.timeline:
        parts = [f'at: "{a.t_ns * 1e-9:.3f} s"', f"do: {a.do}"]
        for key, value in a.args.items():
            if isinstance(value, bool):
                parts.append(f"{key}: {'true' if value else 'false'}")
            elif isinstance(value, str):
                parts.append(f"{key}: {value}")
            elif a.do == "fault" and key == "value":
                unit = FAULTS[a.args["name"]] or ""
                parts.append(f'{key}: "{_q(value, unit)}"' if unit else f"{key}: {value!r}")
            else:
                parts.append(f'{key}: "{_q(value, units[a.do][key])}"')
        lines.append("  - {" + ", ".join(parts) + "}")
    lines.append("expect: {}")
    return "\n".join(lines) + "\n"


def _yaml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
