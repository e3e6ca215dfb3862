"""Commissioning programmes run by the daemon (issue 13, live part; issue 12 item 8): the real
``airspringctl`` against a real ``airspringd`` on the embedded simulator in real time (whose
true plant equals its config), one daemon for the module."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from airspring_rt import physics as ph
from airspring_rt.app.config_loader import load_config
from airspring_rt.app.programme_host import BUILDERS, build_programme
from drivers.mavlink_link import PROGRAMME_NAMES
from tests.conftest import ROOT

BIN = Path(sys.executable).parent
SIM = ROOT / "config" / "sim.yaml"
LB_N = 4.4482216152605


def test_names_agree_and_bad_arguments_are_refused() -> None:
    assert tuple(BUILDERS) == PROGRAMME_NAMES
    cfg = load_config(SIM)
    for name, args, says in [
        ("sealed_bounce", [0, 0, math.nan], "finite"),
        ("sealed_bounce", [0, 0, 0.1], "decay 0.1 s outside"),
        ("square_step", [1.0, 1.5, 0.001], "not a whole number"),
        ("nonesuch", [], "unknown programme"),
    ]:
        got = build_programme(cfg, name, args)
        assert isinstance(got, str) and says in got, got
    sq = build_programme(cfg, "square_step", [0.0, 3, 0.001])
    assert not isinstance(sq, str) and any("period 0 s" in w for w in sq.check_inputs())
    sq = build_programme(cfg, "square_step", [1.0, -1, 0.001])
    assert not isinstance(sq, str) and any("cycles -1" in w for w in sq.check_inputs())


class _Daemon:
    def __init__(self, tmp: Path) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            self.port = int(s.getsockname()[1])
        self.config = tmp / "stand.yaml"
        # safety.stall 1 s, overrun_fraction 0.9: a shared CI host shows ~100 ms VM gaps and
        # stretches of late cycles, which trip loop_overrun at the stand's limits before a
        # programme could finish; the programmes run on the loop's clock, so a gap delays
        # them but does not change what they measure
        self.config.write_text(
            f'base: {SIM}\ndaemon:\n  mavlink:\n    address: "127.0.0.1:{self.port}"\n'
            'safety:\n  stall: "1 s"\n  overrun_fraction: 0.9\n'
        )
        self.tmp = tmp
        self.runs = tmp / "runs"
        self.log = tmp / "airspringd.log"
        with self.log.open("w") as log:
            self.proc = subprocess.Popen(
                [str(BIN / "airspringd"), "--config", str(self.config),
                 "--record-dir", str(self.runs)],
                stdout=subprocess.DEVNULL, stderr=log, text=True, cwd=tmp,
            )  # fmt: skip

    def ctl(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        e = {**os.environ, "AIRSPRING_CONFIG": str(self.config)}
        return subprocess.run(
            [str(BIN / "airspringctl"), *args, "--timeout", "10"], capture_output=True,
            text=True, timeout=timeout, check=False, env=e, cwd=self.tmp,
        )  # fmt: skip

    def status(self) -> dict[str, object]:
        r = self.ctl("status", "--json")
        assert r.returncode == 0, r.stderr
        out: dict[str, object] = json.loads(r.stdout)
        return out

    def armed(self) -> None:
        """Armed in type 1 (a loaded host may trip loop_overrun at start: reset, retry), the
        start slew finished and the height well inside the exciter window (a programme refuses
        to start outside it): polled, not a fixed settle, since a slow host takes longer."""
        deadline = time.monotonic() + 60
        while True:
            st = self.status()["state"]
            if st == "armed":
                break
            assert time.monotonic() < deadline, self.ctl("status").stdout
            r = self.ctl("reset" if st == "fault" else "arm")
            time.sleep(1.0 if r.returncode else 0.2)
        h_design = load_config(SIM).spring.design_height_m
        deadline = time.monotonic() + 30
        full: dict[str, Any] = {}
        while time.monotonic() < deadline:
            full = self.status()
            assert full["state"] == "armed", (full["state"], full.get("fault_cause"))
            sp, h = full["setpoint"], full["measurements"]["height_m"]
            win = sp["exciter_window_m"]
            if (
                sp["active_m"] is not None
                and sp["active_m"] == sp["target_m"]  # the start ramp has finished
                and h is not None
                and win is not None
                and abs(h - h_design) < win / 2
            ):
                return
            time.sleep(0.2)
        raise AssertionError(
            f"never settled at H: {full.get('setpoint')} {full.get('measurements')}"
        )


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Daemon]:
    d = _Daemon(tmp_path_factory.mktemp("programmes"))
    deadline = time.monotonic() + 60
    while True:
        assert d.proc.poll() is None, d.log.read_text()[-2000:]
        if d.ctl("status", "--json").returncode == 0:
            break
        assert time.monotonic() < deadline, "airspringd did not answer"
        time.sleep(0.5)
    yield d
    d.proc.send_signal(signal.SIGTERM)
    try:
        d.proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        d.proc.kill()
        d.proc.wait()


def _summary(d: _Daemon, out: Path) -> dict[str, object]:
    r = d.ctl("commission", "result", "--out", str(out))
    assert r.returncode in (0, 1), r.stderr
    s: dict[str, object] = json.loads((out / "summary.json").read_text())
    s["_printed"] = r.stdout
    return s


def test_refused_while_disarmed_with_the_reason(daemon: _Daemon) -> None:
    r = daemon.ctl("commission", "run", "bleed_nozzle", "--no-follow")
    assert r.returncode == 1 and "not armed" in r.stderr, (r.stdout, r.stderr)


def test_sealed_bounce_and_bleed_nozzle_on_the_daemon(daemon: _Daemon) -> None:
    cfg = load_config(SIM)
    daemon.armed()
    out = daemon.tmp / "bounce"
    r = daemon.ctl("commission", "run", "sealed_bounce", "--weight", "41500 lb",
                   "--decay", "10 s", "--out", str(out), timeout=120)  # fmt: skip
    assert r.returncode == 0, (r.stdout, r.stderr, daemon.log.read_text()[-3000:])
    s = _summary(daemon, out)
    fits = s["fits"]
    assert isinstance(fits, dict)
    f_n = fits["natural_frequency"]["value"]
    f_cfg = ph.operating_point(cfg, 41_500 * LB_N).f_n_hz
    assert f_n == pytest.approx(f_cfg, rel=0.03), (f_n, f_cfg)
    assert (out / "sealed_bounce.png").stat().st_size > 10_000 and (out / "traces.json").is_file()
    assert "sealed_bounce done" in daemon.ctl("status").stdout

    out = daemon.tmp / "nozzle"
    r = daemon.ctl("commission", "run", "bleed_nozzle", "--out", str(out), timeout=120)
    assert r.returncode == 0, (r.stdout, r.stderr)
    fits = _summary(daemon, out)["fits"]
    assert isinstance(fits, dict)
    k_n = fits["bleed.nozzle_coefficient"]["value"]
    assert k_n == pytest.approx(cfg.bleed.nozzle_coefficient_m2_s, rel=0.03)

    # G13-2: valve_gain after bleed_nozzle reports the valve capacity (measured against K_N)
    out = daemon.tmp / "valve"
    r = daemon.ctl("commission", "run", "valve_gain", "--out", str(out), timeout=120)
    assert r.returncode == 0, (r.stdout, r.stderr)
    s = _summary(daemon, out)
    fits = s["fits"]
    assert isinstance(fits, dict), s
    cap = fits["supply.valve.flow_capacity"]
    assert cap["value"] == pytest.approx(cfg.supply.valve.flow_capacity_kg_s, rel=0.03), cap
    assert not s["fit_failures"]
    assert "supply.valve.flow_capacity = " in str(s["_printed"])


def test_square_wave_edges_on_the_loop_clock(daemon: _Daemon) -> None:
    """Issue 12 item 8: the edge deadlines are t_0 + k·period/2 on the loop's report clock, so
    no drift accumulates (the client-timed wave drifted 0.69 s on 5 s); each edge is applied
    after its deadline by one report wait plus the command's trip through the I/O process.
    That latency varies from edge to edge on a loaded host (a fresh-clone CI run saw 0, 4 and
    8 ms on three edges, so a half-period can be off by more than one cycle), but it does not
    grow with k."""
    daemon.armed()
    r = daemon.ctl("step", "0.02 in", "--square", "1.0", "--cycles", "2", "--follow",
                   timeout=60)  # fmt: skip
    assert r.returncode == 0, (r.stdout, r.stderr)
    out = daemon.tmp / "square"
    s = _summary(daemon, out)
    halves = s["half_periods_s"]
    deadlines = s["edge_deadlines_t_s"]
    late = s["edge_late_s"]
    assert isinstance(halves, list) and len(halves) == 3
    assert isinstance(deadlines, list) and isinstance(late, list) and len(late) == 4
    d0 = deadlines[0]
    assert deadlines == pytest.approx([d0 + 0.5 * k for k in range(4)], abs=1e-9)  # no drift
    traces = json.loads((out / "traces.json").read_text())
    t = traces[0]["cols"]["t_s"]
    cycle_s = max(b - a for a, b in itertools.pairwise(t))  # the longest cycle seen
    for x in late:  # applied at or after the deadline, within one stall of the I/O side
        assert -1e-9 <= x <= cycle_s + 1.0, (late, cycle_s)  # drift: edge_deadlines_t_s
    for h, a, b in zip(halves, late[:-1], late[1:], strict=True):
        assert h == pytest.approx(0.5 + b - a, abs=1e-9)
    # the edges are where the loop applied them: the recorded set-point changes there
    cmd = traces[0]["cols"]["height_command_m"]
    changes = [t[i] for i in range(1, len(cmd)) if cmd[i] != cmd[i - 1]]
    assert changes[:3] == pytest.approx(s["edges_t_s"][:3], abs=1e-9)  # type: ignore[index]
    assert max(cmd) - min(cmd) == pytest.approx(0.02 * 0.0254, rel=1e-6)
    st = daemon.status()
    assert abs(st["setpoint"]["target_m"]) < 1e-9  # type: ignore[index]  # back where it was


def test_disarm_mid_programme_aborts_keeping_the_data(daemon: _Daemon) -> None:
    daemon.armed()
    r = daemon.ctl("step", "0.02 in", "--square", "6", "--cycles", "3")  # 18 s, recording
    assert r.returncode == 0, r.stderr
    time.sleep(3.0)
    assert daemon.ctl("disarm").returncode == 0
    deadline = time.monotonic() + 30
    while True:
        pg = daemon.status()["programme"]
        assert isinstance(pg, dict)
        if pg["status"] != "running" and (pg.get("result") or {}).get("state") != "fitting":
            break
        assert time.monotonic() < deadline, pg
        time.sleep(0.5)
    out = daemon.tmp / "aborted"
    s = _summary(daemon, out)
    assert s["status"] == "aborted" and "left armed" in str(s["reason"])
    traces = s["traces"]
    assert isinstance(traces, list) and traces[0]["samples"] > 100  # the partial data kept
    assert json.loads((out / "traces.json").read_text())[0]["cols"]["t_s"]
    assert "square_step: aborted: the stand left armed" in str(s["_printed"])


def test_square_step_in_lockstep_exact_edges_and_abort_restores() -> None:
    """Virtual time: every half-period is exactly period/2 (edges on the report clock, the
    command applied the next cycle); an operator's abort while up puts the set-point back."""
    from airspring_rt.app.commission import Harness
    from airspring_rt.programmes import ProgrammeRunner
    from airspring_rt.programmes.stand_tests import SquareStep

    cfg = load_config(SIM)
    h = Harness(cfg, 41_500 * LB_N)
    r = h.arm()
    runner = ProgrammeRunner()
    prog = SquareStep(cfg, period_s=1.0, cycles=2, size_m=0.02 * 0.0254)
    assert runner.start(prog, r) == ""
    cmds: list = []
    while runner.active is not None:
        r = h.cycle_once(cmds)
        cmds = runner.on_report(r)
    h.cycle_once(cmds)
    assert prog.status == "done", prog.reason
    assert prog.summary()["half_periods_s"] == pytest.approx([0.5, 0.5, 0.5], abs=1e-9)
    assert h.last is not None and h.last.height_target_m == pytest.approx(
        cfg.spring.design_height_m
    )
    prog = SquareStep(cfg, period_s=4.0, cycles=2, size_m=0.02 * 0.0254)
    assert runner.start(prog, h.last) == ""
    for _ in range(250):  # 1 s: the set-point is up
        cmds = runner.on_report(h.cycle_once(cmds))
    assert h.last.height_target_m > cfg.spring.design_height_m
    runner.abort()
    for _ in range(3):
        cmds = runner.on_report(h.cycle_once(cmds))
    assert prog.status == "aborted" and prog.traces[0].cols["t_s"]
    assert h.last.height_target_m == pytest.approx(cfg.spring.design_height_m)


def test_trip_mid_commissioning_programme_aborts_keeping_the_data(daemon: _Daemon) -> None:
    """G13-5: the height sensor opens during the sealed bounce's free decay: the programme
    ends aborted with the trip named, the decay recorded so far is kept, the stand is safe."""
    daemon.armed()
    r = daemon.ctl("commission", "run", "sealed_bounce", "--weight", "41500 lb",
                   "--decay", "20 s", "--no-follow")  # fmt: skip
    assert r.returncode == 0, (r.stdout, r.stderr)
    deadline = time.monotonic() + 60
    while True:
        pg = daemon.status()["programme"]
        assert isinstance(pg, dict)
        if pg["status"] == "running" and str(pg["phase"]).startswith("sealed"):
            break
        assert pg["status"] == "running" and time.monotonic() < deadline, pg
        time.sleep(0.2)
    time.sleep(2.0)  # into the decay
    try:
        assert daemon.ctl("sim", "fault", "height_sensor_open").returncode == 0
        deadline = time.monotonic() + 30
        while True:
            st = daemon.status()
            pg = st["programme"]
            assert isinstance(pg, dict)
            if pg["status"] != "running" and (pg.get("result") or {}).get("state") != "fitting":
                break
            assert time.monotonic() < deadline, pg
            time.sleep(0.3)
        trips = {t["name"] for t in st["trips_active"]}  # type: ignore[attr-defined]
        assert trips and st["state"] != "armed", st
        out = daemon.tmp / "tripped"
        s = _summary(daemon, out)
        assert s["status"] == "aborted", s
        reason = str(s["reason"])
        assert "interlock trip" in reason and any(t in reason for t in trips), (reason, trips)
        assert not s["fits"]  # no fit uses an aborted programme's data
        decay = next(t for t in s["traces"] if t["tag"] == "decay")  # type: ignore[attr-defined]
        assert decay["samples"] > 200  # ≥ 0.8 s of the decay, kept
        cols = json.loads((out / "traces.json").read_text())[-1]["cols"]
        assert len(cols["t_s"]) == decay["samples"]
        assert f"sealed_bounce: aborted: {reason}" in str(s["_printed"])
    finally:
        daemon.ctl("sim", "fault", "height_sensor_open", "--clear")
        daemon.ctl("reset")
