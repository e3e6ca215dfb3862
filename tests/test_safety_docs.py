"""docs/SAFETY.md's tables are generated from the code and must agree with it."""

from __future__ import annotations

from airspring_rt.app.safety_docs import render
from airspring_rt.safety.table import NAMES


def test_safety_md_is_generated_from_the_code() -> None:
    old, new = render()
    assert old == new, "docs/SAFETY.md is out of date: run python -m airspring_rt.app.safety_docs"
    for name in NAMES:
        assert f"`{name}`" in old
