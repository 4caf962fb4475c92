"""The README's contracts: two quick-start commands, the CI test command, the config reference."""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _quick_start_commands() -> list[str]:
    section = README.split("## Quick start", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "Quick start has no sh code block"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_quick_start_is_two_commands_demo_and_tests() -> None:
    cmds = _quick_start_commands()
    assert len(cmds) == 2, cmds
    assert cmds[0].endswith("navd demo --duration 60") and "pip install -e ." in cmds[0]
    assert cmds[1].endswith("&& pytest")


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    test_cmd = _quick_start_commands()[1]
    assert test_cmd in ci.splitlines(), ".ci/run must run the README's test command verbatim"


def test_config_reference_is_current() -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    from update_readme_config import render

    assert render(README) == README, "README config reference is stale: run python tools/update_readme_config.py"


def test_linked_docs_exist() -> None:
    for target in re.findall(r"\]\(((?:docs|firmware_interface|bench)/[^)#]+)", README):
        assert (ROOT / target).exists(), target
