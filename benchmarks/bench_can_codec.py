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
from collections.abc import Callable, Mapping
from pathlib import Path

import cantools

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


def _user(values: Mapping[str, int | float]) -> dict[str, int | float]:
    """The signals a sender supplies: all but the alive counter and the CRC."""
    return {k: v for k, v in values.items() if k not in (ALIVE_SIGNAL, CHECKSUM_SIGNAL)}


def _time_per_call_us(fn: Callable[[], object], number: int) -> float:
    """Mean time of one call over ``number`` calls, in µs (GC off while timing)."""
    gc.disable()
    try:
        t0 = time.perf_counter_ns()
        for _ in range(number):
            fn()
        t1 = time.perf_counter_ns()
    finally:
        gc.enable()
    return (t1 - t0) / number / 1000.0


def _best(variants: dict[str, Callable[[], object]], number: int, repeat: int) -> dict[str, float]:
    """Minimum over ``repeat`` rounds, the variants interleaved within each round so that a
    slow spell of the machine hits all of them alike. The minimum is the figure least
    disturbed by the hypervisor; noise only ever adds time."""
    runs: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeat):
        for k, fn in variants.items():
            runs[k].append(_time_per_call_us(fn, number))
    return {k: min(v) for k, v in runs.items()}


VARIANTS = ("cantools", "cantools lean", "fast layout", "fast framed")


def run(number: int, repeat: int) -> dict[str, dict[str, float]]:
    codec = FrameCodec.from_dbc(DBC)
    db = codec.database
    results: dict[str, dict[str, float]] = {}
    for info in codec.messages:
        name, frame_id = info.name, info.frame_id
        full = _mid_values(info)
        framed = _user(full)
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

        fns: dict[str, Callable[[], object]] = {
            "cantools": cantools_default,
            "cantools lean": cantools_lean,
            "fast layout": fast_layout,
            "fast framed": fast_framed,
        }
        results[name] = _best(fns, number, repeat)
    return results


def run_cycle(number: int, repeat: int) -> dict[str, float]:
    """The controller's CAN work in one 4 ms cycle: send Valve_Command and IO_Command,
    receive ADC_Measurement, Valve_Feedback and IO_Status (heartbeats, at 10 Hz, left out)."""
    codec = FrameCodec.from_dbc(DBC)
    db = codec.database
    sent = ("Valve_Command", "IO_Command")
    received = ("ADC_Measurement", "Valve_Feedback", "IO_Status")
    values = {n: _mid_values(codec.message(n)) for n in sent + received}
    user = {n: _user(values[n]) for n in sent}
    # 16 consecutive frames per received message, so the counters run as on the bus.
    node = TxSequencer(codec)
    frames = {n: [node.encode(n, _user(values[n])) for _ in range(16)] for n in received}
    ids = {n: codec.frame_id(n) for n in received}
    tx, rx = TxSequencer(codec), RxChecker(codec)
    state = {"fast": 0, "lean": 0}  # each variant walks its own frame sequence

    def fast() -> object:
        i = state["fast"] = (state["fast"] + 1) & 15
        for n in sent:
            tx.encode(n, user[n])
        for n in received:
            error, _ = rx.decode_checked(ids[n], frames[n][i])
            if error is not None:
                raise AssertionError(error)
        return None

    def lean() -> object:
        i = state["lean"] = (state["lean"] + 1) & 15
        for n in sent:
            db.encode_message(n, values[n], strict=False)
        for n in received:
            db.decode_message(ids[n], frames[n][i], decode_choices=False)
        return None

    return _best({"cantools lean": lean, "fast framed": fast}, number, repeat)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--number", type=int, default=10000, help="calls per timing run")
    parser.add_argument("--repeat", type=int, default=7, help="timing rounds (minimum taken)")
    args = parser.parse_args(argv)

    results = run(args.number, args.repeat)
    print(f"CAN codec: µs per frame, encode + decode; best of {args.repeat} x {args.number}")
    print(f"python {sys.version.split()[0]}, cantools {cantools.__version__}")
    ratios = ("cantools/layout", "lean/layout", "lean/framed")
    print(
        f"{'message':<16}"
        + "".join(f"{v:>14}" for v in VARIANTS)
        + "".join(f"{v:>17}" for v in ratios)
    )

    def row(label: str, r: Mapping[str, float]) -> str:
        out = f"{label:<16}" + "".join(f"{r[v]:>14.2f}" for v in VARIANTS)
        out += f"{r['cantools'] / r['fast layout']:>16.1f}x"
        out += f"{r['cantools lean'] / r['fast layout']:>16.1f}x"
        out += f"{r['cantools lean'] / r['fast framed']:>16.1f}x"
        return out

    for name, r in results.items():
        print(row(name, r))
    print(row("mean", {v: statistics.fmean(r[v] for r in results.values()) for v in VARIANTS}))

    cycle = run_cycle(args.number // 4, args.repeat)
    print()
    print("one control cycle (2 frames sent, 3 received), µs:")
    print(
        f"  cantools lean {cycle['cantools lean']:.2f}   fast framed {cycle['fast framed']:.2f}"
        f"   ratio {cycle['cantools lean'] / cycle['fast framed']:.1f}x"
        f"   ({100 * cycle['fast framed'] / 4000:.2f} % of the 4 ms period)"
    )


if __name__ == "__main__":
    main()
