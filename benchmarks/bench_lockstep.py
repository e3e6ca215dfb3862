"""Benchmark: lockstep speed of a 110 s drain, where its time goes, and the whole
``airspringctl scenario run`` command; with ``--check``, that the results are the same bits as
another checkout's (an optimisation must not change behaviour).

Prints (not a test; the machine is shared, so every figure is the best of ``--repeat`` runs):

* **× real time** of the drain scenario in lockstep without recording, through ``io: direct``
  and ``io: can`` (issue 10 E asks ≥ 50× and ≥ 30×), with µs per cycle;
* **per-stage breakdown** in µs per cycle, from a separate run with every stage wrapped in a
  timer (the wrappers add ≈ 0.1–0.2 µs per stage and call; the shares, not the sum, are the
  point): plant (``SimulatedStand.advance``), the simulated CAN nodes and bus
  (``SimCanRig.before_cycle``/``after_cycle``: frames out and in, simulated side), the
  controller's I/O (``read``/``write`` of the port), the estimators (``Estimators.update``
  without the observer), the gas observer (``GasObserver.update``), the interlock table
  (``InterlockBank.evaluate``), the controller and output shaping (``ControlCycle._shape``:
  the control law and the valve inversion), the report (``ControlCycle._report``), the rest of
  the cycle (commands, reaction, bookkeeping) and the rest of the runner (timeline, columns);
* **the whole command** ``airspringctl scenario run FILE --out DIR`` (load, run with the MCAP
  recording, summary, plot), wall time of the process, through both paths (for ``io: can`` a
  copy of the scenario with ``io: can`` is written to a temporary directory).

``--check OTHER_TREE`` runs a set of scenarios (steps, drains, bounce, exciter, figure 10,
lift-off and every ``tests/scenarios/safety`` scenario, through both paths) here and, in a
subprocess with ``PYTHONPATH=OTHER_TREE``, in another checkout (e.g. the commit before an
optimisation, made with ``git worktree add --detach``), and compares every recorded column
(except the measured execution time), every event and every command result bit for bit.

Run: ``.venv/bin/python benchmarks/bench_lockstep.py`` (``--io direct|can|both``,
``--repeat N``, ``--scenario FILE``, ``--no-command``, ``--check OTHER_TREE [--quick]
[--random N --random-first S]``: with ``--random``, also N random timelines of
``tests/random_timelines.py``, seeds S … S + N − 1, compared the same way).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path and not os.environ.get("PYTHONPATH"):  # else: the code there
    sys.path.insert(0, str(ROOT))

DEFAULT_SCENARIO = ROOT / "tests" / "scenarios" / "drain_feedforward.yaml"

#: Scenarios the equivalence check runs through both paths (plus every safety scenario).
CHECK_SCENARIOS = (
    "step_type0.yaml", "step_type1.yaml", "drain.yaml", "drain_feedforward.yaml",
    "bounce_sealed.yaml", "exciter_sweep.yaml", "figure10.yaml", "lift_from_stops.yaml",
    "weight_change.yaml", "example.yaml",
)  # fmt: skip


def _load(path: Path, io: str, duration_s: float | None = None) -> Any:
    from airspring_rt.app.scenario import load_scenario

    scn = load_scenario(path)
    changes: dict[str, Any] = {"io": io}
    if duration_s is not None:
        changes["duration_s"] = duration_s
    return dataclasses.replace(scn, **changes)


def speed(path: Path, io: str, duration_s: float | None) -> tuple[float, float, float, float]:
    """One run without recording: (× real time, µs per cycle, CPU µs per cycle, × real time by
    CPU time). The
    process's CPU time is the better figure on a shared machine (others' jobs inflate the wall
    time, less so the CPU time); the run's wall time excludes the CAN warm-up, the CPU time
    here too."""
    from airspring_rt.app.lockstep import LockstepRunner

    scn = _load(path, io, duration_s)
    runner = LockstepRunner(scn)
    if runner.rig is not None:
        runner._warm_up()
        runner._warm_up = lambda: None  # type: ignore[method-assign]
    c0 = time.process_time()
    res = runner.run()
    cpu = time.process_time() - c0
    n = res.cycles
    return scn.duration_s / res.wall_s, res.wall_s / n * 1e6, cpu / n * 1e6, scn.duration_s / cpu


# -- the per-stage breakdown -------------------------------------------------------------------


class _Stages:
    """Class-level timing wrappers around each stage, removed by :meth:`restore`."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, attr: str, stage: str) -> None:
        orig = owner.__dict__[attr]
        clock = time.perf_counter_ns
        acc = self.ns
        acc.setdefault(stage, 0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return orig(*args, **kwargs)
            finally:
                acc[stage] += clock() - t0

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, orig))

    def restore(self) -> None:
        for owner, attr, orig in reversed(self._undo):
            setattr(owner, attr, orig)
        self._undo.clear()


STAGES = (
    ("plant", "plant (SimulatedStand.advance)"),
    ("nodes", "simulated CAN nodes + bus (rig before/after cycle)"),
    ("io", "controller I/O (port read + write)"),
    ("estimators", "estimators (Estimators.update without the observer)"),
    ("observer", "gas observer (GasObserver.update)"),
    ("bank", "interlock table (InterlockBank.evaluate)"),
    ("controller", "controller + output shaping (ControlCycle._shape)"),
    ("report", "report (ControlCycle._report)"),
    ("cycle_rest", "rest of the cycle (commands, reaction, bookkeeping)"),
    ("runner_rest", "rest of the runner (timeline, columns, events)"),
)


def breakdown(path: Path, io: str, duration_s: float | None) -> tuple[dict[str, float], float]:
    """µs per cycle for each stage, and the total wall µs per cycle of the wrapped run."""
    from airspring_rt.app import simrig
    from airspring_rt.app.lockstep import LockstepRunner
    from airspring_rt.cycle import ControlCycle
    from airspring_rt.safety.bank import InterlockBank
    from airspring_rt.safety.estimators import Estimators
    from airspring_rt.safety.observer import GasObserver
    from sim_plant.stand import SimulatedStand

    scn = _load(path, io, duration_s)
    runner = LockstepRunner(scn)
    port_cls = type(runner.io)
    st = _Stages()
    st.wrap(SimulatedStand, "advance", "plant")
    st.wrap(simrig.SimCanRig, "before_cycle", "nodes")
    st.wrap(simrig.SimCanRig, "after_cycle", "nodes")
    st.wrap(port_cls, "read", "io")
    st.wrap(port_cls, "write", "io")
    st.wrap(Estimators, "update", "estimators_all")
    st.wrap(GasObserver, "update", "observer")
    st.wrap(InterlockBank, "evaluate", "bank")
    st.wrap(ControlCycle, "_shape", "controller")
    st.wrap(ControlCycle, "_report", "report")
    st.wrap(ControlCycle, "run", "cycle_all")
    try:
        if runner.rig is not None:
            runner._warm_up()  # not counted: the same as the unwrapped run's
            runner._warm_up = lambda: None  # type: ignore[method-assign]
            for k in st.ns:
                st.ns[k] = 0
        t0 = time.perf_counter_ns()
        res = runner.run()
        total = time.perf_counter_ns() - t0
    finally:
        st.restore()
    ns = st.ns
    n = res.cycles
    out = {
        "plant": ns["plant"],
        "nodes": ns["nodes"],
        "io": ns["io"],
        "estimators": ns["estimators_all"] - ns["observer"],
        "observer": ns["observer"],
        "bank": ns["bank"],
        "controller": ns["controller"],
        "report": ns["report"],
        "cycle_rest": ns["cycle_all"]
        - ns["io"]
        - ns["estimators_all"]
        - ns["bank"]
        - ns["controller"]
        - ns["report"],
        "runner_rest": total - ns["cycle_all"] - ns["plant"] - ns["nodes"],
    }
    return {k: v / n / 1e3 for k, v in out.items()}, total / n / 1e3


# -- the whole command -----------------------------------------------------------------------


def _scenario_copy(path: Path, io: str, tmp: Path) -> Path:
    """The scenario with ``io`` set and its config path made absolute, in ``tmp``."""
    import yaml

    d = yaml.safe_load(path.read_text())
    d["config"] = str((path.parent / d["config"]).resolve())
    d["io"] = io
    out = tmp / f"{path.stem}_{io}.yaml"
    out.write_text(yaml.safe_dump(d, sort_keys=False))
    return out


def whole_command(path: Path, io: str) -> tuple[float, float | None]:
    """Wall time of ``airspringctl scenario run FILE --out DIR`` as a process, and the run's
    own × real time from its summary."""
    exe = Path(sys.executable).with_name("airspringctl")
    with tempfile.TemporaryDirectory(prefix="bench_lockstep_") as tmp_s:
        tmp = Path(tmp_s)
        scn = _scenario_copy(path, io, tmp)
        out = tmp / "out"
        t0 = time.perf_counter()
        subprocess.run(
            [str(exe), "scenario", "run", str(scn), "--out", str(out), "--quiet"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - t0
        summary = json.loads((out / "summary.json").read_text())
        assert (out / "run.mcap").stat().st_size > 0 and (out / "plot.png").stat().st_size > 0
        return wall, summary.get("realtime_factor")


# -- the equivalence check --------------------------------------------------------------------


def _check_paths(quick: bool = False) -> list[tuple[Path, float | None]]:
    """The scenarios of the check and their durations (None: the file's). ``quick``: the
    type 1 step, 20 s of the drain (5 s hold, 15 s of ramp) and the safety scenarios of ≤ 8 s."""
    from airspring_rt.app.scenario import load_scenario

    base = ROOT / "tests" / "scenarios"
    safety = sorted((base / "safety").glob("*.yaml"))
    if not quick:
        return [(base / n, None) for n in CHECK_SCENARIOS] + [(s, None) for s in safety]
    out: list[tuple[Path, float | None]] = [
        (base / "step_type1.yaml", None),
        (base / "drain_feedforward.yaml", 20.0),
    ]
    return out + [(s, None) for s in safety if load_scenario(s).duration_s <= 8.0]


def dump(out: Path, paths: list[tuple[Path, float | None]], random_seeds: range) -> None:
    """Run every scenario through both paths, and the random timelines of ``random_seeds``
    (``tests.random_timelines``, full profile: faults, rogue senders, absurd commands; even
    seeds direct, odd seeds CAN); save columns, events and commands."""
    from airspring_rt.app.lockstep import LockstepRunner

    runs: list[tuple[str, Any]] = []
    for path, duration_s in paths:
        for io in ("direct", "can"):
            runs.append((f"{path.relative_to(ROOT)}|{io}", _load(path, io, duration_s)))
    if len(random_seeds):
        from tests.random_timelines import random_scenario

        for seed in random_seeds:
            io = "direct" if seed % 2 == 0 else "can"
            runs.append((f"random seed {seed}|{io}", random_scenario(seed, io, "full")))
    arrays: dict[str, np.ndarray] = {}
    texts: dict[str, Any] = {}
    for key, scn in runs:
        res = LockstepRunner(scn).run()
        for c, v in res.columns.items():
            if c != "exec_ns":
                arrays[f"{key}|{c}"] = v
        texts[key] = {"events": res.events, "commands": res.commands, "final": res.final}
    np.savez(out.with_suffix(".npz"), **arrays)  # type: ignore[arg-type]
    out.with_suffix(".json").write_text(json.dumps(texts, default=str))


def check(other: Path, quick: bool = False, random_seeds: range = range(0)) -> int:
    paths = _check_paths(quick)
    with tempfile.TemporaryDirectory(prefix="bench_lockstep_check_") as tmp_s:
        tmp = Path(tmp_s)
        results = {}
        for label, tree in (("here", ROOT), ("other", other.resolve())):
            env = dict(os.environ, PYTHONPATH=str(tree))
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, __file__, "--dump", str(tmp / label)]
                + (["--quick"] if quick else [])
                + ["--random", str(len(random_seeds)), "--random-first", str(random_seeds.start)],
                check=True,
                env=env,
            )
            print(f"  ran {len(paths)} scenarios x 2 paths and {len(random_seeds)} random "
                  f"timelines in {label} ({tree}): "
                  f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
            results[label] = (
                dict(np.load(tmp / f"{label}.npz")),
                json.loads((tmp / f"{label}.json").read_text()),
            )
    (a_arr, a_txt), (b_arr, b_txt) = results["here"], results["other"]
    bad = 0
    if set(a_arr) != set(b_arr) or set(a_txt) != set(b_txt):
        print("  different sets of runs or columns:", sorted(set(a_arr) ^ set(b_arr))[:10])
        bad += 1
    for k in sorted(set(a_arr) & set(b_arr)):
        x, y = a_arr[k], b_arr[k]
        same = x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=True))
        if not same:
            bad += 1
            if x.shape == y.shape:
                diff = np.nanmax(np.abs(x - y))
                i = int(np.argmax(~((x == y) | (np.isnan(x) & np.isnan(y)))))
                print(f"  DIFFERENT {k}: max |diff| {diff:.3g}, first at cycle {i}")
            else:
                print(f"  DIFFERENT {k}: {x.shape} cycles vs {y.shape}")
    for k in sorted(set(a_txt) & set(b_txt)):
        if a_txt[k] != b_txt[k]:
            bad += 1
            for part in ("events", "commands", "final"):
                if a_txt[k][part] != b_txt[k][part]:
                    print(f"  DIFFERENT {k}: {part}")
    n_runs = len(a_txt)
    print(f"equivalence: {n_runs} runs, {len(a_arr)} columns compared bit for bit: "
          + ("all identical" if bad == 0 else f"{bad} differ"))  # fmt: skip
    return 1 if bad else 0


# -- main ----------------------------------------------------------------------------------


def _best(fn: Callable[[], Any], repeat: int, key: Callable[[Any], float]) -> Any:
    runs = [fn() for _ in range(repeat)]
    return min(runs, key=key)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--io", choices=("direct", "can", "both"), default="both")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--duration", type=float, default=None, help="override, seconds")
    ap.add_argument("--no-command", action="store_true", help="skip the whole-command timing")
    ap.add_argument("--no-breakdown", action="store_true")
    ap.add_argument(
        "--breakdown-duration", type=float, default=None, help="seconds of the breakdown run"
    )
    ap.add_argument("--check", type=Path, default=None, metavar="OTHER_TREE")
    ap.add_argument("--quick", action="store_true", help="--check: a shorter set of scenarios")
    ap.add_argument(
        "--random", type=int, default=0, help="--check: also this many random timelines"
    )
    ap.add_argument("--random-first", type=int, default=0, help="--check: their first seed")
    ap.add_argument("--dump", type=Path, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.dump is not None:
        dump(a.dump, _check_paths(a.quick), range(a.random_first, a.random_first + a.random))
        return 0
    if a.check is not None:
        return check(a.check, a.quick, range(a.random_first, a.random_first + a.random))
    ios = ("direct", "can") if a.io == "both" else (a.io,)
    name = a.scenario.name
    print(f"lockstep, {name}, no recording (best of {a.repeat}; load {os.getloadavg()[0]:.1f})")
    for io in ios:
        x, us, cpu, x_cpu = _best(
            lambda io=io: speed(a.scenario, io, a.duration), a.repeat, lambda r: -r[0]
        )
        print(f"  io {io:6s}: {x:6.1f}x real time ({us:6.1f} us per cycle); by CPU time "
              f"{x_cpu:6.1f}x ({cpu:6.1f} us per cycle)")  # fmt: skip
    if not a.no_breakdown:
        for io in ios:
            stages, total = _best(
                lambda io=io: breakdown(a.scenario, io, a.breakdown_duration or a.duration),
                a.repeat,
                lambda r: r[1],
            )
            print(f"  per-stage, io {io} (us per cycle, wrapped run {total:.1f} us per cycle):")
            for key, label in STAGES:
                if io == "direct" and key == "nodes":
                    continue
                print(f"    {stages[key]:7.1f}  {label}")
    if not a.no_command:
        print(f"whole command: airspringctl scenario run {name} --out DIR (recording and plot)")
        for io in ios:
            wall, rt = _best(lambda io=io: whole_command(a.scenario, io), a.repeat, lambda r: r[0])
            sim_s = _load(a.scenario, io, None).duration_s
            print(f"  io {io:6s}: {wall:6.2f} s wall, {sim_s / wall:5.1f}x real time for the "
                  f"command (the run inside it: {rt:.1f}x)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
