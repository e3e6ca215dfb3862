"""A starved loop must not make the safety estimators' filters diverge.

Found while operating the daemon on a loaded host: after about two minutes of repeated 0.1-0.3 s
loop stalls, the explicit filter steps of ``airspring_rt/safety/estimators.py`` (stable only for
ω·dt < 1) had grown to float overflow and the daemon died with ``OverflowError``. A long period is
now integrated in sub-steps, and a gap past any useful history restarts the filter at its input.
"""

from __future__ import annotations

import math
import random

from airspring_rt.safety import estimators as est


def _stalling_dts(n: int, seed: int) -> list[float]:
    rng = random.Random(seed)
    # mostly 4 ms periods, with stalls of 0.1-0.3 s and a few of seconds
    out = []
    for _ in range(n):
        r = rng.random()
        out.append(
            0.004 if r < 0.7 else rng.uniform(0.1, 0.3) if r < 0.98 else rng.uniform(1.0, 5.0)
        )
    return out


def test_a_normal_period_is_one_step_and_a_stall_is_split() -> None:
    w = 2 * math.pi * 8.0
    assert est._substeps(w, 0.004) == 1
    n = est._substeps(w, 0.1)
    assert n > 1 and w * 0.1 / n <= est.SVF_MAX_W_DT
    assert est._substeps(w, 10.0) == 0  # restart
    assert est._substeps(w, math.inf) == 0
    assert est._substeps(w, math.nan) == 0


def test_low_pass_stays_bounded_through_repeated_stalls() -> None:
    for f_hz in (1.0, 2.05, 8.0):
        svf = est._Svf(f_hz)
        rng = random.Random(1)
        for dt in _stalling_dts(20_000, seed=2):
            x = rng.uniform(-0.0127, 0.0127)  # ±0.5 in
            y = svf.step(x, dt)
            assert math.isfinite(y) and abs(y) < 0.05, (f_hz, dt, y)
            assert math.isfinite(svf.yd) and math.isfinite(svf.ydd)


def test_the_old_explicit_step_did_diverge() -> None:
    """The same sequence through the unsplit step grows without bound: the test above can fail."""
    w = 2 * math.pi * 8.0
    y, yd = 0.0, 0.0
    rng = random.Random(1)
    diverged = False
    for dt in _stalling_dts(2_000, seed=2):
        x = rng.uniform(-0.0127, 0.0127)
        try:
            ydd = w * w * (x - y) - 2.0 * w * yd
            yd += ydd * dt
            y += yd * dt
        except OverflowError:
            diverged = True
            break
        if not math.isfinite(y) or abs(y) > 1e6:
            diverged = True
            break
    assert diverged
