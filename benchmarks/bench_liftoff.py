"""Benchmark: the lift-off from the lower stop over the weight range (issue 15, case 1).

For 8,000, 12,000, 20,000, 41,500 and 100,000 lb, type 0 and type 1, through ``io: direct``
and ``io: can`` (the runs of ``tests/test_liftoff.py``), prints from the plant's truth:
the time from arming to lift-off, the time from arming to height (within 0.01 in of H and
staying there), the overshoot above H, the peak upward speed, the stop contacts after lift-off,
and the trips. Not a test (``tests/test_liftoff.py`` asserts the limits: no contact after
lift-off, overshoot ≤ 0.05 in, height held).

Run: ``.venv/bin/python benchmarks/bench_liftoff.py [--io direct|can|both]``
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IN_M = 0.0254
ARM_S = 1.0  # tests/test_liftoff.py arms at 1 s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--io", choices=("direct", "can", "both"), default="both")
    args = ap.parse_args(argv)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    lift = importlib.import_module("tests.test_liftoff")
    paths = ("direct", "can") if args.io == "both" else (args.io,)
    print(f"{'weight':>8s} {'mode':5s} {'io':6s} {'lift-off':>9s} {'to height':>9s} "
          f"{'overshoot':>10s} {'peak up':>9s} {'contacts':>8s}  trips")  # fmt: skip
    wall0 = time.perf_counter()
    for weight in sorted(lift.LIFT_DURATION_S):
        for mode in ("type0", "type1"):
            for io in paths:
                r, _ = lift._lift(weight, mode, io)
                cfg = r.scenario.cfg
                stop = cfg.limits.stop_travel_m
                t = r.columns["t_s"]
                dh = r.columns["true_height_m"] - cfg.spring.design_height_m
                v = r.columns["true_velocity_m_s"]
                off = np.flatnonzero(dh > -stop)
                t_off = float(t[off[0]]) - ARM_S if off.size else float("nan")
                near = np.abs(dh) <= 0.01 * IN_M
                # the last time it was outside the band, then inside for good
                outside = np.flatnonzero(~near)
                if outside.size == 0 or outside[-1] == len(t) - 1:
                    t_h = float("nan")
                else:
                    t_h = float(t[outside[-1] + 1]) - ARM_S
                after = dh[off[0] :] if off.size else dh
                contacts = int(np.count_nonzero(np.diff((np.abs(after) >= stop).astype(int)) > 0))
                trips = [e["name"] for e in r.events if e["kind"] == "trip"]
                print(
                    f"{weight:8d} {mode:5s} {io:6s} {t_off:8.2f}s {t_h:8.2f}s "
                    f"{dh.max() / IN_M:+9.4f}in {v.max() * 1e3:6.1f}mm/s {contacts:8d}  "
                    f"{', '.join(trips) or '-'}",
                    flush=True,
                )
    print(f"wall {time.perf_counter() - wall0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
