"""Identification over a whole session of the daemon's programmes (issue 13, G13-2), and
``airspringctl commission build`` over their result directories (G13-1).

The programmes run through the daemon's own :class:`~airspring_rt.app.programme_host.ProgrammeHost`
(its requests, its report path, its result worker and files), fed in lockstep by the
simulated stand of a ``--perturb 4`` stand (true plant off the config by up to ±15 %): the
same code path as ``airspringctl commission run`` on ``airspringd``, in virtual time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from airspring_rt.app.commission import Harness, weight_operator
from airspring_rt.app.commission_cli import _stand_file
from airspring_rt.app.config_loader import load_config
from airspring_rt.app.programme_host import ProgrammeHost
from airspring_rt.commands import Command
from airspring_rt.config import LB_N, StandConfig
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

    def __init__(self, cfg: StandConfig, root: Path) -> None:
        self.h = Harness(cfg, WEIGHT_N)
        self.host = ProgrammeHost(lambda: cfg, self._send, lambda: root, _Log())
        self.h.observers.append(lambda hh, r: self.host.on_report(r))
        self.h.arm()

    def _send(self, c: Command) -> bool:
        self.h._queue.append(c)
        return True

    def run(self, name: str, args: list[float] | None = None, max_s: float = 400.0
            ) -> dict[str, Any]:  # fmt: skip
        ok, why = self.host.request("start", name, args or [])
        assert ok, why
        t_end = self.h.t_ns + round(max_s * 1e9)
        while self.host.runner.active is not None:
            self.h.cycle_once()
            prog = self.host.runner.active
            if prog is not None and prog.prompt is not None:
                v = weight_operator(self.h, prog)
                if v is not None:
                    assert self.host.request("input", "", [v])[0]
            assert self.h.t_ns < t_end, name
        self.h.run_for(0.5)  # the restore commands
        self.host.wait_idle(120.0)
        res = self.host.result
        assert res is not None and res["state"] == "written", res
        out: dict[str, Any] = json.loads((Path(res["dir"]) / "summary.json").read_text())
        return out


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    """One session, in an order that exercises every prerequisite: valve_gain before and
    after bleed_nozzle, area_slope before effective_area."""
    d = tmp_path_factory.mktemp("session")
    cfg = load_config(_stand_file(SIM, d, perturbed_overrides(load_config(SIM), 4)))
    s = HostSession(cfg, d / "programmes")
    got: dict[str, Any] = {"cfg": cfg}
    got["valve_first"] = s.run("valve_gain")
    got["slope"] = s.run("area_slope", [WEIGHT_N])
    got["nozzle"] = s.run("bleed_nozzle")
    got["valve"] = s.run("valve_gain")
    got["bounce"] = s.run("sealed_bounce", [WEIGHT_N, 0.0, 12.0])
    got["step0"] = s.run("step_type0")
    got["step1"] = s.run("step_type1")
    got["area"] = s.run("effective_area", WEIGHTS)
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
