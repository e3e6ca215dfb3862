"""The Foxglove layout in docs/ only plots fields that the recording really has."""

from __future__ import annotations

import json
import re

from airspring_rt.app.lockstep import _PLANT_SCHEMA, _report_schema
from tests.conftest import ROOT


def test_layout_paths_exist_in_the_schemas() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    fields = {
        "/airspring/cycle": set(_report_schema()["properties"]),
        "/sim/plant": set(_PLANT_SCHEMA["properties"]),
    }
    paths = re.findall(r'"value": "([^"]+)"', json.dumps(layout))
    assert paths
    for p in paths:
        topic, _, field = p.rpartition(".")
        assert topic in fields, p
        assert field in fields[topic], p
    # every panel referenced in the layout tree has a config
    used = set(
        re.findall(
            r'"((?:Plot|StateTransitions|RawMessages|Log)![a-z]+)"', json.dumps(layout["layout"])
        )
    )
    assert used == set(layout["configById"])
