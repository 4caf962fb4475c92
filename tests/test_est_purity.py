"""navd.estimation is pure: no I/O, clock, asyncio, serial, zenoh or mcap (checked by import inspection)."""

from __future__ import annotations

import ast
from pathlib import Path

import navd.estimation

FORBIDDEN = {
    "asyncio", "serial", "serial_asyncio", "serial_asyncio_fast", "zenoh", "mcap", "socket", "time", "datetime",
    "os", "io", "pathlib", "subprocess", "threading", "multiprocessing", "logging", "can", "cantools", "pynmea2",
    "tomllib", "shutil", "select", "signal", "sys", "random",
}
FORBIDDEN_CALLS = {"open", "print", "input"}
# what the library may import from the rest of navd: the pure data model
ALLOWED_NAVD = ("navd.estimation", "navd.model.samples", "navd.model.constants", "navd.model.fast_init")
# the engine is where the configuration meets the library: the engine reads its sections and the
# supervisor builds each filter's parameters (navd.config.filter_params); loader.py is the engine picker
SEAM = {"engine/engine.py": {"navd.config"}, "engine/supervisor.py": {"navd.config"},
        "engine/loader.py": {"navd.config", "logging"}}


def _modules() -> list[Path]:
    root = Path(navd.estimation.__file__).parent
    return sorted(p for p in root.rglob("*.py"))


def test_estimation_modules_import_nothing_impure() -> None:
    files = _modules()
    assert len(files) >= 10
    root_dir = Path(navd.estimation.__file__).parent
    bad: list[str] = []
    for path in files:
        seam = SEAM.get(path.relative_to(root_dir).as_posix(), set())
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for n in names:
                root = n.split(".")[0]
                if n in seam:
                    continue
                if root in FORBIDDEN:
                    bad.append(f"{path.name}: import {n}")
                if n.startswith("navd.") and not n.startswith(ALLOWED_NAVD):
                    bad.append(f"{path.name}: import {n} (outside the estimation library)")
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FORBIDDEN_CALLS:
                bad.append(f"{path.name}:{node.lineno}: call {node.func.id}()")
    assert not bad, bad


def test_inspection_catches_a_forbidden_import(tmp_path: Path) -> None:
    src = "import time\nfrom mcap.reader import make_reader\n"
    tree = ast.parse(src)
    roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    roots |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert roots <= FORBIDDEN and roots == {"time", "mcap"}


def test_filters_never_see_the_config() -> None:
    """No filter module names the Config (its parameters come in FilterSetup.params)."""
    import dataclasses

    from navd.estimation.base import FilterSetup

    assert "config" not in {f.name for f in dataclasses.fields(FilterSetup)}
    filters = Path(navd.estimation.__file__).parent / "filters"
    bad = [p.name for p in filters.rglob("*.py")
           if any(w in p.read_text(encoding="utf-8") for w in ("setup.config", "hasattr(", "getattr(cfg"))]
    assert not bad, bad
