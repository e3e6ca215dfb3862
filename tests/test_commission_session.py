"""Identification over a whole session of the daemon's programmes (issue 13, G13-2), and
``airspringctl commission build`` over their result directories (G13-1).

The programmes run through the daemon's own :class:`~airspring_rt.app.programme_host.ProgrammeHost`
(its requests, its report path, its result worker and files), fed in lockstep by the
simulated stand of a ``--perturb 4`` stand (true plant off the config by up to ±15 %): the
same code path as ``airspringctl commission run`` on ``airspringd``, in virtual time.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from airspring_rt.app.commission import Harness, weight_operator
from airspring_rt.app.commission_cli import _stand_file
from airspring_rt.app.config_loader import load_config
from airspring_rt.app.programme_host import ProgrammeHost
from airspring_rt.commands import Command
from airspring_rt.config import LB_N, StandConfig
from drivers.recorder import McapRecorder, read_messages
from sim_plant.true_plant import perturbed_overrides

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "config" / "sim.yaml"
WEIGHT_N = 41_500 * LB_N
WEIGHTS = [w * LB_N for w in (41_500.0, 50_000.0, 58_000.0, 66_000.0)]


class _Log:
    def info(self, *a: Any, **k: Any) -> None:
        pass

    warning = info


class HostSession:
    """The daemon's programme host on a lockstep harness: the host's commands go into the
    next cycle, every report goes to ``host.on_report`` (as :meth:`Daemon.subscribe` does)."""

    def __init__(self, cfg: StandConfig, root: Path, recorder: Any = None) -> None:
        self.h = Harness(cfg, WEIGHT_N, recorder=recorder)
        self.host = ProgrammeHost(lambda: cfg, self._send, lambda: root, _Log())
        self.h.observers.append(lambda hh, r: self.host.on_report(r))
        self.h.arm()

    def _send(self, c: Command) -> bool:
        self.h._queue.append(c)
        return True

    def run(self, name: str, args: list[float] | None = None, max_s: float = 400.0,
            operator: Any = weight_operator) -> dict[str, Any]:  # fmt: skip
        ok, why = self.host.request("start", name, args or [])
        assert ok, why
        t_end = self.h.t_ns + round(max_s * 1e9)
        while self.host.runner.active is not None:
            self.h.cycle_once()
            prog = self.host.runner.active
            if prog is not None and prog.prompt is not None:
                v = operator(self.h, prog)
                if v is not None:
                    assert self.host.request("input", "", [v])[0]
            assert self.h.t_ns < t_end, name
        self.h.run_for(0.5)  # the restore commands
        self.host.wait_idle(120.0)
        res = self.host.result
        assert res is not None and res["state"] == "written", res
        out: dict[str, Any] = json.loads((Path(res["dir"]) / "summary.json").read_text())
        out["_dir"] = res["dir"]
        return out


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    """One session, in an order that exercises every prerequisite: valve_gain before and
    after bleed_nozzle, area_slope before effective_area."""
    d = tmp_path_factory.mktemp("session")
    cfg = load_config(_stand_file(SIM, d, perturbed_overrides(load_config(SIM), 4)))
    rec = McapRecorder(d / "recording.mcap", flush_interval_s=None, fsync=False)
    s = HostSession(cfg, d / "programmes", rec)  # the recording the daemon would make
    got: dict[str, Any] = {"cfg": cfg}
    got["valve_first"] = s.run("valve_gain")
    got["slope"] = s.run("area_slope", [WEIGHT_N])
    got["nozzle"] = s.run("bleed_nozzle")
    got["valve"] = s.run("valve_gain")
    got["bounce"] = s.run("sealed_bounce", [WEIGHT_N, 0.0, 12.0])
    got["step0"] = s.run("step_type0")
    got["step1"] = s.run("step_type1")
    got["area"] = s.run("effective_area", WEIGHTS)
    rec.close()
    return got, d


def test_valve_gain_before_bleed_nozzle_names_the_missing_prerequisite(
    session: tuple[dict[str, Any], Path],
) -> None:
    s = session[0]["valve_first"]
    assert s["status"] == "done"
    assert "supply.valve.flow_capacity" not in s["fits"]
    assert "needs bleed_nozzle first" in s["fit_failures"]["valve_gain"]
    assert "supply.valve.actuator_time_constant" in s["fits"]  # the lag needs nothing else


def test_valve_gain_after_bleed_nozzle_reports_the_capacity(
    session: tuple[dict[str, Any], Path],
) -> None:
    got, _ = session
    s = got["valve"]
    cap = s["fits"]["supply.valve.flow_capacity"]
    cfg = got["cfg"]
    true = cfg.sim.true_plant
    v_ratio = cfg.spring.volume_design_m3 / true.spring.volume_design_m3
    truth = true.supply.valve.flow_capacity_kg_s * v_ratio  # referred to the configured V_H
    assert cap["value"] == pytest.approx(truth, rel=0.03), (cap, truth)
    assert abs(cap["value"] - truth) <= cap["u95"] * 1.5
    assert cap["config"] == cfg.supply.valve.flow_capacity_kg_s
    assert "valve_gain" not in s["fit_failures"]
    assert "bleed.nozzle_coefficient" in s["session_fits"]  # K_N, the prerequisite it used
    assert s["session_programmes"] == ["area_slope", "bleed_nozzle", "valve_gain"]


def test_area_slope_without_an_offset_says_it_assumed_zero(
    session: tuple[dict[str, Any], Path],
) -> None:
    s = session[0]["slope"]
    assert "spring.area_slope" in s["fits"]
    assert "pressure offset assumed 0" in s["fit_caveats"]["spring.area_slope"]
    assert "assumed 0" in s["fits"]["spring.area_slope"]["note"]
    # after effective_area the session's l is refitted with the measured offset
    after = session[0]["area"]
    assert "spring.area_slope" in after["session_fits"]
    assert "assumed" not in after["session_fits"]["spring.area_slope"]["note"]
    assert "pressure_offset" in after["fits"]


@pytest.mark.parametrize(("key", "target"), [
    ("step0", "type0_damping_0.6_0.8"), ("step1", "type1_overshoot_below_2pct")])  # fmt: skip
def test_step_programmes_report_overshoot_damping_settling(
    session: tuple[dict[str, Any], Path], key: str, target: str
) -> None:
    s = session[0][key]
    mode = "type0" if key == "step0" else "type1"
    f = s["fits"]
    zeta = f[f"step_{mode}.damping_ratio"]
    # U95 widened by the residuals' correlation (the third-order model's misfit): wide
    assert 0.2 < zeta["value"] < 1.5 and 0 < zeta["u95"] < 1.0, zeta
    assert zeta["target"] == target and isinstance(zeta["meets"], bool)
    assert 0.0 <= f[f"step_{mode}.overshoot"]["value"] < 0.3
    assert 0.0 < f[f"step_{mode}.settling_5pct"]["value"] < 8.0
    assert not s["fit_failures"]


# -- commission build (G13-1) -------------------------------------------------------------------

TOLERANCE = {
    "spring.effective_area": 0.03,
    "spring.area_slope": 0.03,
    "bleed.nozzle_coefficient": 0.03,
    "spring.sidewall_damping": 0.10,
    "supply.valve.flow_capacity": 0.10,
}


@pytest.fixture(scope="module")
def built(session: tuple[dict[str, Any], Path], tmp_path_factory: pytest.TempPathFactory
          ) -> tuple[int, Path, str]:  # fmt: skip
    from airspring_rt.app.cli import main

    _, d = session
    out = tmp_path_factory.mktemp("built")
    code = main(["commission", "build", "--from", str(d / "programmes"), "--out", str(out),
                 "--recording", str(d / "recording.mcap"), "--quiet"])  # fmt: skip
    return code, out, (out / "calibrated.yaml").read_text()


def test_build_writes_an_overlay_that_recovers_the_true_stand(
    session: tuple[dict[str, Any], Path], built: tuple[int, Path, str]
) -> None:
    from airspring_rt.app.commission import config_value, truth_values

    got, _ = session
    code, out, text = built
    assert code == 0
    cfg = got["cfg"]
    assert "base: ../" in text and text.splitlines()[5].endswith("stand.yaml")
    assert "never applied automatically" in text
    cal = load_config(out / "calibrated.yaml")  # the loader accepts it, base and all
    truth = truth_values(cfg, cfg.sim.true_plant, WEIGHT_N)
    for key, tol in TOLERANCE.items():
        leaf = key.rpartition(".")[2]
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(leaf + ":"))
        assert "±" in line and "95 %" in line and "UTC (t = " in line, line
        assert config_value(cal, key) == pytest.approx(truth[key], rel=tol), key
    assert cal.spring.volume_design_m3 == cfg.spring.volume_design_m3  # not identifiable
    assert cal.control == cfg.control


def test_build_report_figures_and_raw_data(built: tuple[int, Path, str]) -> None:
    _, out, _ = built
    md = (out / "report.md").read_text()
    for needle in ("built from 7 programme results", "## Identified constants",
                   "## Re-tuned gains", "## Design checks on the calibrated config",
                   "## Step identification", "| stand config |", "`step_type0.damping_ratio`",
                   "run `step_type0` and `step_type1` again"):  # fmt: skip
        assert needle in md, needle
    assert "truth (sim)" not in md  # a live stand has no truth column
    assert "**+" in md or "**-" in md  # a value that moved beyond 2 % is called out
    assert "Assumed by the fits" not in md  # l used the measured offset
    assert "Fits that failed" not in md
    used = sorted(p.name.split("-", 2)[2] for p in (out / "results").iterdir())
    assert used == sorted(["area_slope", "bleed_nozzle", "valve_gain", "sealed_bounce",
                           "step_type0", "step_type1", "effective_area"])  # fmt: skip
    pytest.importorskip("matplotlib")
    for f in ("figure7.png", "figure8.png", "figure9.png", "figure10.png"):
        assert (out / f).stat().st_size > 5000, f


def test_build_from_a_partial_session_names_what_is_missing(
    session: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    """Only the first valve_gain and an aborted copy of the area test: the valve capacity is
    named as needing bleed_nozzle, the abort is reported, exit 1."""
    from airspring_rt.app.cli import main

    got, _ = session
    first = Path(got["valve_first"]["_dir"])
    area = Path(got["area"]["_dir"])
    aborted = tmp_path / "in" / "zz-effective_area"
    shutil.copytree(area, aborted)
    s = json.loads((aborted / "summary.json").read_text())
    s.update(status="aborted", reason="interlock trip (vent): height_sensor")
    (aborted / "summary.json").write_text(json.dumps(s))
    out = tmp_path / "out"
    assert main(["commission", "build", "--from", str(first), str(tmp_path / "in"),
                 "--out", str(out), "--quiet"]) == 1  # fmt: skip
    md = (out / "report.md").read_text()
    assert "valve_gain: needs bleed_nozzle first" in md
    assert "**ABORTED:** effective_area: interlock trip (vent): height_sensor" in md
    text = (out / "calibrated.yaml").read_text()
    assert "actuator_time_constant:" in text and "flow_capacity:" not in text


def test_build_refuses_bad_input(session: tuple[dict[str, Any], Path], tmp_path: Path) -> None:
    from airspring_rt.app.cli import main

    _, d = session
    out = str(tmp_path / "out")
    assert main(["commission", "build", "--from", str(tmp_path / "nonesuch"), "--out", out]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["commission", "build", "--from", str(tmp_path / "empty"), "--out", out]) == 2
    assert (
        main(
            [
                "commission",
                "build",
                "--from",
                str(d / "programmes"),
                "--out",
                out,
                "--stand",
                str(ROOT / "config" / "langley.yaml"),
            ]
        )
        == 2
    )  # another stand
    assert main(["commission", "build", "--from", str(d / "programmes"), "--out", out,
                 "--recording", str(tmp_path / "nonesuch.mcap")]) == 2  # fmt: skip
    with pytest.raises(SystemExit):
        main(["commission", "build", "--out", out])  # --from is required


def test_build_after_checks_the_overlay_against_the_design_targets(
    session: tuple[dict[str, Any], Path], built: tuple[int, Path, str], tmp_path: Path
) -> None:
    """The operator loads the overlay, runs the two steps again on the daemon, and builds
    with ``--after``: the overlay's steps meet the targets the stand config missed."""
    from airspring_rt.app.cli import main

    _, d = session
    _, out, _ = built
    cal = load_config(out / "calibrated.yaml")
    s = HostSession(cal, tmp_path / "after")
    s.run("step_type0")
    s.run("step_type1")
    out2 = tmp_path / "out"
    assert main(["commission", "build", "--from", str(d / "programmes"), "--out", str(out2),
                 "--after", str(tmp_path / "after"), "--quiet"]) == 0  # fmt: skip
    summary = json.loads((out2 / "summary.json").read_text())
    steps = summary["steps"]
    assert all(steps["calibrated overlay"]["meets"].values()), steps
    assert not all(steps["stand config"]["meets"].values()), steps
    assert "| calibrated overlay |" in (out2 / "report.md").read_text()
    assert len(list((out2 / "results" / "after").iterdir())) == 2


def test_drain_method_runs_on_the_daemon_host(tmp_path: Path) -> None:
    """G13-3: effective_area_drain is a daemon programme (``commission run
    effective_area_drain --rate '300 lb/s' --duration '15 s'``) and its fit is identified:
    A_H within 3 % and its U95 of the true 625.4 in² where the config says 552."""
    from airspring_rt.app.commission import drain_operator
    from airspring_rt.app.commission_cli import _rate

    cfg = load_config(_stand_file(SIM, tmp_path, perturbed_overrides(load_config(SIM), 4)))
    rate = _rate("300 lb/s", "--rate")
    assert rate == pytest.approx(300 * LB_N, rel=1e-3)
    s = HostSession(cfg, tmp_path / "programmes")
    got = s.run("effective_area_drain", [rate, 15.0], operator=drain_operator)
    assert got["status"] == "done", got["reason"]
    a = got["fits"]["spring.effective_area"]
    truth = cfg.sim.true_plant.spring.effective_area_m2
    assert a["test"] == "effective_area_drain"
    assert abs(a["value"] - truth) <= a["u95"] and a["value"] == pytest.approx(truth, rel=0.03)
    assert not got["fit_failures"]
    assert "give the drain rate" in str(s.host.request("start", "effective_area_drain", [])[1])


def test_build_cuts_each_programmes_span_out_of_the_recording(
    session: tuple[dict[str, Any], Path], built: tuple[int, Path, str], tmp_path: Path
) -> None:
    """commissioning.mcap: each used programme's cycle reports from start to end and a start
    and an end event each; a recording of another run holds none of them and the report says
    so."""
    from airspring_rt.app.cli import main

    got, d = session
    _, out, _ = built
    topics: dict[str, int] = {}
    kinds: list[str] = []
    for topic, _, data in read_messages(out / "commissioning.mcap"):
        topics[topic] = topics.get(topic, 0) + 1
        if topic == "/commission/programme":
            kinds.append(f"{data['programme']}:{data['kind']}")
    used = ("slope", "nozzle", "valve", "bounce", "step0", "step1", "area")
    want = sum(round((got[k]["end_t_s"] - got[k]["start_t_s"]) / 0.004) + 1 for k in used)
    assert topics["/airspring/cycle"] == want, (topics, want)
    assert len(kinds) == 14 and "effective_area:start" in kinds and "valve_gain:done" in kinds
    md = (out / "report.md").read_text()
    assert "`commissioning.mcap`: each programme's span" in md and "Not in the recording" not in md
    # another run's recording (same stand, same clock origin): no span matches
    other = tmp_path / "other.mcap"
    rec = McapRecorder(other, flush_interval_s=None, fsync=False)
    h = Harness(got["cfg"], 30_000 * LB_N, recorder=rec)
    h.run_for(30.0)
    rec.close()
    out2 = tmp_path / "out"
    assert main(["commission", "build", "--from", str(d / "programmes"), "--out", str(out2),
                 "--recording", str(other), "--quiet"]) == 0  # fmt: skip
    assert "**Not in the recording given:**" in (out2 / "report.md").read_text()
