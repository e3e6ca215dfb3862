"""Metrics of a run: the numbers a test engineer reads off a trace.

Pure numpy on the per-cycle columns of :class:`~airspring_rt.app.lockstep.RunResult` (or
columns read back from an MCAP file). Step metrics follow the usual definitions: overshoot
relative to the step size, settling time to stay within ±x % of the step about the final
value. Free decay follows the paper's figure-9 method: the damped frequency from the period
of the oscillation (zero crossings about the mean) and the damping ratio from the logarithmic
decrement of successive peaks.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    t_step_s: float
    size_m: float
    overshoot_fraction: float
    peak_time_s: float
    rise_time_s: float  # 10 % -> 90 %
    settling_5pct_s: float
    settling_2pct_s: float
    final_value_m: float
    steady_error_m: float


def step_metrics(
    t_s: np.ndarray, y: np.ndarray, t_step_s: float, size_m: float, t_end_s: float | None = None
) -> StepMetrics:
    """Metrics of the response ``y`` (absolute) to a command step of ``size_m`` at ``t_step_s``.
    The baseline is the mean of ``y`` over the 0.5 s before the step, the final value the mean
    over the last 10 % of the window."""
    t_end = float(t_s[-1]) if t_end_s is None else t_end_s
    pre = (t_s >= t_step_s - 0.5) & (t_s < t_step_s)
    win = (t_s >= t_step_s) & (t_s <= t_end)
    y0 = float(np.mean(y[pre])) if pre.any() else float(y[win][0])
    tt = t_s[win] - t_step_s
    dy = (y[win] - y0) / size_m  # normalised response, 1 = the step
    n_tail = max(1, len(dy) // 10)
    final = float(np.mean(dy[-n_tail:]))
    i_peak = int(np.argmax(dy))
    overshoot = max(0.0, float(dy[i_peak]) - 1.0)

    def first_cross(level: float) -> float:
        idx = np.nonzero(dy >= level)[0]
        return float(tt[idx[0]]) if len(idx) else math.nan

    def settling(band: float) -> float:
        outside = np.nonzero(np.abs(dy - 1.0) > band)[0]
        if len(outside) == 0:
            return 0.0
        last = outside[-1]
        return float(tt[last + 1]) if last + 1 < len(tt) else math.nan

    return StepMetrics(
        t_step_s=t_step_s,
        size_m=size_m,
        overshoot_fraction=overshoot,
        peak_time_s=float(tt[i_peak]),
        rise_time_s=first_cross(0.9) - first_cross(0.1),
        settling_5pct_s=settling(0.05),
        settling_2pct_s=settling(0.02),
        final_value_m=y0 + final * size_m,
        steady_error_m=(1.0 - final) * size_m,
    )


@dataclass(frozen=True)
class DecayMetrics:
    damped_frequency_hz: float
    damping_ratio: float
    cycles: int


def free_decay(t_s: np.ndarray, y: np.ndarray) -> DecayMetrics:
    """Damped natural frequency and damping ratio of a free decay (figure 9's method)."""
    z = y - np.mean(y)
    sgn = np.signbit(z)
    idx = np.nonzero(sgn[1:] != sgn[:-1])[0]
    if len(idx) < 4:
        return DecayMetrics(math.nan, math.nan, 0)
    # linear interpolation of the crossing times
    tc = t_s[idx] - z[idx] * (t_s[idx + 1] - t_s[idx]) / (z[idx + 1] - z[idx])
    half_periods = np.diff(tc)
    f_d = 1.0 / (2.0 * float(np.mean(half_periods)))
    peaks = [float(np.max(np.abs(z[a : b + 1]))) for a, b in itertools.pairwise(idx)]
    peaks_arr = np.asarray(peaks)
    good = peaks_arr > 0
    zeta = math.nan
    if good.sum() >= 3:
        # successive half-cycle peaks: ln ratio per half cycle = π ζ / √(1-ζ²)
        lp = np.log(peaks_arr[good])
        slope = float(np.polyfit(np.arange(len(lp)), lp, 1)[0])
        delta = -slope  # per half cycle
        zeta = delta / math.sqrt(math.pi**2 + delta**2)
    return DecayMetrics(f_d, zeta, len(half_periods) // 2)


def run_metrics(cols: dict[str, np.ndarray], design_height_m: float) -> dict[str, Any]:
    """The summary metrics: while armed, the height error against the active command and the
    deviation from the design height, the final error, the peak pressure."""
    armed = cols["armed"] > 0.5
    err = cols["height_error_m"]
    dev = cols["height_m"] - design_height_m
    finite = np.isfinite(err)
    sel = armed & finite
    out: dict[str, Any] = {
        "max_abs_height_error_m": float(np.max(np.abs(err[sel]))) if sel.any() else None,
        "final_height_error_m": float(cols["height_m"][-1] - cols["height_target_m"][-1]),
        "max_pressure_gauge_pa": float(np.nanmax(cols["pressure_gauge_pa"])),
        "max_abs_height_deviation_m": float(np.max(np.abs(dev[sel]))) if sel.any() else None,
        "min_height_m": float(np.nanmin(cols["height_m"])),
        "max_height_m": float(np.nanmax(cols["height_m"])),
        "exec_p50_ns": float(np.percentile(cols["exec_ns"], 50)),
        "exec_p99_ns": float(np.percentile(cols["exec_ns"], 99)),
        "armed_time_s": armed_time_s(cols["t_s"], armed),
        "recording_s": float(cols["t_s"][-1] - cols["t_s"][0]) if len(armed) > 1 else 0.0,
    }
    return out


def armed_time_s(t_s: np.ndarray, armed: np.ndarray) -> float:
    """Time spent armed: the sum of the intervals that start armed, each capped at twice the median
    interval (a gap in the recording, a stall, is not counted as armed time). The old
    count × first-interval overstated it (85.2 s for an 84.6 s recording)."""
    if len(t_s) < 2:
        return 0.0
    dt = np.diff(t_s)
    cap = float(np.median(dt))
    return float(np.sum(np.minimum(dt, 2.0 * cap)[armed[:-1]]))
