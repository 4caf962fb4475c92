"""Regenerate the configuration reference in README.md from the navd.config sections.

The `[engine] filter` choices come from the filter registry (navd/estimation/filters/registry.py).

Run: python tools/update_readme_config.py   (tests/test_readme.py checks it is current)
"""

from __future__ import annotations

import re
from pathlib import Path

from navd.config import reference_markdown

README = Path(__file__).resolve().parent.parent / "README.md"
BEGIN, END = "<!-- CONFIG-REFERENCE:BEGIN -->", "<!-- CONFIG-REFERENCE:END -->"


def render(text: str) -> str:
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    return pattern.sub(lambda _m: f"{BEGIN}\n{reference_markdown().strip()}\n\n{END}", text)


if __name__ == "__main__":
    README.write_text(render(README.read_text(encoding="utf-8")), encoding="utf-8")
    print(f"updated {README}")
