"""Issue 11, F: one clock in the recordings (wall-clock epoch ns as every topic's log time, the
monotonic stamp kept in the payload), the resolved configuration beside each source file, and a
parameter change recorded as its own event with old and new values. The daemon runs in this
process (its loop in a process of its own), driven through its report-subscriber hook."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

from airspring_rt.app import daemon as daemon_mod
from airspring_rt.app.config_loader import load_config
from airspring_rt.cycle import CycleReport
from drivers.recorder import read_messages
from tests.conftest import ROOT
from tests.test_daemon import BIN, _free_port, _write_config


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Any:
        return lambda event, **kw: self.events.append((level, event, kw))


def test_one_wall_clock_resolved_config_and_parameter_events(tmp_path: Path) -> None:
    overlay = _write_config(  # a loaded test host must not trip loop_overrun: not the point here
        tmp_path,
        _free_port(),
        '  record:\n    flush_interval: "50 ms"\nsafety:\n  stall: "10 s"\n'
        "  overrun_fraction: 1.0\n  overrun_factor: 10.0\n",
    )
    rec_dir = tmp_path / "runs"
    log = _Log()
    dmn = daemon_mod.Daemon(
        load_config(overlay), overlay, record_dir=rec_dir, log=log, duration_s=4.0
    )
    seen: list[int] = []

    def on_report(r: CycleReport, late_ns: int) -> None:
        seen.append(r.seq)
        if len(seen) == 100:  # from the I/O process, as a programme would
            assert r.state.value == "disarmed", r.trips
            assert dmn.params.try_set("CTL_G0_SCALE", 0.5)[0]  # as a PARAM_SET does

    dmn.subscribe(on_report)
    wall0 = time.time_ns()
    assert dmn.run() == 0
    wall1 = time.time_ns()
    assert len(seen) > 200 and seen[:3] == [1, 2, 3]
    (f,) = rec_dir.glob("*.mcap")
    msgs = list(read_messages(f))
    topics = {m.topic for m in msgs}
    assert {"/airspring/cycle", "/airspring/events", "/log", "/airspring/config"} <= topics
    for m in msgs:  # every topic on the wall clock: one file spans seconds, not 57 years
        assert wall0 - 10**9 <= m.log_time_ns <= wall1 + 10**9, (m.topic, m.log_time_ns)
    cyc = [m for m in msgs if m.topic == "/airspring/cycle"]
    offsets = {m.log_time_ns - m.message["t_ns"] for m in cyc}
    assert len(offsets) == 1  # the monotonic t_ns kept in the payload, one offset per run

    (cfg_msg,) = [m.message for m in msgs if m.topic == "/airspring/config"]
    files = json.loads(cfg_msg["files"])
    assert [Path(x["path"]).name for x in files] == [
        "stand.yaml", "test-host.yaml", "sim.yaml", "langley.yaml",
    ]  # fmt: skip
    assert files[2]["text"] == (ROOT / "config" / "sim.yaml").read_text()
    resolved = {row["key"]: row for row in json.loads(cfg_msg["resolved"])}
    assert resolved["control.loop_rate"]["unit"] == "Hz"
    assert resolved["control.g0_scale"]["value"] == 1.0  # the config in force at the file's start

    events = [m.message for m in msgs if m.topic == "/airspring/events"]
    param = [e for e in events if e["kind"] == "param"]
    assert len(param) == 1 and param[0]["name"] == "CTL_G0_SCALE"
    assert param[0]["detail"] == "control.g0_scale: 1.0 -> 0.5"
    assert any(e["kind"] == "applied" for e in events)  # swapped in by the loop
    assert not [e for e in events if e["kind"] == "command"]  # no spurious "mode accepted"
    # report and plot put the run on the wall clock: the cycle's log time minus its t_ns
    # (this read 1970 while report took the offset from /log, now on the wall clock too)
    from airspring_rt.app.report import columns_from_mcap

    cols, _ = columns_from_mcap(f)
    start_wall_s = cols["t_s"][0] + float(cols["wall_offset_s"][0])
    assert wall0 * 1e-9 - 10 <= start_wall_s <= wall1 * 1e-9 + 10
    r = subprocess.run(
        [str(BIN / "airspringctl"), "report", str(f)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert time.strftime("from %Y-%m-%d", time.gmtime(wall0 * 1e-9)) in r.stdout, r.stdout
    # the new cycle took over the numbering: one unbroken sequence across the swap
    assert seen == list(range(1, len(seen) + 1)), "seq restarted or skipped at the swap"
