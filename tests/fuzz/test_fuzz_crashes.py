"""Every input the fuzzers found failing (tests/data/fuzz_crashes/<target>/) stays a regression case.

``bench/fuzz.py`` saves them; the ones of a bug not fixed yet are listed in
tests/data/fuzz_crashes/known_bugs.json (file -> bug id in docs/reliability.md) and expected
to fail until the fix lands; every other saved input must pass all properties.
"""

from __future__ import annotations

import json

import fuzz_targets as ft
import pytest

KNOWN_FILE = ft.CRASHES_DIR / "known_bugs.json"
KNOWN: dict[str, str] = json.loads(KNOWN_FILE.read_text()) if KNOWN_FILE.exists() else {}

CASES = [pytest.param(t, p, id=f"{t}/{p.name}",
                      marks=[pytest.mark.xfail(reason=f"known bug {KNOWN[f'{t}/{p.name}']}", strict=False)]
                      if f"{t}/{p.name}" in KNOWN else [])
         for t in ft.TARGETS for p in ft.crashes(t)]


def replay(target: str, data: bytes) -> None:
    """The long run's checks for one input: the target's properties, and the splice for streams."""
    ft.CHECKS[target](data)
    if target in ft.STREAM_TARGETS:
        ft.check_spliced(target, data)


@pytest.mark.parametrize(("target", "path"), CASES)
def test_saved_failing_input(target: str, path: object) -> None:
    from pathlib import Path

    assert isinstance(path, Path)
    replay(target, path.read_bytes())


def test_known_bugs_name_saved_inputs() -> None:
    for key in KNOWN:
        target, _, name = key.partition("/")
        assert (ft.CRASHES_DIR / target / name).is_file(), f"{KNOWN_FILE.name} names a missing input {key}"


@pytest.mark.xfail(reason="known finding F3 (docs/reliability.md): the samples of a burst that arrives faster "
                   "than the IMU rate (bytes buffered before the port opened) all get the same time", strict=False)
@pytest.mark.parametrize("target", ["sdk", "legacy"])
def test_imu_burst_at_open_gets_increasing_times(target: str) -> None:
    data = ft.seeds(target)[0]
    dec = ft.decoder(target)
    out = dec.feed(data[:1000], 1000.0) + dec.feed(data[1000:], 1000.0 + len(data) / ft.BYTE_RATE[target])
    out += dec.flush(1001.0)
    ts = [s.t for s in out]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False)), "equal IMU sample times in a burst"
