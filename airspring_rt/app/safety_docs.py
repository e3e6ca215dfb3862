"""``python -m airspring_rt.app.safety_docs [--check]``: rewrite (or check) the generated
tables of docs/SAFETY.md from the code, for the Langley stand (config/langley.yaml)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from airspring_rt.app.config_loader import load_config
from airspring_rt.safety.docs import apply_blocks, generated_blocks

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "SAFETY.md"
CONFIG = ROOT / "config" / "langley.yaml"


def render() -> tuple[str, str]:
    text = DOC.read_text(encoding="utf-8")
    return text, apply_blocks(text, generated_blocks(load_config(CONFIG)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--check", action="store_true", help="exit 1 if the file is out of date")
    args = ap.parse_args(argv)
    old, new = render()
    if args.check:
        if old != new:
            sys.stderr.write(
                "docs/SAFETY.md is out of date: python -m airspring_rt.app.safety_docs\n"
            )
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
