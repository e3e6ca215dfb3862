"""The stand's systemd units verify cleanly and the daemon's unit is locked down (≤ 2.2)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNITS = ["airspringd.service", "airspring-sim.service"]

pytestmark = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed"
)


def _copy_with_existing_exec(unit: str, tmp: Path) -> Path:
    """verify also checks that ExecStart exists; point it at this interpreter (the unit's other
    lines are checked as written)."""
    text = (ROOT / "systemd" / unit).read_text()
    text = re.sub(r"^ExecStart=(\S+)", f"ExecStart={sys.executable}", text, flags=re.M)
    out = tmp / unit
    out.write_text(text)
    return out


@pytest.mark.parametrize("unit", UNITS)
def test_verify_is_clean(unit: str, tmp_path: Path) -> None:
    path = _copy_with_existing_exec(unit, tmp_path)
    res = subprocess.run(
        ["systemd-analyze", "verify", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    noise = [ln for ln in (res.stdout + res.stderr).splitlines() if ln.strip()]
    assert res.returncode == 0 and not noise, noise


@pytest.mark.parametrize(
    ("unit", "limit"), [("airspringd.service", 2.2), ("airspring-sim.service", 2.2)]
)
def test_security_exposure(unit: str, limit: float, tmp_path: Path) -> None:
    path = _copy_with_existing_exec(unit, tmp_path)
    res = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", res.stdout + res.stderr)
    assert m, res.stdout + res.stderr
    assert float(m.group(1)) <= limit


def test_networkd_file_sets_the_configured_bitrate() -> None:
    import yaml

    bitrate = yaml.safe_load((ROOT / "config" / "langley.yaml").read_text())["can"]["bitrate"]
    text = (ROOT / "systemd" / "80-can0.network").read_text()
    assert f"BitRate={bitrate}" in text and "Name=can0" in text
