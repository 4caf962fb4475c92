"""Compare two `navd evaluate --json` outputs, ignoring timing fields; exit 1 on any difference.

    python tools/compare_evaluations.py BEFORE.json AFTER.json

The safety net of every refactoring: the same cases and figures before and after.
"""

from __future__ import annotations

import json
import sys
from typing import Any

TIMING = {"wall_s", "cpu_s", "realtime_factor", "realtime_factor_cpu", "jobs"}
def walk(a: Any, b: Any, p: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in TIMING:
                continue
            if k not in a or k not in b:
                out.append(f"{p}/{k}: only in {'new' if k in b else 'old'}")
                continue
            walk(a[k], b[k], f"{p}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{p}: len {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            walk(x, y, f"{p}[{i}]", out)
    elif a != b and not (isinstance(a, float) and isinstance(b, float) and a != a and b != b):
        out.append(f"{p}: {a!r} != {b!r}")


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    with open(argv[0]) as fa, open(argv[1]) as fb:
        a, b = json.load(fa), json.load(fb)
    out: list[str] = []
    walk(a, b, "", out)
    for line in out[:40]:
        print(line)
    print(f"{len(out)} differences")
    return 1 if out else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
