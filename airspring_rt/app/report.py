"""``airspringctl report``, the run plot and the scenario's summary.

A run directory holds ``summary.json``, ``run.mcap`` and ``plot.png``. ``report`` reads the
MCAP file (complete or crashed: the recorder's reader falls back to the stream reader), prints
the metrics, estimates the free-decay frequency and damping when the run has a sealed segment
after a force pulse, the step metrics for each height step, and redraws the plot.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from airspring_rt.app import analysis
from airspring_rt.errors import AirspringError

IN_M = 0.0254
PSI_PA = 6894.757293168
LBF_N = 4.4482216152605


def columns_from_mcap(path: Path) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    from drivers.recorder import read_messages

    rows: dict[str, list[float]] = {
        k: []
        for k in (
            "t_s", "height_m", "height_command_m", "height_target_m", "height_error_m",
            "pressure_gauge_pa", "valve_command", "armed", "exciter_enabled", "exec_ns",
            "bleed_open", "mode_sealed", "mode_code",
        )
    }  # fmt: skip
    plant: dict[int, dict[str, Any]] = {}
    events: list[dict[str, Any]] = []
    modes = {"standby": 0, "type0": 1, "type1": 2, "sealed": 3}
    for msg in read_messages(path):
        d = msg.message
        if msg.topic == "/airspring/cycle":
            rows["t_s"].append(d["t_ns"] * 1e-9)
            for k in ("height_m", "height_command_m", "height_target_m", "height_error_m",
                      "pressure_gauge_pa", "valve_command", "exec_ns"):  # fmt: skip
                v = d.get(k)
                rows[k].append(math.nan if v is None else float(v))
            rows["armed"].append(1.0 if d["state"] == "armed" else 0.0)
            rows["exciter_enabled"].append(1.0 if d["exciter_enabled"] else 0.0)
            rows["bleed_open"].append(1.0 if d["bleed_open"] else 0.0)
            rows["mode_sealed"].append(1.0 if d["mode"] == "sealed" else 0.0)
            rows["mode_code"].append(float(modes.get(d["mode"], -1)))
        elif msg.topic == "/sim/plant":
            plant[d["t_ns"]] = d
        elif msg.topic == "/airspring/events":
            events.append(d)
    if not rows["t_s"]:
        raise AirspringError(f"{path}: no /airspring/cycle messages")
    cols = {k: np.asarray(v) for k, v in rows.items()}
    t_ns = np.round(cols["t_s"] * 1e9).astype(np.int64)
    cols["weight_n"] = np.asarray([plant.get(int(t), {}).get("weight_n", math.nan) for t in t_ns])
    cols["true_height_m"] = np.asarray(
        [plant.get(int(t), {}).get("height_m", math.nan) for t in t_ns]
    )
    return cols, events


def plot_run(cols: dict[str, np.ndarray], path: Path, title: str, design_height_m: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = cols["t_s"]
    fig, ax = plt.subplots(5, 1, figsize=(11, 11), sharex=True)
    ax[0].plot(t, (cols["height_m"] - design_height_m) / IN_M, lw=0.8, label="measured h − H")
    ax[0].plot(t, (cols["height_command_m"] - design_height_m) / IN_M, lw=0.8, ls="--",
               label="command")  # fmt: skip
    if "true_height_m" in cols and np.isfinite(cols["true_height_m"]).any():
        ax[0].plot(t, (cols["true_height_m"] - design_height_m) / IN_M, lw=0.6, alpha=0.6,
                   label="plant truth")  # fmt: skip
    ax[0].set_ylabel("height − H [in]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, cols["height_error_m"] / IN_M * 1e3, lw=0.8, color="C3")
    ax[1].set_ylabel("height error [mil]")
    ax[2].plot(t, cols["pressure_gauge_pa"] / PSI_PA, lw=0.8, color="C2")
    ax[2].set_ylabel("spring pressure [psig]")
    ax[3].plot(t, cols["valve_command"], lw=0.8, color="C4", label="valve command")
    if "valve_position" in cols:
        ax[3].plot(t, cols["valve_position"], lw=0.6, color="C5", alpha=0.7, label="stem")
    ax[3].set_ylabel("valve opening")
    ax[3].legend(loc="upper right", fontsize=8)
    ax[4].plot(t, cols["weight_n"] / LBF_N / 1000.0, lw=1.0, color="C0", label="weight [klb]")
    ax4b = ax[4].twinx()
    ax4b.step(t, cols["armed"], where="post", color="k", lw=0.8, label="armed")
    ax4b.step(t, cols["exciter_enabled"] * 0.8, where="post", color="C1", lw=0.8, label="exciter")
    ax4b.set_ylim(-0.1, 1.2)
    ax4b.set_yticks([0, 0.8, 1])
    ax4b.set_yticklabels(["off", "exciter", "armed"])
    ax[4].set_ylabel("weight [klb]")
    ax[4].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def analyse(
    cols: dict[str, np.ndarray], events: list[dict[str, Any]], design_height_m: float
) -> dict[str, Any]:
    out: dict[str, Any] = {"metrics": analysis.run_metrics(cols, design_height_m)}
    t = cols["t_s"]
    # step responses: each jump of the target while armed
    tgt = cols["height_target_m"]
    jumps = np.nonzero(np.abs(np.diff(tgt)) > 1e-6)[0]
    steps = []
    action_times = sorted(float(e["t_s"]) for e in events if e.get("kind") in ("command", "plant"))
    for j in jumps:
        t_step = float(t[j + 1])
        later = [x for x in action_times if x > t_step + 1e-9]
        t_end = later[0] if later else float(t[-1])
        size = float(tgt[j + 1] - tgt[j])
        if t_end - t_step < 1.0:
            continue
        sm = analysis.step_metrics(t, cols["height_m"], t_step, size, t_end)
        steps.append({
            "t_step_s": sm.t_step_s, "size_m": sm.size_m,
            "overshoot_percent": 100 * sm.overshoot_fraction, "peak_time_s": sm.peak_time_s,
            "settling_5pct_s": sm.settling_5pct_s, "settling_2pct_s": sm.settling_2pct_s,
            "steady_error_m": sm.steady_error_m,
        })  # fmt: skip
    out["steps"] = steps
    # free decay: sealed segments after a force pulse
    decays = []
    pulses = [e for e in events if e.get("name") == "force_pulse"]
    sealed = cols.get("mode_sealed")
    for e in pulses:
        t0 = float(e["t_s"]) + 0.3
        win = t >= t0
        if sealed is not None:
            after = np.nonzero(win & (sealed < 0.5))[0]
            t1 = float(t[after[0]]) if len(after) else float(t[-1])
        else:
            t1 = float(t[-1])
        sel = (t >= t0) & (t <= min(t1, t0 + 10.0))
        if sel.sum() > 50:
            dm = analysis.free_decay(t[sel], cols["height_m"][sel])
            decays.append({"t_s": t0, "damped_frequency_hz": dm.damped_frequency_hz,
                           "damping_ratio": dm.damping_ratio, "cycles": dm.cycles})  # fmt: skip
    out["free_decay"] = decays
    return out


def report_command(path: Path, *, plot: bool = True, as_json: bool = False) -> int:
    mcap = path / "run.mcap" if path.is_dir() else path
    if not mcap.is_file():
        raise AirspringError(f"{mcap}: no such MCAP file")
    design_height_m = 7.25 * IN_M
    summary_path = mcap.parent / "summary.json"
    if summary_path.is_file():
        with contextlib.suppress(KeyError, ValueError, TypeError):
            design_height_m = float(json.loads(summary_path.read_text())["design_height_m"])
    cols, events = columns_from_mcap(mcap)
    result = analyse(cols, events, design_height_m)
    if plot:
        plot_run(cols, mcap.parent / "plot.png", str(mcap), design_height_m)
        result["plot"] = str(mcap.parent / "plot.png")
    if as_json:
        print(json.dumps(result, indent=2))
        return 0
    m = result["metrics"]
    t_s = cols["t_s"]  # daemon recordings are on the monotonic clock: print the span
    print(f"{mcap}: {len(t_s)} cycles over {t_s[-1] - t_s[0]:.2f} s")
    for k, v in m.items():
        if v is None:
            continue
        if k.endswith("_m"):
            print(f"  {k:<30} {v / IN_M:+.5f} in")
        elif k.endswith("_pa"):
            print(f"  {k:<30} {v / PSI_PA:.2f} psig")
        elif k.endswith("_ns"):
            print(f"  {k:<30} {v / 1e3:.1f} us")
        else:
            print(f"  {k:<30} {v:.3f}")
    for s in result["steps"]:
        print(f"  step {s['size_m'] / IN_M:+.3f} in at {s['t_step_s']:.2f} s: overshoot "
              f"{s['overshoot_percent']:.1f} %, settling 5 % {s['settling_5pct_s']:.2f} s, 2 % "
              f"{s['settling_2pct_s']:.2f} s")  # fmt: skip
    for d in result["free_decay"]:
        print(f"  free decay from {d['t_s']:.2f} s: f_d {d['damped_frequency_hz']:.4f} Hz, "
              f"zeta {d['damping_ratio']:.4f} over {d['cycles']} cycles")  # fmt: skip
    if plot:
        print(f"  plot: {result['plot']}")
    return 0
