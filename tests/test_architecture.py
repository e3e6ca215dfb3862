"""The architecture rules that import-linter enforces stay complete as the code grows."""

from __future__ import annotations

import pkgutil
import tomllib
from pathlib import Path

import airspring_rt

ROOT = Path(__file__).resolve().parents[1]


def _contracts() -> list[dict[str, object]]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contracts: list[dict[str, object]] = data["tool"]["importlinter"]["contracts"]
    return contracts


def test_every_core_module_is_under_the_no_io_contract() -> None:
    """A new module in airspring_rt (outside app/) must be listed in the core contract."""
    core = next(c for c in _contracts() if str(c["name"]).startswith("The core"))
    listed = set(core["source_modules"])  # type: ignore[arg-type]
    found = {"airspring_rt"}
    for info in pkgutil.walk_packages(airspring_rt.__path__, "airspring_rt."):
        if info.name == "airspring_rt.app" or info.name.startswith("airspring_rt.app."):
            continue
        found.add(info.name)
    assert found <= listed, f"add to the core contract in pyproject.toml: {sorted(found - listed)}"


def test_core_contract_forbids_the_io_libraries() -> None:
    core = next(c for c in _contracts() if str(c["name"]).startswith("The core"))
    forbidden = set(core["forbidden_modules"])  # type: ignore[arg-type]
    for lib in ("can", "cantools", "pymavlink", "mcap", "structlog", "yaml", "threading", "socket"):
        assert lib in forbidden
