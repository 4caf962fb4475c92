"""Write the configuration keys an analysis determined: as a TOML section, or merged into a file.

Merging replaces the keys inside the section's table and keeps every other line (comments,
other sections) as it was; the result is validated with :func:`navd.config.loads` before the
file is replaced, so a command never leaves a configuration navd would refuse.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Any

from navd import config as cfg
from navd.model.errors import UsageError


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(f"{v:.6g}"))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def render_section(section: str, values: dict[str, Any], comment: str = "") -> str:
    lines = [f"# {comment}"] if comment else []
    lines.append(f"[{section}]")
    lines += [f"{k} = {_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def merge_section(text: str, section: str, values: dict[str, Any]) -> str:
    """TOML text with ``values`` set in ``[section]`` (added at the end when absent)."""
    lines = text.splitlines()
    header = re.compile(r"^\s*\[([^\]]+)\]\s*(#.*)?$")
    start = end = None
    for i, line in enumerate(lines):
        m = header.match(line)
        if m and start is None and m.group(1).strip() == section:
            start = i
        elif m and start is not None:
            end = i
            break
    if start is None:
        body = text.rstrip("\n")
        return (body + "\n\n" if body else "") + render_section(section, values)
    stop = end if end is not None else len(lines)
    todo = dict(values)
    block = []
    for line in lines[start + 1 : stop]:
        key = line.split("=", 1)[0].strip() if "=" in line and not line.lstrip().startswith("#") else None
        if key in todo:
            block.append(f"{key} = {_value(todo.pop(key))}")
        else:
            block.append(line)
    # new keys go after the last non-blank line of the table
    while block and not block[-1].strip():
        block.pop()
    block += [f"{k} = {_value(v)}" for k, v in todo.items()]
    tail = lines[stop:]
    out = [*lines[: start + 1], *block, *([""] if tail else []), *tail]
    return "\n".join(out) + "\n"


def write_section(target: str, section: str, values: dict[str, Any], comment: str = "") -> str:
    """``target`` "-": print the section to stdout; a path: merge it into that TOML file.

    Returns a one-line description of what was done.
    """
    text = render_section(section, values, comment)
    cfg.loads(text, f"[{section}] written by navd")  # our own keys must validate
    if target == "-":
        sys.stdout.write(text)
        return f"[{section}] printed"
    p = Path(target)
    try:
        old = p.read_text(encoding="utf-8") if p.exists() else ""
    except OSError as e:
        raise UsageError(f"cannot read {p}: {e.strerror or e}") from None
    new = merge_section(old, section, values)
    cfg.loads(new, str(p))  # raises ConfigError naming the key if the merge broke it
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(new, encoding="utf-8")
        os.replace(tmp, p)
    except OSError as e:
        raise UsageError(f"cannot write {p}: {e.strerror or e}") from None
    return f"[{section}] written to {p}"
