"""firmware_interface is the wire codec alone: standard library only, and so are its tests."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "firmware_interface"
TEST_ALLOWED = {"pytest", "firmware_interface"}

# Run in an isolated interpreter (-I -S: no site-packages, no PYTHONPATH, no user site) that sees only the
# repository: importing every module must load nothing outside the standard library and the package.
PROBE = """
import importlib, json, pkgutil, sys
sys.path.insert(0, sys.argv[1])
before = set(sys.modules)
import firmware_interface
for m in pkgutil.iter_modules(firmware_interface.__path__, "firmware_interface."):
    importlib.import_module(m.name)
loaded = sorted(set(sys.modules) - before)
print(json.dumps({"loaded": loaded, "site": [p for p in sys.path if "site-packages" in p]}))
"""


def test_every_module_imports_with_the_standard_library_alone() -> None:
    out = subprocess.run([sys.executable, "-I", "-S", "-c", PROBE, str(ROOT)], capture_output=True, text=True,
                         timeout=60, cwd="/")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["site"] == []  # the probe really had no third-party packages
    loaded = doc["loaded"]
    ours = [m for m in loaded if m.split(".")[0] == "firmware_interface"]
    assert len(ours) == 1 + len(list(PACKAGE.glob("[!_]*.py")))  # the package and each module
    foreign = [m for m in loaded if m.split(".")[0] not in sys.stdlib_module_names and m not in ours]
    assert foreign == []


def _imported_roots(path: Path) -> set[str]:
    roots: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            roots.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_codec_modules_and_their_tests_import_only_the_standard_library() -> None:
    files = [*PACKAGE.glob("*.py"), *Path(__file__).parent.glob("test_fi_*.py")]
    assert len(files) > 8
    for f in files:
        allowed = TEST_ALLOWED if f.name.startswith("test_") else {"firmware_interface"}
        foreign = {r for r in _imported_roots(f) if r not in sys.stdlib_module_names and r not in allowed}
        assert not foreign, f"{f.name} imports {sorted(foreign)}"
