"""The stand-computer side of a two-process rig, for tests/test_two_process.py: the real
control cycle and CAN driver in real time against a simulator in another process.

Usage: python controller_process.py CONFIG INTERFACE CHANNEL DURATION_S OUT_JSON [HOLD_S [TOL_M]]
The config's ``can.protocol`` picks the driver (DBC or CANopen). It arms in type 1 after the
nodes report, holds height for the duration, disarms, and
writes what it saw (node health, height statistics, frame counters) to OUT_JSON.

With HOLD_S, DURATION_S is a deadline: after a trip (the simulated nodes run at normal
priority, and a host stall longer than their 20 ms command watchdog vents them) it resets and
arms again, each trip printed and listed in OUT_JSON under ``trip_episodes`` (the trips at
the transition, and those of the next 0.2 s), and it disarms and ends once it has been armed
for HOLD_S without a break and its last 1.2 s of height within TOL_M of the design height
(a host stall can disturb the height without a trip; the controller then settles again), or
at the deadline.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from airspring_rt.app.config_loader import load_config  # noqa: E402
from airspring_rt.app.rt import RealtimeRunner  # noqa: E402
from airspring_rt.app.simrig import load_codec  # noqa: E402
from airspring_rt.cycle import Command, CommandKind, ControlCycle, Mode  # noqa: E402
from drivers.can_io import CanIo, open_bus  # noqa: E402
from drivers.canopen_io import CanopenIo  # noqa: E402


def main() -> int:
    cfg_path, interface, channel, duration_s, out = sys.argv[1:6]
    hold_ns = int(float(sys.argv[6]) * 1e9) if len(sys.argv) > 6 else None
    tol_m = float(sys.argv[7]) if len(sys.argv) > 7 else float("inf")
    cfg = load_config(cfg_path)
    h_design = cfg.spring.design_height_m
    settle_n = round(1.2e9 / cfg.control.period_ns)  # the window the tol applies to
    import dataclasses

    can_cfg = dataclasses.replace(cfg.can, interface=interface, channel=channel)
    io: CanIo | CanopenIo
    if cfg.can.protocol == "canopen":
        io = CanopenIo(open_bus(can_cfg), cfg, bus_factory=lambda: open_bus(can_cfg))
    else:
        io = CanIo(open_bus(can_cfg), load_codec(cfg), cfg, bus_factory=lambda: open_bus(can_cfg))
    cycle = ControlCycle(cfg, io, time.perf_counter_ns)
    t_start = time.monotonic_ns()
    end = [t_start + int(float(duration_s) * 1e9)]
    pending = [(t_start, [Command(CommandKind.MODE, mode=Mode.TYPE1)])]
    next_arm = [t_start]  # retried every 100 ms until the nodes are up and arming is accepted
    armed_since = [-1, 0]  # start of the current armed stretch (hold mode): ns, cycle
    rec: dict[str, object] = {"heights_m": [], "states": [], "results": [], "trip_episodes": []}
    heights: list[float] = rec["heights_m"]  # type: ignore[assignment]
    states: list[str] = rec["states"]  # type: ignore[assignment]
    results: list[list[object]] = rec["results"]  # type: ignore[assignment]
    episodes: list[dict[str, object]] = rec["trip_episodes"]  # type: ignore[assignment]
    watch_until = [0]  # collect the trips of an episode's first 0.2 s

    def step(now: int) -> int:
        cmds: list[Command] = []
        while pending and pending[0][0] <= now:
            cmds += pending.pop(0)[1]
        last = states[-1] if states else ""
        armed = last == "armed"
        if not armed and now >= next_arm[0] and now < end[0] - 1_500_000_000:
            if last == "fault" and hold_ns is not None:
                cmds.append(Command(CommandKind.RESET))  # a reset never arms: arm next time
                cmds.append(Command(CommandKind.MODE, mode=Mode.TYPE1))
            else:
                cmds.append(Command(CommandKind.ARM))
            next_arm[0] = now + 100_000_000
        if (
            hold_ns is not None
            and armed
            and armed_since[0] >= 0
            and now - armed_since[0] >= hold_ns
            and end[0] > now + 200_000_000
            and len(states) - armed_since[1] >= settle_n
            and max(abs(h - h_design) for h in heights[-settle_n:]) < tol_m
        ):
            end[0] = now + 200_000_000  # held long enough: disarm below, and end
        if now >= end[0] - 200_000_000 and armed:
            cmds.append(Command(CommandKind.DISARM))
        r = cycle.run(now, cmds)
        io.set_status(r.state.value, r.mode.value)
        state = r.state.value
        if state == "armed" and not armed:
            armed_since[0], armed_since[1] = now, len(states)
            print("armed", flush=True)  # a test waiting for it (to kill this process) reads it
        if state == "fault" and last != "fault":
            t_s = (now - t_start) / 1e9
            trips = list(r.trips)
            episodes.append(
                {"cycle": len(states), "t_s": t_s, "was": last, "trips": trips,
                 "trips_0_2_s": list(trips)}
            )  # fmt: skip
            watch_until[0] = now + 200_000_000
            print(f"trip at {t_s:.3f} s (was {last}): {trips}", flush=True)
        elif episodes and now <= watch_until[0]:
            seen: list[str] = episodes[-1]["trips_0_2_s"]  # type: ignore[assignment]
            seen += [t for t in r.trips if t not in seen]
        heights.append(r.height_m)
        states.append(state)
        results.extend([[c.command.kind.value, c.accepted, c.reason] for c in r.results])
        return r.exec_ns

    runner = RealtimeRunner(cfg.control.period_ns, step)
    stats = runner.run(lambda: time.monotonic_ns() >= end[0])
    rec["io_stats"] = io.stats()
    rec["runner"] = {"cycles": stats.cycles, "missed": stats.missed_periods,
                     "lateness": stats.lateness.summary()}  # fmt: skip
    rec["design_height_m"] = cfg.spring.design_height_m
    io.close()
    Path(out).write_text(json.dumps(rec))
    return 0


if __name__ == "__main__":
    sys.exit(main())
