"""The operator's console (issue 12): status that explains, refusals whole, a CLI whose every
mistake is exit 2 in one line, config selection, display units, scenario expectations,
reports and plots. CLI parsing runs in-process; everything about the daemon runs the real
``airspringctl`` against a real ``airspringd`` on loopback (one daemon for the module)."""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from airspring_rt.app import cli
from airspring_rt.app.config_loader import load_config
from airspring_rt.errors import ConfigError
from tests.conftest import ROOT

BIN = Path(sys.executable).parent
SIM = ROOT / "config" / "sim.yaml"
TEST_HOST = ROOT / "tests" / "rig" / "test-host.yaml"  # sim.yaml with a CI host's gaps allowed
IN_M = 0.0254


def _main(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:  # argparse
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# -- in-process: parsing and values (no daemon needed) ------------------------------------


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("params", "set", "CTL_G0_SCALE"), "required: value"),
        (("params", "get"), "required: name"),
        (("params", "set", "CTL_G0_SCALE", "abc"), "'abc' is not a number"),
        (("params", "set", "CTL_G0_SCALE", "1e39"), "not a finite 32-bit number"),
        (("params", "set", "CTL_G0_SCALE", "nan"), "not a finite 32-bit number"),
        (("sim", "fault", "bogus"), "unknown fault 'bogus'; known: valve_stuck"),
        (("sim", "fault", "leak"), "needs a value, e.g. '2e-4 in^2/s'"),
        (("sim", "fault", "valve_stuck", "3"), "takes no value"),
        (("sim", "fault", "leak", "2 psi"), "that is a pressure, this wants an area per time"),
        (("sim", "input", "estop", "breached"), "allowed: pressed | released"),
        (("step", "0.1 in", "--square", "abc"), "'abc' is not a number of seconds"),
        (("step", "0.1 in", "--square", "0"), "out of range; allowed 0.5 .. 600"),
        (("step", "0.1 in", "--square", "10", "--cycles", "-1"), "allowed 1 .. 100"),
        (("step", "0.1 in", "--cycles", "3"), "only with --square"),
        (("step", "abc"), "cannot read 'abc' as a number with a unit"),
        (("set-height", "5 psi"), "that is a pressure, this wants a length"),
        (("weight-rate", "-670 lb"), "this wants a force per time"),
        (("mode", "bogus"), "invalid choice: 'bogus'"),
        (("status", "--timeout", "abc"), "'abc' is not a number of seconds"),
        (("status", "--timeout", "0"), "allowed 0.1 .. 60"),
        (("watch", "--interval", "-1"), "allowed 0.1 .. 60"),
        (("watch", "--interval", "nan"), "allowed 0.1 .. 60"),
        (("watch", "--count", "-1"), "allowed 0 (never stop) or more"),
        (("--units", "imperial", "status"), "invalid choice: 'imperial'"),
        (("nosuchcommand",), "invalid choice: 'nosuchcommand'"),
        (("status", "--config", "/nonexistent/stand.yaml"), "no such file (named by --config)"),
    ],
)
def test_every_mistake_is_exit_2_in_one_line(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], says: str
) -> None:
    """No daemon runs on the default port here: each mistake is caught before connecting, so
    the answer is 2 (not 3, "unreachable"), one line, no traceback, no pint jargon."""
    code, out, err = _main(capsys, *argv)
    assert code == 2, (code, out, err)
    line = _one_line(err)
    assert says in line, line
    assert "[mass]" not in line and "<argument>" not in line


def test_config_before_or_after_the_subcommand_env_and_default(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    other = tmp_path / "other.yaml"
    other.write_text(f"base: {SIM}\nstand_id: other-stand\n")
    monkeypatch.chdir(tmp_path)  # the default must not depend on the current directory
    monkeypatch.delenv(cli.CONFIG_ENV, raising=False)
    code, out, _ = _main(capsys, "design", "--json")
    assert code in (0, 1) and json.loads(out)  # found config/sim.yaml from elsewhere
    assert cli.config_path(cli.build_parser().parse_args(["status"])) == SIM
    for argv in (["--config", str(other), "status"], ["status", "--config", str(other)]):
        assert cli.config_path(cli.build_parser().parse_args(argv)) == other
    monkeypatch.setenv(cli.CONFIG_ENV, str(other))
    assert cli.config_path(cli.build_parser().parse_args(["status"])) == other
    # design takes --config too (and its old positional form still works)
    code1, out1, _ = _main(capsys, "--config", str(other), "design", "--json")
    code2, out2, _ = _main(capsys, "design", str(other), "--json")
    assert code1 == code2 and json.loads(out1) == json.loads(out2)
    code, _, err = _main(capsys, "design", str(other), "--config", str(SIM))
    assert code == 2 and "two configs given" in _one_line(err)


@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("cpus", "x", "not a CPU list"),
        ("cpus", "1,,2", "not a CPU list"),
        ("require", "abc", "not a list of real-time features"),
        ("require", "none,sched_fifo", "not a list of real-time features"),
    ],
)
def test_loader_refuses_realtime_values_the_daemon_cannot_use(
    tmp_path: Path, key: str, value: str, says: str
) -> None:
    p = tmp_path / "rt.yaml"
    p.write_text(f'base: {SIM}\ndaemon:\n  realtime:\n    {key}: "{value}"\n')
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert says in str(e.value) and f"daemon.realtime.{key}" in str(e.value)
    assert f"{p}:4" in str(e.value)  # file and line


def test_display_units_are_chosen_once(monkeypatch: pytest.MonkeyPatch) -> None:
    from airspring_rt.app.display import Display, choose, field_name

    monkeypatch.delenv("AIRSPRING_UNITS", raising=False)
    assert choose(None, None) == "us" and choose("si", None) == "si"
    assert choose("si", "us") == "us"
    monkeypatch.setenv("AIRSPRING_UNITS", "si")
    assert choose("us", None) == "si"
    us, si = (
        Display("us"),
        Display("si"),
    )
    assert us.text("length", 0.1 * IN_M, sign=True) == "+0.1000 in"
    assert si.text("length", 0.1 * IN_M) == "2.540 mm"
    assert us.text("pressure", 6894.757293168 * 20) == "20.00 psig"
    assert us.text("leak", 2e-4 * IN_M**2) == "0.0002 in^2/s"
    assert us.text("length", math.nan) == "unknown" and us.text("length", None) == "unknown"
    assert field_name("overshoot", "length", us) == "overshoot_in"
    assert field_name("max_pressure", "pressure", si) == "max_pressure_kPag"


# -- status assembly (pure) ---------------------------------------------------------------


def test_status_names_the_trip_in_fault_and_splits_active_from_latched() -> None:
    from airspring_rt.app.status import build_status

    snap = {
        "t_ns": 5, "state": "fault", "mode": "type1", "exciter_refusal": "exciter needs armed",
        "prearm_failures": ["estop: E-stop pressed; p=75 psig"], "latched_action": "vent",
        "trips": [
            {"name": "estop", "action": "vent", "reason": "E-stop pressed",
             "condition_holds": True, "clear_text": "needs reset", "values_now": []},
            {"name": "supply_low", "action": "hold", "reason": "supply low",
             "condition_holds": False, "clear_text": "needs reset", "values_now": []},
        ],
    }  # fmt: skip
    report = {
        "t_ns": 10, "state": "fault", "mode": "type1", "height_target_m": 0.1842,
        "height_command_m": 0.1842, "trips": ("estop", "supply_low", "node_lost"),
    }  # fmt: skip
    st = build_status(
        report, snap, stand_id="s", config_source="c",
        trip_events={"estop": {"detail": "vent: E-stop pressed; p=75.0 psig", "t_ns": 1}},
        design_height_m=0.18415, design_window_m=0.00635,
    )  # fmt: skip
    assert [t["name"] for t in st["trips_active"]] == ["estop", "node_lost"]
    assert [t["name"] for t in st["trips_latched"]] == ["supply_low"]
    assert st["fault_cause"][0] == "estop: vent: E-stop pressed; p=75.0 psig"
    assert st["ready_to_arm"]["ready"] is False
    assert "reset" in st["ready_to_arm"]["why_not"][0]
    assert st["exciter"]["permitted_now"] is False
    assert abs(st["setpoint"]["target_m"] - 0.00005) < 1e-9  # relative to H
    json.dumps(st, allow_nan=False)


def test_a_loop_overrun_trip_shows_its_advice_in_status() -> None:
    """The advice the I/O process writes after a loop_overrun trip (what was measured, what
    it suggests) reaches status and its text, not only the log and a STATUSTEXT."""
    from airspring_rt.app.ctl_ops import format_status
    from airspring_rt.app.display import Display, choose
    from airspring_rt.app.status import StatusDesk, build_status

    desk = StatusDesk()
    desk.note_event(1, 2, "trip", "loop_overrun", "vent: 1 gap of 212 ms")
    desk.note_event(1, 2, "advice", "loop_overrun", "host load: run at SCHED_FIFO (priority 0)")
    snap = {
        "t_ns": 5, "state": "fault", "mode": "type1", "prearm_failures": [], "trips": [
            {"name": "loop_overrun", "action": "vent", "reason": "the loop missed its period",
             "condition_holds": False, "clear_text": "needs reset", "values_now": []},
        ],
    }  # fmt: skip
    st = build_status(
        {"t_ns": 10, "state": "fault", "mode": "type1"}, snap, stand_id="s", config_source="c",
        trip_events=desk.trip_events, messages=desk.messages,
    )  # fmt: skip
    (t,) = st["trips_latched"]
    assert t["advice"] == "host load: run at SCHED_FIFO (priority 0)"
    assert [m["kind"] for m in st["messages"]] == ["trip", "advice"]
    text = format_status(st, Display(choose("us", None)))
    assert "advice:  host load: run at SCHED_FIFO" in text


def test_a_failing_snapshot_never_raises_into_the_loop() -> None:
    from airspring_rt.app.status import safe_loop_snapshot

    class Broken:
        @property
        def interlocks(self) -> object:
            raise RuntimeError("boom")

    snap = safe_loop_snapshot(Broken(), 7)
    assert snap["t_ns"] == 7 and "RuntimeError: boom" in snap["prearm_failures"][0]


# -- scenario expectations ----------------------------------------------------------------

_SCN = """description: short
config: {sim}
io: direct
plant: {{weight: "41500 lb", start: at_height}}
duration: "2 s"
timeline:
  - {{at: "0 s", do: mode, value: type1}}
  - {{at: "0.1 s", do: arm}}
  - {{at: "0.3 s", do: step, value: "0.05 in"}}
  - {{at: "1.5 s", do: disarm}}
expect:
{expect}"""


def _scenario(tmp: Path, expect: str) -> Path:
    p = tmp / "s.yaml"
    p.write_text(_SCN.format(sim=SIM, expect=expect))
    return p


def test_scenario_expectations_are_checked(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    ok = _scenario(tmp_path, "  final_state: disarmed\n  no_trips: true\n")
    code, out, err = _main(capsys, "scenario", "run", str(ok), "--out", str(tmp_path / "a"))
    assert code == 0, err
    assert "expectations: all 2 met" in out
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["expect"] == {"checked": 2, "failed": []}
    assert summary["metrics"]["armed_time_s"] == pytest.approx(1.4, abs=0.02)
    bad = _scenario(
        tmp_path, '  final_state: armed\n  trips_include: [estop]\n  true_height_max: "-1 in"\n'
    )
    code, _, err = _main(capsys, "scenario", "run", str(bad), "--out", str(tmp_path / "b"))
    assert code == 1
    failed = [ln for ln in err.splitlines() if "expectation failed" in ln]
    assert len(failed) == 3, err
    assert any("final_state: wanted armed, ended disarmed" in ln for ln in failed)
    assert any("trips_include: estop never tripped" in ln for ln in failed)
    assert any("true_height_max: reached" in ln for ln in failed)


@pytest.mark.parametrize(
    ("expect", "says"),
    [
        ("  final_stat: disarmed\n", "expect.final_stat: unknown expectation"),
        ("  final_state: landed\n", "not a state"),
        ("  trip: no_such_row\n", "unknown interlock"),
        ('  true_height_max: "0.3"\n', "that is a plain number, this wants a length"),
        ("  true_height_max: 0.3\n", "a bare number has no unit"),
        ('  trip: estop\n  within: "0.1 s"\n', "stimulus and within go together"),
        ('  stimulus: "1 s"\n  within: "0.1 s"\n', "needs expect.trip"),
        ("  refused: [fly]\n", "must be a list of timeline actions"),
    ],
)
def test_a_malformed_expectation_is_refused_before_the_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, expect: str, says: str
) -> None:
    p = _scenario(tmp_path, expect)
    code, _, err = _main(capsys, "scenario", "run", str(p), "--out", str(tmp_path / "o"))
    assert code == 2
    line = _one_line(err)
    assert says in line and "s.yaml:" in line, line
    assert not (tmp_path / "o").exists()  # nothing ran


# -- reports ------------------------------------------------------------------------------


def test_armed_time_and_steps_only_while_controlling() -> None:
    from airspring_rt.app.analysis import armed_time_s
    from airspring_rt.app.report import analyse

    t = np.arange(0.0, 20.0, 0.004)
    t = np.concatenate([t[:2000], t[2000:] + 0.6])  # a 0.6 s gap (a stall) at 8 s
    armed = (t >= 1.0) & (t < 15.0)
    assert armed_time_s(t, armed) == pytest.approx(14.0 - 0.6, abs=0.01)
    h0 = 0.18415
    tgt = np.where(t >= 3.0, h0 + 0.00254, h0)
    tgt = np.where(t >= 16.0, h0 + 0.00508, tgt)  # a step while disarmed
    fault = (t >= 16.0).astype(float)
    cols = {
        "t_s": t, "height_m": tgt.copy(), "height_target_m": tgt, "height_command_m": tgt,
        "height_error_m": np.zeros_like(t), "pressure_gauge_pa": np.full_like(t, 5e5),
        "exec_ns": np.full_like(t, 1e5), "armed": armed.astype(float), "fault": fault,
        "mode_code": np.full_like(t, 2.0),
    }  # fmt: skip
    out = analyse(cols, [], h0)
    assert [round(s["t_step_s"], 3) for s in out["steps"]] == [3.0]
    assert out["steps_skipped"][0]["why"] == "not controlling"


def test_report_takes_a_directory_and_several_files(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    run = tmp_path / "run"
    scn = _scenario(tmp_path, "  final_state: disarmed\n")
    code, _, err = _main(capsys, "scenario", "run", str(scn), "--out", str(run), "--quiet")
    assert code == 0, err
    recs = tmp_path / "recs"
    recs.mkdir()
    for name in ("a.mcap", "b.mcap"):
        shutil.copy(run / "run.mcap", recs / name)
    code, out, err = _main(capsys, "report", str(recs), "--no-plot")
    assert code == 0, err
    assert out.count("cycles over") == 2
    # names carry the unit of the value printed; steps show the overshoot on the truth too
    assert "max_abs_height_error_in" in out and "max_pressure_gauge_psig" in out
    assert "_m " not in out and "exec_p99_us" in out
    assert "plant truth" in out and "trips: none" in out
    code, out, _ = _main(capsys, "report", str(recs / "a.mcap"), str(recs / "b.mcap"))
    assert code == 0 and (recs / "a.png").stat().st_size > 10_000 and (recs / "b.png").is_file()
    code, _, err = _main(capsys, "report", str(tmp_path / "missing"))
    assert code == 2 and "no such file or directory" in _one_line(err)  # a bad argument
    (tmp_path / "not.mcap").write_text("not a recording\n")
    code, _, err = _main(capsys, "report", str(tmp_path / "not.mcap"))
    assert code == 2 and "not a readable recording" in _one_line(err), err
    code, out, _ = _main(capsys, "report", "--units", "si", "--no-plot", str(recs / "a.mcap"))
    assert code == 0 and "max_abs_height_error_mm" in out and "_in " not in out  # --units


# -- against a real daemon ----------------------------------------------------------------


class _Daemon:
    def __init__(self, tmp: Path) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            self.port = int(s.getsockname()[1])
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            self.live_port = int(s.getsockname()[1])
        self.config = tmp / "stand.yaml"
        self.config.write_text(
            f'base: {TEST_HOST}\ndaemon:\n  mavlink:\n    address: "127.0.0.1:{self.port}"\n'
        )
        self.tmp = tmp
        self.log = tmp / "airspringd.log"
        with self.log.open("w") as log:  # a file, not a pipe nobody drains
            self.proc = subprocess.Popen(
                [str(BIN / "airspringd"), "--config", str(self.config), "--no-record",
                 "--live-view", str(self.live_port)],
                stdout=subprocess.DEVNULL, stderr=log, text=True, cwd=tmp,
            )  # fmt: skip

    def ctl(
        self, *args: str, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        e = {**os.environ, "AIRSPRING_CONFIG": str(self.config), **(env or {})}
        return subprocess.run(
            [str(BIN / "airspringctl"), *args], capture_output=True, text=True, timeout=30,
            check=False, env=e, cwd=self.tmp,
        )  # fmt: skip

    def status(self) -> dict[str, object]:
        r = self.ctl("status", "--json")
        assert r.returncode == 0, r.stderr
        out: dict[str, object] = json.loads(r.stdout)
        return out


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Daemon]:
    d = _Daemon(tmp_path_factory.mktemp("console"))
    deadline = time.monotonic() + 30
    while True:
        assert d.proc.poll() is None, d.log.read_text()[-2000:]
        if d.ctl("status", "--json").returncode == 0:
            break
        assert time.monotonic() < deadline, "airspringd did not answer"
        time.sleep(0.3)
    yield d
    d.proc.send_signal(signal.SIGTERM)
    try:
        d.proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        d.proc.kill()
        d.proc.wait()


def test_status_explains_and_refusals_arrive_whole(daemon: _Daemon) -> None:
    """Press the E-stop and breach the zone: status names the trip with its reason, values
    and clear rule, lists every failing pre-arm check (the zone refuses arming whatever the
    pressure; it trips only above 20 psig, which a vented spring may already be below), says
    why the exciter is not permitted and shows the simulator's inputs; a refused arm prints
    every check whole."""
    assert daemon.ctl("sim", "input", "estop", "pressed").returncode == 0
    assert daemon.ctl("sim", "input", "personnel_zone", "breached").returncode == 0
    assert daemon.ctl("sim", "fault", "leak", "2e-4 in^2/s").returncode == 0
    deadline = time.monotonic() + 60  # generous: a loaded CI machine
    st = daemon.status()
    while "estop" not in {t["name"] for t in st["trips_active"]}:  # type: ignore[attr-defined]
        assert time.monotonic() < deadline, st
        time.sleep(0.3)
        st = daemon.status()
    trips = {t["name"]: t for t in st["trips_active"]}  # type: ignore[attr-defined, index]
    assert "E-stop" in trips["estop"]["reason"] and trips["estop"]["clear_text"]
    assert "psig" in trips["estop"]["tripped_detail"]
    why = st["ready_to_arm"]["why_not"]  # type: ignore[index]
    assert any(w.startswith("estop:") for w in why) and any("personnel_zone" in w for w in why)
    assert st["exciter"]["permitted_now"] is False and st["exciter"]["why_not"]  # type: ignore[index]
    assert st["sim"]["faults"]["leak"] == pytest.approx(2e-4 * IN_M**2)  # type: ignore[index]
    assert st["sim"]["inputs"] == {"estop_ok": False, "zone_clear": False}  # type: ignore[index]
    assert st["messages"] and st["loop"]["cycles"] > 0  # type: ignore[index]
    assert "values" in st and "sensors" in st  # the ground station's telemetry too
    r = daemon.ctl("arm")
    assert r.returncode == 1
    assert "..." not in r.stderr
    listed = [ln for ln in r.stderr.splitlines() if ln.startswith("  - ")]
    assert any("estop:" in ln for ln in listed) and any("personnel_zone:" in ln for ln in listed)
    assert any("psig" in ln for ln in listed)  # the values, not cut
    table = daemon.ctl("status").stdout
    assert "trip       estop (vent)" in table and "NOT ready" in table
    assert "E-stop PRESSED" in table and "leak 0.0002 in^2/s" in table
    pers = st["personnel"]  # type: ignore[index]
    assert set(pers) == {"pressure_unproven", "pressure_bound_pa", "personnel_pressure_pa"}
    p_now = st["measurements"]["pressure_gauge_pa"]  # type: ignore[index]
    keep_out = bool(pers["pressure_unproven"]) or p_now > pers["personnel_pressure_pa"]
    assert ("KEEP OUT" in table) == keep_out and "people     " in table, table
    r = daemon.ctl("checks")
    assert r.returncode == 1 and "pre-arm    FAIL estop:" in r.stdout
    r = daemon.ctl("watch", "--count", "2", "--interval", "0.2")
    assert r.returncode == 0 and r.stdout.count("height err") == 2 and "window ±" in r.stdout


def test_names_values_and_stands_are_checked_against_the_daemon(daemon: _Daemon) -> None:
    r = daemon.ctl("params", "get", "NO_SUCH_PARAM")
    assert r.returncode == 2 and "unknown parameter 'NO_SUCH_PARAM'; known: CTL_" in r.stderr
    r = daemon.ctl("params", "set", "A_NAME_LONGER_THAN_16", "1")
    assert r.returncode == 2 and "at most 16" in _one_line(r.stderr)
    r = daemon.ctl("params", "set", "CTL_G0_SCALE", "50")
    assert r.returncode == 1 and " = " not in r.stdout
    assert "refused" in r.stderr and "CTL_G0_SCALE stays 1" in r.stderr
    other = daemon.tmp / "other.yaml"
    other.write_text(f"base: {daemon.config}\nstand_id: another-stand\n")
    r = daemon.ctl("--config", str(other), "status")
    assert daemon.proc.poll() is None, daemon.log.read_text()[-3000:]
    assert r.returncode == 2 and "runs stand 'langley-sim'" in _one_line(r.stderr)
    # a second daemon on the same port names the address and the key
    r2 = subprocess.run(
        [str(BIN / "airspringd"), "--config", str(daemon.config), "--no-record"],
        capture_output=True, text=True, timeout=60, check=False, cwd=daemon.tmp,
    )  # fmt: skip
    assert r2.returncode == 2
    last = r2.stderr.strip().splitlines()[-1]
    assert "daemon.mavlink.address" in last and f"127.0.0.1:{daemon.port}" in last
    assert "already in use" in last and "Traceback" not in r2.stderr


def test_live_view_publishes_the_recording_topics(daemon: _Daemon) -> None:
    """A Foxglove WebSocket client (websockets, the SDK's subprotocol) sees the recording's
    topics and schemas advertised, subscribes to the cycle topic and decodes the messages."""
    import asyncio
    import struct

    import websockets

    from airspring_rt.app.lockstep import _report_schema

    layout = (ROOT / "docs" / "foxglove-layout.json").read_text()

    async def session() -> tuple[dict[str, dict[str, object]], list[dict[str, object]]]:
        url = f"ws://127.0.0.1:{daemon.live_port}"
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:  # type: ignore[list-item]
            chans: dict[str, dict[str, object]] = {}
            while len(chans) < 3:
                m = json.loads(await asyncio.wait_for(ws.recv(), 20))
                if m["op"] == "advertise":
                    chans.update({c["topic"]: c for c in m["channels"]})
            sub = [{"id": 5, "channelId": chans["/airspring/cycle"]["id"]}]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": sub}))
            got: list[dict[str, object]] = []
            while len(got) < 5:
                data = await asyncio.wait_for(ws.recv(), 20)
                if isinstance(data, bytes) and data[0] == 1:
                    _op, sub_id, _t = struct.unpack_from("<BIQ", data)
                    assert sub_id == 5
                    got.append(json.loads(data[13:]))
            return chans, got

    chans, msgs = asyncio.run(session())
    assert {"/airspring/cycle", "/airspring/events", "/log"} <= set(chans)
    cyc = chans["/airspring/cycle"]
    assert cyc["schemaName"] == "airspring.CycleReport" and cyc["encoding"] == "json"
    assert json.loads(str(cyc["schema"])) == _report_schema()  # the recording's schema
    assert "/airspring/cycle" in layout
    for m in msgs:
        assert m["state"] in ("disarmed", "armed", "fault") and isinstance(m["t_ns"], int)
        assert isinstance(m["height_m"], float)
    t = [int(m["t_ns"]) for m in msgs]  # type: ignore[call-overload]
    assert t == sorted(t) and min(b - a for a, b in itertools.pairwise(t)) >= 19_000_000


def test_an_installed_stand_config_wins_over_the_repository_simulator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`make install` leaves both /opt/airspring-rt/config/sim.yaml and
    /etc/airspring-rt/stand.yaml: bare commands on the stand must talk to the stand."""
    from airspring_rt.app import cli

    stand = tmp_path / "stand.yaml"
    monkeypatch.setattr(cli, "STAND_CONFIG", stand)
    assert cli.default_config() == cli.REPO_CONFIG  # a development checkout: the simulator
    stand.write_text("base: langley.yaml\n")
    assert cli.default_config() == stand


def test_a_status_too_large_for_one_text_is_shortened_never_cut() -> None:
    """Every row tripped with long values: the status still parses (a cut text read as an
    unreachable daemon, exit 3); what was left out is named."""
    from airspring_rt.app.status import fit_status

    trip = {
        "name": "x", "action": "vent", "reason": "r" * 200, "clear_text": "c" * 200,
        "values_now": [[f"value_{k}", 1.0] for k in range(12)], "condition_holds": True,
    }  # fmt: skip
    st = {
        "stand_id": "s", "state": "fault", "mode": "type1", "fault_cause": ["x: vent"],
        "trips_active": [dict(trip, name=f"row_{k}") for k in range(30)], "trips_latched": [],
        "messages": [{"kind": "trip", "detail": "d" * 300}] * 12,
        "ready_to_arm": {"ready": False, "why_not": ["a: " + "w" * 300] * 20},
    }  # fmt: skip
    assert len(json.dumps(st)) > 12_800
    text = fit_status(st, "STATUS ", 12_799)
    assert text.startswith("STATUS ") and len(text) <= 12_799
    got = json.loads(text.removeprefix("STATUS "))
    assert got["shortened"] and got["state"] == "fault"
    assert [t["name"] for t in got["trips_active"]] == [f"row_{k}" for k in range(30)]
    small = {"state": "disarmed", "trips_active": []}
    assert json.loads(fit_status(small, "STATUS ", 12_799)[7:]) == small  # untouched
