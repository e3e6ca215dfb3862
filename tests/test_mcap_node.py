"""Our MCAP files open in an independent reader: @mcap/core under Node (what Foxglove uses).

The test set-up fetches @mcap/core and @mcap/support from the npm registry into
``.cache/node`` once; it is skipped, with the reason, where Node or npm is missing or the
registry cannot be reached.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.conftest import ROOT

NODE_DIR = ROOT / ".cache" / "node"
SCRIPT = ROOT / "tests" / "node" / "validate_mcap.mjs"


@pytest.fixture(scope="module")
def node_reader() -> Path:
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node/npm not installed")
    if not (NODE_DIR / "node_modules" / "@mcap" / "core").is_dir():
        NODE_DIR.mkdir(parents=True, exist_ok=True)
        res = subprocess.run(
            ["npm", "install", "--silent", "--no-audit", "--no-fund", "--prefix", str(NODE_DIR),
             "@mcap/core@2", "@mcap/support@1"],
            capture_output=True, text=True, timeout=300, check=False,
        )  # fmt: skip
        if res.returncode != 0:
            pytest.skip(f"npm install @mcap/core failed: {res.stderr.strip()[:200]}")
    dst = NODE_DIR / SCRIPT.name
    shutil.copyfile(SCRIPT, dst)  # so that Node resolves @mcap/* from NODE_DIR/node_modules
    return dst


def _validate(script: Path, mcap: Path, *args: str) -> dict[str, object]:
    res = subprocess.run(
        ["node", str(script), str(mcap), *args], capture_output=True, text=True, timeout=120,
        check=False,
    )  # fmt: skip
    out: dict[str, object] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def test_scenario_recording_opens_in_mcap_core(node_reader: Path, tmp_path: Path) -> None:
    from airspring_rt.app.cli import main

    out = tmp_path / "run"
    scenario = ROOT / "tests" / "scenarios" / "step_type1.yaml"
    assert main(["scenario", "run", str(scenario), "--out", str(out), "--quiet"]) == 0
    res = _validate(node_reader, out / "run.mcap")
    assert res["ok"], res
    counts = res["counts"]
    assert isinstance(counts, dict)
    n = json.loads((out / "summary.json").read_text())["cycles"]
    assert counts["/airspring/cycle"] == n and counts["/sim/plant"] == n


def test_crashed_file_reads_in_stream_mode(node_reader: Path, tmp_path: Path) -> None:
    """A file cut mid-way (as a crash leaves it) reads up to the cut in the stream reader."""
    from drivers.recorder import McapRecorder, schema_for_fields

    path = tmp_path / "crash.mcap"
    rec = McapRecorder(path, flush_interval_s=0.0, fsync=False)
    rec.register("/t", "T", schema_for_fields({"i": int}))
    for i in range(20_000):
        rec.write("/t", i, {"i": i})
    rec.flush()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    res = _validate(node_reader, cut, "--stream")
    assert res["ok"], res
    counts = res["counts"]
    assert isinstance(counts, dict) and 0 < int(counts["/t"]) < 20_000
