"""The fuzz tests silence the decoders' per-frame warnings, for their own duration only."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import fuzz_targets as ft  # noqa: E402


@pytest.fixture(autouse=True)
def _quiet_decoder_logs() -> Iterator[None]:
    old = ft.quiet_logs()
    yield
    ft.restore_logs(old)
