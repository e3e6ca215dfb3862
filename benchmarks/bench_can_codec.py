"""Benchmark: µs per frame (encode + decode) of cantools and of the DBC-derived fast path.

Prints figures; it is not a test. Every variant runs in the same process on the same frames,
so the ratios hold even where the absolute figures move from run to run (FACTS.md: this
machine's hypervisor steals 8-12 % of the CPU). Run: ``.venv/bin/python
benchmarks/bench_can_codec.py [--repeat 7] [--number 20000]``.

Variants, each an encode of the message's values followed by a decode of the resulting bytes:

* ``cantools``: ``db.encode_message(name, v)`` + ``db.decode_message(id, d)`` (the defaults:
  strict range checks, value tables decoded to names);
* ``cantools lean``: the same with ``strict=False`` and ``decode_choices=False``;
* ``fast layout``: :meth:`FrameCodec.pack` + :meth:`FrameCodec.decode` (the same work as
  ``cantools lean`` plus range checks on encode);
* ``fast framed``: :meth:`TxSequencer.encode` (alive counter + CRC-8 computed) +
  :meth:`RxChecker.decode_checked` (CRC, ranges and the alive counter checked): what the
  drivers run per frame.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from drivers.can_codec import (  # noqa: E402
    ALIVE_SIGNAL,
    CHECKSUM_SIGNAL,
    FrameCodec,
    MessageInfo,
    RxChecker,
    TxSequencer,
)

DBC = ROOT / "config" / "airspring.dbc"


def _mid_values(info: MessageInfo) -> dict[str, int | float]:
    """A representative value per signal: the middle of its range, on the raw grid."""
    values: dict[str, int | float] = {}
    for s in info.signals:
        raw = int((s.raw_minimum + s.raw_maximum) // 2)
        phys = raw * s.scale + s.offset
        values[s.name] = int(phys) if float(phys).is_integer() and s.scale == int(s.scale) else phys
    return values


def _time_per_call_us(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean time of one call, in µs."""
    runs = []
    for _ in range(repeat):
        gc.disable()
        t0 = time.perf_counter_ns()
        for _ in range(number):
            fn()
        t1 = time.perf_counter_ns()
        gc.enable()
        runs.append((t1 - t0) / number / 1000.0)
    return statistics.median(runs)


def run(number: int, repeat: int) -> dict[str, dict[str, float]]:
    codec = FrameCodec.from_dbc(DBC)
    db = codec.database
    results: dict[str, dict[str, float]] = {}
    for info in codec.messages:
        name, frame_id = info.name, info.frame_id
        full = _mid_values(info)
        framed = {k: v for k, v in full.items() if k not in (ALIVE_SIGNAL, CHECKSUM_SIGNAL)}
        tx, rx = TxSequencer(codec), RxChecker(codec)

        def cantools_default(
            name: str = name, fid: int = frame_id, v: dict[str, int | float] = full
        ) -> object:
            return db.decode_message(fid, db.encode_message(name, v))

        def cantools_lean(
            name: str = name, fid: int = frame_id, v: dict[str, int | float] = full
        ) -> object:
            data = db.encode_message(name, v, strict=False)
            return db.decode_message(fid, data, decode_choices=False)

        def fast_layout(
            name: str = name, fid: int = frame_id, v: dict[str, int | float] = full
        ) -> object:
            return codec.decode(fid, codec.pack(name, v))

        def fast_framed(
            name: str = name,
            fid: int = frame_id,
            v: dict[str, int | float] = framed,
            tx: TxSequencer = tx,
            rx: RxChecker = rx,
        ) -> object:
            error, values = rx.decode_checked(fid, tx.encode(name, v))
            if error is not None:  # the benchmark must measure the good path
                raise AssertionError(error)
            return values

        # The fast paths must agree with cantools before their speed means anything.
        assert codec.pack(name, full) == db.encode_message(name, full)
        assert fast_layout() == cantools_lean()

        results[name] = {
            "cantools": _time_per_call_us(cantools_default, number, repeat),
            "cantools lean": _time_per_call_us(cantools_lean, number, repeat),
            "fast layout": _time_per_call_us(fast_layout, number, repeat),
            "fast framed": _time_per_call_us(fast_framed, number, repeat),
        }
    return results


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=20000, help="calls per timing run")
    parser.add_argument("--repeat", type=int, default=7, help="timing runs (median taken)")
    args = parser.parse_args(argv)

    results = run(args.number, args.repeat)
    variants = ["cantools", "cantools lean", "fast layout", "fast framed"]
    print(f"CAN codec, µs per frame (encode + decode), median of {args.repeat} x {args.number}")
    print(f"python {sys.version.split()[0]}")
    header = f"{'message':<18}" + "".join(f"{v:>15}" for v in variants)
    print(header + f"{'cantools/layout':>17}{'lean/layout':>13}{'lean/framed':>13}")
    for name, r in results.items():
        row = f"{name:<18}" + "".join(f"{r[v]:>15.2f}" for v in variants)
        row += f"{r['cantools'] / r['fast layout']:>16.1f}x"
        row += f"{r['cantools lean'] / r['fast layout']:>12.1f}x"
        row += f"{r['cantools lean'] / r['fast framed']:>12.1f}x"
        print(row)
    mean = {v: statistics.fmean(r[v] for r in results.values()) for v in variants}
    row = f"{'mean':<18}" + "".join(f"{mean[v]:>15.2f}" for v in variants)
    row += f"{mean['cantools'] / mean['fast layout']:>16.1f}x"
    row += f"{mean['cantools lean'] / mean['fast layout']:>12.1f}x"
    row += f"{mean['cantools lean'] / mean['fast framed']:>12.1f}x"
    print(row)


if __name__ == "__main__":
    main()
