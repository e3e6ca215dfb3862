"""The real-time runner's deadline grid, with an injected clock (no wall-clock timing)."""

from __future__ import annotations

import itertools

from airspring_rt.app.rt import Histogram, RealtimeRunner, prepare_realtime

PERIOD = 4_000_000


class FakeTime:
    """A clock that sleep advances; ``stalls`` adds extra delay to chosen wake-ups."""

    def __init__(self, stalls: dict[int, int] | None = None) -> None:
        self.t = 1_000_000_000
        self.wakeups = 0
        self.stalls = stalls or {}

    def clock(self) -> int:
        return self.t

    def sleep_until(self, deadline: int) -> None:
        self.t = max(self.t, deadline) + self.stalls.get(self.wakeups, 0)
        self.wakeups += 1


def test_grid_is_absolute_and_missed_periods_are_skipped_not_bunched() -> None:
    ft = FakeTime(stalls={5: int(3.5 * PERIOD)})
    seen: list[int] = []

    def step(now: int) -> int:
        seen.append(now)
        ft.t += 100_000  # the cycle takes 100 µs
        return 100_000

    r = RealtimeRunner(PERIOD, step, clock=ft.clock, sleep_until=ft.sleep_until)
    r.run(lambda: len(seen) >= 12)
    gaps = [b - a for a, b in itertools.pairwise(seen)]
    # before the stall: exactly one period apart (the step's own time does not drift the grid)
    assert gaps[:4] == [PERIOD] * 4
    # the stall: one wake-up 3.5 periods late; 3 whole periods are skipped, none run back to back
    assert r.stats.missed_periods == 3 and r.stats.overruns == 1
    assert min(gaps) >= PERIOD // 2
    # after it the grid continues on the original phase
    t0 = seen[0]
    assert all((t - t0) % PERIOD == 0 for t in seen[7:])
    assert r.stats.cycles == 12 and r.stats.execution.n == 12


def test_histogram_quantiles() -> None:
    h = Histogram()
    for v in [10_000] * 990 + [5_000_000] * 10:
        h.add(v)
    assert 10_000 <= h.quantile_ns(0.5) <= 13_000
    assert h.quantile_ns(0.999) >= 5_000_000 and h.max_ns == 5_000_000


def test_prepare_realtime_reports_what_took_effect() -> None:
    st = prepare_realtime(priority=0, lock_memory=False, freeze_gc=True)
    d = st.as_dict()
    assert d["gc_frozen"] is True and d["sched_fifo"] is False
    assert "sched_fifo" in st.missing(["sched_fifo"])
    assert st.timer_slack_ns in (1, None)
    if st.timer_slack_ns is None:
        assert any("timer slack" in n for n in st.notes)


def test_a_stand_config_can_require_realtime_features() -> None:
    """What the daemon does with daemon.realtime.require: the missing features become blocking
    pre-arm checks, so arming is refused and says which."""
    import time as _time

    from airspring_rt.app.config_loader import load_config
    from airspring_rt.cycle import Command, CommandKind, ControlCycle
    from sim_plant.stand import DirectIo, SimulatedStand
    from tests.conftest import ROOT

    cfg = load_config(ROOT / "config" / "sim.yaml")
    st = prepare_realtime(priority=0, freeze_gc=False)
    missing = st.missing(["gc_frozen", "sched_fifo", "mlockall"])
    assert missing == ["gc_frozen", "sched_fifo", "mlockall"]
    blockers = tuple(f"real-time: {m} did not take effect" for m in missing)
    stand = SimulatedStand(cfg)
    cyc = ControlCycle(cfg, DirectIo(stand), _time.perf_counter_ns, extra_blockers=blockers)
    cyc.run(0)
    r = cyc.run(4_000_000, [Command(CommandKind.ARM)])
    (res,) = r.results
    assert not res.accepted and "sched_fifo did not take effect" in res.reason
    assert "mlockall" in res.reason
