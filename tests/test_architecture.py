"""The import direction between packages (docs/architecture.md, "The rules"), read with ``ast``.

Every import counts: module level, inside functions, under ``if TYPE_CHECKING`` and
``importlib.import_module("...")`` with a constant name.  A failing rule prints every violation as
``file:line: module imports name (rule)``.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("navd", "drivers", "emulators", "firmware_interface")
STDLIB = frozenset(sys.stdlib_module_names) | {"__future__"}

# Modules whose job is a clock or I/O: nothing in navd.estimation may import them.
IO_AND_CLOCK = ("asyncio", "threading", "multiprocessing", "socket", "selectors", "time", "zenoh", "mcap",
                "serial", "can", "cantools", "subprocess", "signal")
NOT_FROM_ESTIMATION = (*IO_AND_CLOCK, "navd.daemon", "navd.recording", "navd.study", "navd.cli",
                       "navd.importers", "navd.analysis", "drivers", "emulators", "firmware_interface")

# Known violations of today's code, each with the one who must remove it: (rule, file, imported name).
# The lead resolves them at merge; an entry that no longer occurs fails test_known_exceptions_still_occur.
KNOWN_EXCEPTIONS: set[tuple[str, str, str]] = set()


@dataclass(frozen=True)
class Import:
    file: str  # relative to the repository root
    line: int
    importer: str  # dotted module name of the importing file
    name: str  # dotted name imported (resolved: relative imports made absolute, submodules found)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.importer} imports {self.name}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_module(dotted: str) -> bool:
    p = ROOT.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def imports_of(path: Path) -> Iterator[Import]:
    rel = path.relative_to(ROOT).as_posix()
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=rel)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield Import(rel, node.lineno, me, a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            for a in node.names:
                sub = f"{base}.{a.name}"
                yield Import(rel, node.lineno, me, sub if a.name != "*" and is_module(sub) else base)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id in ("import_module", "__import__")))):
            yield Import(rel, node.lineno, me, node.args[0].value)


def all_imports() -> list[Import]:
    out: list[Import] = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out.extend(imports_of(path))
    return out


IMPORTS = all_imports()


def under(name: str, *prefixes: str) -> bool:
    """``name`` is one of ``prefixes`` or inside one of them (``navd.daemon`` covers ``navd.daemon.hub``)."""
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def is_stdlib(name: str) -> bool:
    return name.split(".")[0] in STDLIB


# rule name -> (which importers it applies to, which imported names break it)
Rule = tuple[Callable[[str], bool], Callable[[str], bool]]
RULES: dict[str, Rule] = {
    "firmware_interface imports only the standard library": (
        lambda m: under(m, "firmware_interface"),
        lambda n: not (is_stdlib(n) or under(n, "firmware_interface")),
    ),
    "navd.model imports nothing of the project outside navd.model": (
        lambda m: under(m, "navd.model"),
        lambda n: under(n, "navd", *PACKAGES[1:]) and not under(n, "navd.model"),
    ),
    "navd.estimation imports only stdlib, numpy, scipy, navd.estimation, navd.model": (
        lambda m: under(m, "navd.estimation") and not under(m, "navd.estimation.engine"),
        lambda n: not (is_stdlib(n) or under(n, "numpy", "scipy", "navd.estimation", "navd.model")),
    ),
    "navd.estimation.engine imports only stdlib, numpy, scipy, navd.estimation, navd.model, navd.config": (
        lambda m: under(m, "navd.estimation.engine"),
        lambda n: not (is_stdlib(n) or under(n, "numpy", "scipy", "navd.estimation", "navd.model", "navd.config")),
    ),
    "navd.estimation imports no I/O, no clock, no daemon, study, recording, cli, drivers or emulators": (
        lambda m: under(m, "navd.estimation"),
        lambda n: under(n, *NOT_FROM_ESTIMATION),
    ),
    "drivers import no navd.daemon, navd.study, navd.estimation or emulators": (
        lambda m: under(m, "drivers"),
        lambda n: under(n, "navd.daemon", "navd.study", "navd.estimation", "emulators"),
    ),
    "only navd.cli imports navd.daemon": (
        lambda m: not under(m, "navd.daemon", "navd.cli"),
        lambda n: under(n, "navd.daemon"),
    ),
}


def violations(rule: str) -> list[Import]:
    applies, breaks = RULES[rule]
    return [i for i in IMPORTS if applies(i.importer) and breaks(i.name)
            and (rule, i.file, i.name) not in KNOWN_EXCEPTIONS]


def test_the_scanner_sees_every_kind_of_import(tmp_path: Path) -> None:
    # the rules can fail: the scanner resolves relative, function-level and from-package imports
    found = {(i.importer, i.name) for i in IMPORTS}
    assert ("navd.daemon.service", "navd.daemon.hub") in found  # module level
    assert ("navd.daemon.events_worker", "navd.analysis.events") in found  # inside a function
    assert ("navd.estimation.engine.engine", "navd.model.samples") in found
    assert not any(i.name.startswith(".") for i in IMPORTS)
    assert len(IMPORTS) > 300
    assert RULES["only navd.cli imports navd.daemon"][1]("navd.daemon.hub")
    assert RULES["navd.estimation imports no I/O, no clock, no daemon, study, recording, cli, drivers or emulators"][
        0]("navd.estimation.filters.pf")


def test_relative_and_dynamic_imports_are_resolved(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = tmp_path / "navd" / "estimation"
    pkg.mkdir(parents=True)
    (tmp_path / "navd" / "__init__.py").write_text("")
    (tmp_path / "navd" / "daemon.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "bad.py").write_text(
        "from .. import daemon\n"
        "def f():\n    import time\n    return time\n"
        "import importlib\nimportlib.import_module('zenoh')\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    got = sorted((i.line, i.name) for i in imports_of(pkg / "bad.py"))
    assert got == [(1, "navd.daemon"), (3, "time"), (5, "importlib"), (6, "zenoh")]


@pytest.mark.parametrize("rule", list(RULES))
def test_import_direction(rule: str) -> None:
    bad = violations(rule)
    assert not bad, f"{rule}:\n" + "\n".join(str(i) for i in bad)


def test_known_exceptions_still_occur() -> None:
    """An exception that was fixed must leave the list (so the list never hides a new violation)."""
    seen = {(r, i.file, i.name) for r, (applies, breaks) in RULES.items() for i in IMPORTS
            if applies(i.importer) and breaks(i.name)}
    assert not KNOWN_EXCEPTIONS - seen, sorted(KNOWN_EXCEPTIONS - seen)
