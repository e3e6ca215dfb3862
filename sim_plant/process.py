"""``airspring-sim``: the simulated plant and its CAN nodes as a standalone process.

For two-process rigs (a stand computer against a simulator computer, or two processes in a
network namespace over python-can's ``udp_multicast``): builds a
:class:`~sim_plant.stand.SimulatedStand` from the configuration, puts
:class:`~sim_plant.ecus.SimulatedEcus` (``--protocol dbc``) or the CiA 401 devices of the node
table, :class:`~sim_plant.canopen_nodes.SimulatedCanopenNodes` (``--protocol canopen``), on the
chosen interface and runs them in real time until
SIGTERM/SIGINT (or ``--duration``), then shuts the bus down and exits 0.

The bus is opened with ``can.Bus(..., ignore_config=True)`` so no ``~/.canrc`` or environment
variable changes it behind the operator's back. ``udp_multicast`` multicasts: run it only inside
a network namespace made for the purpose (``docs/CAN.md``, ``shared/FACTS.md``), never in the
host namespace.

Exit codes: 0 after a clean stop, 2 for bad arguments or configuration, 1 when the bus cannot be
opened.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import can

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.units import QuantityError, parse_quantity
from airspring_rt.errors import AirspringError
from drivers.can_codec import FrameCodec
from sim_plant.canopen_nodes import SimulatedCanopenNodes
from sim_plant.ecus import SimulatedEcus
from sim_plant.stand import SimulatedStand

__all__ = ["build_parser", "main"]

_log = logging.getLogger("airspring.sim")
_REPO_CONFIG = Path(__file__).resolve().parents[1] / "config"
_INTERFACES = ("virtual", "udp_multicast", "socketcan")


def _default_config() -> Path:
    local = Path("config/sim.yaml")
    return local if local.exists() else _REPO_CONFIG / "sim.yaml"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="airspring-sim",
        description="The simulated air-spring stand and its ADC, VALVE and IO CAN nodes.",
    )
    p.add_argument("--config", type=Path, default=None, help="stand config (config/sim.yaml)")
    p.add_argument("--dbc", type=Path, default=None, help="frame map (airspring.dbc by the config)")
    p.add_argument("--interface", choices=_INTERFACES, default=None, help="default: can.interface")
    p.add_argument("--channel", default=None, help="default: can.channel of the config")
    p.add_argument(
        "--protocol",
        choices=("dbc", "canopen"),
        default=None,
        help="dbc: the project's nodes; canopen: CiA 401 devices of can.canopen "
        "(default: can.protocol of the config)",
    )
    p.add_argument("--weight", default=None, help='vehicle weight with unit, e.g. "41500 lb"')
    p.add_argument("--start", choices=("at_height", "on_stops"), default=None)
    p.add_argument("--seed", type=int, default=None, help="default: sim.seed of the config")
    p.add_argument("--duration", type=float, default=None, help="seconds; default: until SIGTERM")
    p.add_argument("--status-file", type=Path, default=None, help="JSON counters, written on exit")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return p


def _find_dbc(config_path: Path) -> Path:
    beside = config_path.parent / "airspring.dbc"
    return beside if beside.exists() else _REPO_CONFIG / "airspring.dbc"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulator; returns the exit code (see the module docstring)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    config_path: Path = args.config or _default_config()
    try:
        cfg = load_config(config_path)
        weight_n = (
            parse_quantity(args.weight, "N", weight=True) if args.weight is not None else None
        )
        protocol: str = args.protocol or cfg.can.protocol
        if protocol == "canopen" and cfg.can.canopen is None:
            raise AirspringError(f"{config_path}: can.canopen: missing (--protocol canopen)")
        codec = FrameCodec.from_dbc(args.dbc or _find_dbc(config_path))
    except (AirspringError, QuantityError, OSError) as exc:
        _log.error("%s", exc)
        return 2
    interface: str = args.interface or cfg.can.interface
    channel: str = args.channel or cfg.can.channel
    seed = args.seed if args.seed is not None else (cfg.sim.seed if cfg.sim else 0)
    stand = SimulatedStand(cfg, weight_n=weight_n, start=args.start, seed=seed)
    try:
        bus = can.Bus(interface=interface, channel=channel, ignore_config=True)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        _log.error("cannot open %s bus %r: %s", interface, channel, exc)
        return 1

    stop = threading.Event()
    previous: dict[signal.Signals, Any] = {}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        _log.info("signal %d: stopping", signum)
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, on_signal)

    ecus: SimulatedEcus | SimulatedCanopenNodes
    if protocol == "canopen":
        ecus = SimulatedCanopenNodes(stand, bus, cfg, period_ns=cfg.control.period_ns)
    else:
        ecus = SimulatedEcus(stand, bus, codec, period_ns=cfg.control.period_ns, seed=seed)
    end_ns: int | None = None

    def on_period(now_ns: int) -> None:
        nonlocal end_ns
        if args.duration is None:
            return
        if end_ns is None:
            end_ns = now_ns + round(args.duration * 1e9)
        elif now_ns >= end_ns:
            stop.set()

    _log.info(
        "simulating %s on %s:%s, %.0f Hz, weight %.0f N, start %s",
        cfg.stand_id, interface, channel, cfg.control.loop_rate_hz, stand.state.weight_n,
        args.start or (cfg.sim.start if cfg.sim else "at_height"),
    )  # fmt: skip
    t0 = time.monotonic_ns()
    try:
        ecus.run_realtime(stop, on_period=on_period)
    finally:
        bus.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall_s = (time.monotonic_ns() - t0) / 1e9
    status = {
        "config": str(config_path),
        "protocol": protocol,
        "interface": interface,
        "channel": channel,
        "period_ns": cfg.control.period_ns,
        "wall_s": wall_s,
        "sim_t_s": stand.t_s,
        "counters": ecus.counters(),
        "truth": {k: v for k, v in stand.truth().items() if isinstance(v, int | float | bool)},
    }
    if isinstance(ecus, SimulatedCanopenNodes):
        status["outputs"] = ecus.output_values()
    _log.info(
        "stopped after %.2f s: %d periods, %d skipped",
        wall_s, ecus.realtime.periods, ecus.realtime.skipped_periods,
    )  # fmt: skip
    if args.status_file is not None:
        try:
            args.status_file.write_text(json.dumps(status, indent=2) + "\n")
        except OSError as exc:
            _log.error("cannot write %s: %s", args.status_file, exc)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
