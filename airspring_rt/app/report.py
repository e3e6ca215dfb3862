"""``airspringctl report``, the run plot and the scenario's summary.

A run directory holds ``summary.json``, ``run.mcap`` and ``plot.png``. ``report`` takes run
directories, MCAP files (complete or crashed: the recorder's reader falls back to the stream
reader) or a directory of daemon recordings, and for each prints the metrics (names carry the
display unit of the value printed), the trips and the events, the step metrics for each
height step taken while armed and controlling (type 0/1, no fault during the step), the
free-decay frequency and damping after a force pulse, and redraws the plot.

Time: scenario runs are in virtual seconds from the start; daemon recordings carry the
monotonic clock, turned into wall-clock time with the offset the recording's ``/log`` messages
give (each holds the wall time of a monotonic instant). ``--json`` stays SI.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from airspring_rt.app import analysis
from airspring_rt.app.display import Display, field_name
from airspring_rt.errors import AirspringError

IN_M = 0.0254
PSI_PA = 6894.757293168
LBF_N = 4.4482216152605
DEFAULT_WINDOW_M = 0.25 * IN_M  # the paper's exciter window (limits.exciter_travel)
MODE_CODES = {"standby": 0, "type0": 1, "type1": 2, "sealed": 3}
STEP_MIN_WINDOW_S = 1.0

_CYCLE_KEYS = (
    "height_m", "height_command_m", "height_target_m", "height_error_m", "pressure_gauge_pa",
    "valve_command", "valve_position", "exec_ns", "weight_estimate_n",
)  # fmt: skip


class BadRecordingError(AirspringError):
    """The path given is not a recording ``report`` can read (a bad argument: exit 2)."""


#: An offset this large is an epoch (wall clock, after 2001), not a clock near zero.
_EPOCH_PLAUSIBLE_S = 1.0e9


def columns_from_mcap(path: Path) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """Per-cycle columns (SI) and the events of one recording. ``cols["wall_offset_s"]`` (a
    one-element array) is wall − recorded time where the recording tells it (daemon)."""
    from drivers.recorder import read_messages

    keys = ("t_s", *_CYCLE_KEYS, "armed", "fault", "exciter_enabled", "bleed_open",
            "mode_sealed", "mode_code", "trips")  # fmt: skip
    rows: dict[str, list[float]] = {k: [] for k in keys}
    plant: dict[int, dict[str, Any]] = {}
    events: list[dict[str, Any]] = []
    offsets: list[float] = []
    cycle_offsets: list[float] = []
    for msg in read_messages(path):
        d = msg.message
        if msg.topic == "/airspring/cycle":
            rows["t_s"].append(d["t_ns"] * 1e-9)
            if len(cycle_offsets) < 50:
                cycle_offsets.append((msg.log_time_ns - d["t_ns"]) * 1e-9)
            for k in _CYCLE_KEYS:
                v = d.get(k)
                rows[k].append(math.nan if v is None else float(v))
            rows["armed"].append(1.0 if d["state"] == "armed" else 0.0)
            rows["fault"].append(1.0 if d["state"] == "fault" else 0.0)
            rows["exciter_enabled"].append(1.0 if d["exciter_enabled"] else 0.0)
            rows["bleed_open"].append(1.0 if d["bleed_open"] else 0.0)
            rows["mode_sealed"].append(1.0 if d["mode"] == "sealed" else 0.0)
            rows["mode_code"].append(float(MODE_CODES.get(d["mode"], -1)))
            rows["trips"].append(float(len(d.get("trips") or ())))
        elif msg.topic == "/sim/plant":
            plant[d["t_ns"]] = d
        elif msg.topic == "/airspring/events":
            events.append(d)
        elif msg.topic == "/log" and len(offsets) < 50:
            ts = d.get("timestamp") or {}
            with contextlib.suppress(TypeError, KeyError):
                offsets.append(ts["sec"] + ts["nsec"] * 1e-9 - msg.log_time_ns * 1e-9)
    if not rows["t_s"]:
        raise BadRecordingError(f"{path}: no /airspring/cycle messages")
    cols = {k: np.asarray(v) for k, v in rows.items()}
    t_ns = np.round(cols["t_s"] * 1e9).astype(np.int64)
    cols["weight_n"] = np.asarray([plant.get(int(t), {}).get("weight_n", math.nan) for t in t_ns])
    cols["true_height_m"] = np.asarray(
        [plant.get(int(t), {}).get("height_m", math.nan) for t in t_ns]
    )
    # wall clock = monotonic t_ns + offset. Daemon recordings since the one-clock change log
    # every topic at wall-clock time with the monotonic t_ns in the payload: the cycle's own
    # log_time - t_ns is the offset. Older ones logged at monotonic time (offset 0 there) and
    # only /log's wall-clock timestamp gives it. Lockstep runs have neither: no wall clock.
    for cand in (cycle_offsets, offsets):
        if cand:
            off = float(np.median(cand))
            if abs(off) > _EPOCH_PLAUSIBLE_S:
                cols["wall_offset_s"] = np.asarray([off])
                break
    return cols, events


def controlling_mask(cols: dict[str, np.ndarray]) -> np.ndarray:
    """Armed and controlling (type 0 or type 1), not in fault."""
    armed = cols["armed"] > 0.5
    if "mode_code" in cols:
        ctl = np.isin(cols["mode_code"], (MODE_CODES["type0"], MODE_CODES["type1"]))
    else:
        ctl = cols.get("mode_sealed", np.zeros_like(armed, dtype=float)) < 0.5
    fault = cols.get("fault")
    ok = armed & ctl
    return ok & (fault < 0.5) if fault is not None else ok


def trips_of(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trip and clear events, in time order."""
    return [
        {"t_s": float(e["t_s"]), "kind": e["kind"], "name": e["name"], "detail": e["detail"]}
        for e in events
        if e.get("kind") in ("trip", "clear")
    ]


def analyse(
    cols: dict[str, np.ndarray], events: list[dict[str, Any]], design_height_m: float
) -> dict[str, Any]:
    out: dict[str, Any] = {"metrics": analysis.run_metrics(cols, design_height_m)}
    t = cols["t_s"]
    ctl = controlling_mask(cols)
    # step responses: each jump of the target while armed and controlling; the window ends
    # at the next command or plant action, or where control stopped (disarm, fault, mode)
    tgt = cols["height_target_m"]
    jumps = np.nonzero(np.abs(np.diff(tgt)) > 1e-6)[0]
    steps = []
    skipped = []
    action_times = sorted(float(e["t_s"]) for e in events if e.get("kind") in ("command", "plant"))
    truth = cols.get("true_height_m")
    for j in jumps:
        t_step = float(t[j + 1])
        size = float(tgt[j + 1] - tgt[j])
        if not ctl[j + 1]:
            skipped.append({"t_step_s": t_step, "size_m": size, "why": "not controlling"})
            continue
        later = [x for x in action_times if x > t_step + 1e-9]
        t_end = later[0] if later else float(t[-1])
        stop = np.nonzero(~ctl[j + 1 :])[0]
        if len(stop):
            t_end = min(t_end, float(t[j + 1 + stop[0]]))
        if t_end - t_step < STEP_MIN_WINDOW_S - 1e-6:
            skipped.append(
                {
                    "t_step_s": t_step,
                    "size_m": size,
                    "why": f"window {t_end - t_step:.2f} s < {STEP_MIN_WINDOW_S} s",
                }
            )
            continue  # fmt: skip
        sm = analysis.step_metrics(t, cols["height_m"], t_step, size, t_end)
        step = {
            "t_step_s": sm.t_step_s, "size_m": sm.size_m,
            "overshoot_percent": 100 * sm.overshoot_fraction, "peak_time_s": sm.peak_time_s,
            "settling_5pct_s": sm.settling_5pct_s, "settling_2pct_s": sm.settling_2pct_s,
            "steady_error_m": sm.steady_error_m,
        }  # fmt: skip
        if truth is not None and np.isfinite(truth).all():
            st = analysis.step_metrics(t, truth, t_step, size, t_end)
            step["overshoot_true_percent"] = 100 * st.overshoot_fraction
            step["settling_5pct_true_s"] = st.settling_5pct_s
        steps.append(step)
    out["steps"] = steps
    out["steps_skipped"] = skipped
    out["trips"] = trips_of(events)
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


# -- the plot -----------------------------------------------------------------------------


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) times of the runs where ``mask`` is true."""
    if not len(t):
        return []
    m = mask.astype(np.int8)
    edges = np.diff(np.concatenate(([0], m, [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    last = len(t) - 1
    return [
        (float(t[int(a)]), float(t[min(int(b), last)])) for a, b in zip(starts, ends, strict=True)
    ]


def plot_run(
    cols: dict[str, np.ndarray],
    path: Path,
    title: str,
    design_height_m: float,
    *,
    events: list[dict[str, Any]] | None = None,
    exciter_window_m: float = DEFAULT_WINDOW_M,
    stop_travel_m: float | None = None,
    display: Display | None = None,
) -> None:
    """Height (with the ±exciter window and the travel-limit bands), height error, pressure,
    valve in %, weight, and the state (armed / exciter / fault) — with trip (red), clear
    (green) and command/plant event (grey) markers on every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt

    d = display or Display("us")
    ln = d.unit("length")
    small = d.unit("small_length")
    t = cols["t_s"]
    offset = cols.get("wall_offset_s")
    wall = offset is not None and len(offset) == 1
    if wall:
        assert offset is not None
        off0 = float(offset[0])
        x = (t + off0) / 86400.0  # matplotlib date numbers: days since 1970-01-01 UTC

        def conv(s: float) -> float:
            return (s + off0) / 86400.0
    else:
        t0 = float(t[0]) if len(t) else 0.0
        x = t - t0

        def conv(s: float) -> float:
            return s - t0

    fig, ax = plt.subplots(6, 1, figsize=(12, 13), sharex=True,
                           gridspec_kw={"height_ratios": [3, 2, 2, 2, 2, 1.2]})  # fmt: skip
    a0 = ax[0]
    a0.axhspan(-ln.value(exciter_window_m), ln.value(exciter_window_m), color="C2", alpha=0.10,
               label=f"exciter window ±{ln.text(exciter_window_m)}")  # fmt: skip
    if stop_travel_m is not None:
        big = ln.value(stop_travel_m) * 1.6
        for sgn in (-1, 1):
            a0.axhspan(sgn * ln.value(stop_travel_m), sgn * big, facecolor="none",
                       edgecolor="0.45", hatch="///", lw=0,
                       label="beyond the stops (travel limit)" if sgn > 0 else None)  # fmt: skip
    a0.plot(x, ln.value(cols["height_m"] - design_height_m), lw=0.8, label="measured h − H")
    a0.plot(x, ln.value(cols["height_command_m"] - design_height_m), lw=0.8, ls="--",
            label="command")  # fmt: skip
    if "true_height_m" in cols and np.isfinite(cols["true_height_m"]).any():
        a0.plot(x, ln.value(cols["true_height_m"] - design_height_m), lw=0.6, alpha=0.6,
                label="plant truth")  # fmt: skip
    finite = cols["height_m"][np.isfinite(cols["height_m"])]
    if len(finite):
        lo = min(float(np.min(finite)) - design_height_m, -exciter_window_m)
        hi = max(float(np.max(finite)) - design_height_m, exciter_window_m)
        pad = 0.15 * (hi - lo)
        a0.set_ylim(ln.value(lo - pad), ln.value(hi + pad))
    a0.set_ylabel(f"height − H [{ln.label}]")
    ax[1].plot(x, small.value(cols["height_error_m"]), lw=0.8, color="C3")
    ax[1].set_ylabel(f"height error [{small.label}]")
    ax[2].plot(x, d.value("pressure", cols["pressure_gauge_pa"]), lw=0.8, color="C2")
    ax[2].set_ylabel(f"spring pressure [{d.label('pressure')}]")
    ax[3].plot(x, 100.0 * cols["valve_command"], lw=0.8, color="C4", label="valve command")
    if "valve_position" in cols and np.isfinite(cols["valve_position"]).any():
        ax[3].plot(x, 100.0 * cols["valve_position"], lw=0.6, color="C5", alpha=0.7,
                   label="stem position")  # fmt: skip
    ax[3].set_ylabel("valve opening [%]")
    w = cols.get("weight_n")
    wlabel = "weight (plant)"
    if (w is None or not np.isfinite(w).any()) and "weight_estimate_n" in cols:
        w, wlabel = cols["weight_estimate_n"], "weight (estimated)"
    fu = d.unit("force")
    if w is not None and np.isfinite(w).any():
        ax[4].plot(x, fu.value(w) / 1000.0, lw=1.0, color="C0", label=wlabel)
        ax[4].set_ylabel(f"weight [k{fu.label}]")
    else:
        ax[4].text(0.5, 0.5, "no weight in this recording", transform=ax[4].transAxes,
                   ha="center", va="center", color="0.5")  # fmt: skip
        ax[4].set_ylabel("weight")
    a5 = ax[5]
    for a_, b_ in _spans(t, cols["armed"] > 0.5):
        a5.axvspan(conv(a_), conv(b_), ymin=0.55, ymax=0.95, color="C0", alpha=0.6, lw=0)
    for a_, b_ in _spans(t, cols["exciter_enabled"] > 0.5):
        a5.axvspan(conv(a_), conv(b_), ymin=0.05, ymax=0.45, color="C1", alpha=0.8, lw=0)
    if "fault" in cols:
        for n, (a_, b_) in enumerate(_spans(t, cols["fault"] > 0.5)):
            for k, a in enumerate(ax):
                tag = "fault (state)" if k == 0 and n == 0 else None
                a.axvspan(conv(a_), conv(b_), color="red", alpha=0.06, lw=0, label=tag)
            a5.axvspan(conv(a_), conv(b_), ymin=0.55, ymax=0.95, color="red", alpha=0.7, lw=0)
    a5.set_yticks([0.25, 0.75])
    a5.set_yticklabels(["exciter on", "armed / FAULT"])
    a5.set_ylim(0, 1)
    # markers
    marks = {"trip": ("red", "-", 1.0), "clear": ("green", "--", 0.8),
             "command": ("0.55", ":", 0.6), "plant": ("0.35", ":", 0.6)}  # fmt: skip
    for e in events or ():
        style = marks.get(str(e.get("kind")))
        if style is None or (e.get("kind") == "command" and "refused" in str(e.get("detail"))):
            if e.get("kind") != "command":
                continue
            style = ("orange", ":", 0.8)
        xe = conv(float(e["t_s"]))
        for a in ax:
            a.axvline(xe, color=style[0], ls=style[1], lw=style[2], alpha=0.8)
        if e.get("kind") in ("trip", "clear"):
            a0.annotate(f"{e['kind']} {e['name']}", (xe, 1.0), xycoords=("data", "axes fraction"),
                        rotation=90, va="top", ha="right", fontsize=7, color=style[0])  # fmt: skip
    a0.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0)
    ax[3].legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0)
    if w is not None and np.isfinite(w).any():
        ax[4].legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0)
    if wall:
        a5.xaxis.set_major_formatter(mdates.DateFormatter("%H:%M:%S"))  # type: ignore[no-untyped-call]
        a5.set_xlabel("wall-clock time (UTC)")
    else:
        a5.set_xlabel("time from start [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(title + "\nred: trip · green dashed: clear · grey dotted: command / plant event"
                 " · orange: refused", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# -- the command --------------------------------------------------------------------------


def expand_paths(paths: list[Path]) -> list[Path]:
    """Run directories -> their run.mcap; a directory of recordings -> its .mcap files
    (sorted); files as given. Raises with the path that is neither."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            if (p / "run.mcap").is_file():
                out.append(p / "run.mcap")
                continue
            found = sorted(q for q in p.glob("*.mcap") if q.is_file())
            if not found:
                raise BadRecordingError(f"{p}: a directory without run.mcap or any .mcap file")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise BadRecordingError(f"{p}: no such file or directory")
    return out


def _limits_for(mcap: Path, summary: dict[str, Any]) -> tuple[float, float, float | None, str]:
    """design height, exciter window, stop travel, display units — from the run's summary
    or the config the recording names; defaults (the paper's) otherwise."""
    h, win, stop, units = 7.25 * IN_M, DEFAULT_WINDOW_M, None, "us"
    source = summary.get("config")
    if "design_height_m" in summary:
        with contextlib.suppress(TypeError, ValueError):
            h = float(summary["design_height_m"])
    if source is None:
        from drivers.recorder import read_messages

        with contextlib.suppress(Exception):
            for m in read_messages(mcap, "/airspring/config"):
                source = m.message.get("source")
                break
    if source:
        from airspring_rt.app.config_loader import load_config

        with contextlib.suppress(Exception):
            cfg = load_config(source)
            h = cfg.spring.design_height_m
            win, stop = cfg.limits.exciter_travel_m, cfg.limits.stop_travel_m
            units = cfg.display_units
    return h, win, stop, units


def _plot_path(mcap: Path) -> Path:
    return mcap.parent / "plot.png" if mcap.name == "run.mcap" else mcap.with_suffix(".png")


def report_command(
    paths: Path | list[Path], *, plot: bool = True, as_json: bool = False,
    units: str | None = None,
) -> int:  # fmt: skip
    from airspring_rt.app.display import choose

    files = expand_paths([paths] if isinstance(paths, Path) else list(paths))
    results = []
    for mcap in files:
        summary: dict[str, Any] = {}
        summary_path = mcap.parent / "summary.json"
        if mcap.name == "run.mcap" and summary_path.is_file():
            with contextlib.suppress(ValueError):
                summary = json.loads(summary_path.read_text())
        h, win, stop, cfg_units = _limits_for(mcap, summary)
        d = Display(choose(cfg_units, units))
        try:
            cols, events = columns_from_mcap(mcap)
        except BadRecordingError:
            raise
        except Exception as exc:  # not MCAP, truncated before the header, not ours
            raise BadRecordingError(
                f"{mcap}: not a readable recording ({type(exc).__name__}: {exc})"
            ) from exc
        result = analyse(cols, events, h)
        result["file"] = str(mcap)
        if plot:
            out = _plot_path(mcap)
            plot_run(cols, out, str(mcap), h, events=events, exciter_window_m=win,
                     stop_travel_m=stop, display=d)  # fmt: skip
            result["plot"] = str(out)
        results.append(result)
        if not as_json:
            print_result(mcap, cols, result, d)
    if as_json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=2, default=str))
    return 0


_METRIC_KINDS = (("_m", "length"), ("_pa", "pressure"), ("_ns", None), ("_s", "time"))


def print_result(mcap: Path, cols: dict[str, np.ndarray], result: dict[str, Any],
                 d: Display) -> None:  # fmt: skip
    t_s = cols["t_s"]
    span = t_s[-1] - t_s[0]
    off = cols.get("wall_offset_s")
    when = ""
    if off is not None:
        import time as _time

        start = _time.strftime("%Y-%m-%d %H:%M:%S UTC", _time.gmtime(t_s[0] + float(off[0])))
        when = f", from {start}"
    print(f"{mcap}: {len(t_s)} cycles over {span:.2f} s{when}")
    for k, v in result["metrics"].items():
        if v is None:
            continue
        for suffix, kind in _METRIC_KINDS:
            if k.endswith(suffix):
                base = k[: -len(suffix)]
                if kind is None:  # ns -> us
                    print(f"  {base + '_us':<32} {v / 1e3:.1f}")
                elif kind == "time":
                    print(f"  {k:<32} {v:.3f}")
                else:
                    print(f"  {field_name(base, kind, d):<32} {d.value(kind, v):.5f}")
                break
        else:
            print(f"  {k:<32} {v:.3f}")
    ln = d.unit("length")
    for s in result["steps"]:
        true = ""
        if "overshoot_true_percent" in s:
            true = f" (plant truth {s['overshoot_true_percent']:.2f} %)"
        print(f"  step {ln.text(s['size_m'], sign=True)} at {s['t_step_s'] - t_s[0]:.2f} s: "
              f"overshoot {s['overshoot_percent']:.2f} %{true}, settling 5 % "
              f"{s['settling_5pct_s']:.2f} s, 2 % {s['settling_2pct_s']:.2f} s")  # fmt: skip
    for s in result.get("steps_skipped", []):
        print(f"  step {ln.text(s['size_m'], sign=True)} at {s['t_step_s'] - t_s[0]:.2f} s: "
              f"not analysed ({s['why']})")  # fmt: skip
    for dd in result["free_decay"]:
        print(f"  free decay from {dd['t_s'] - t_s[0]:.2f} s: f_d "
              f"{dd['damped_frequency_hz']:.4f} Hz, zeta {dd['damping_ratio']:.4f} over "
              f"{dd['cycles']} cycles")  # fmt: skip
    trips = result.get("trips", [])
    print(f"  trips: {sum(1 for x in trips if x['kind'] == 'trip') or 'none'}")
    for x in trips:
        print(f"    {x['t_s'] - t_s[0]:9.3f} s  {x['kind']:<5} {x['name']}: {x['detail']}")
    if "plot" in result:
        print(f"  plot: {result['plot']}")
