"""Corrupted NMEA streams never give a corrupt fix.

Property: corrupt a valid stream at random (byte substitutions, deletions and insertions,
cut lines that run into the next one, dropped lines, garbage lines, duplicated lines;
at most one fault per sentence) and decode it in random chunks: every fix that comes out
equals the clean stream's fix of the same epoch, field by field, except that a field may
be missing (its sentence was lost).

Limit (documented in docs/gnss.md): NMEA's 8-bit XOR checksum detects every single-byte
error in a sentence, but not every multi-byte one (e.g. deleting two equal characters), so
the property is stated for one fault per sentence.  A spliced line that ends in another
sentence's checksum passes with probability 1/256 (the isync log shows real ones: all caught).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from drivers.nmea import NmeaDecoder, NmeaOptions
from emulators.nmea import epochs_from_fixes, fixes_from_recording
from navd.model.samples import GnssFix

DATA = Path(__file__).parent / "data" / "gpsd"
# Fields a damaged stream may only drop, never alter.  Not the stds (h_std_m, v_std_m): they come from GST
# when it survives and from DOP x UERE when it is lost, so losing a sentence legitimately changes them.
FIELDS = ("quality", "lat_deg", "lon_deg", "alt_m", "alt_msl_m", "t_utc", "tod_utc_s", "speed_mps",
          "course_deg", "vel_ne_mps", "hdop", "num_sats")


def _synth_lines() -> list[bytes]:
    fixes = fixes_from_recording(None)[200:215]  # a moving part of the bundled drive
    return [ln for ep in epochs_from_fixes(fixes) for ln in ep.lines]


def _log_lines(name: str) -> list[bytes]:
    return [ln + b"\r\n" for ln in (DATA / name).read_bytes().splitlines() if ln.startswith(b"$")]


STREAMS = {
    "synth": _synth_lines(),
    "bu353s4": _log_lines("bu353s4.log"),
    "neo-m8n": _log_lines("neo-m8n.log")[:120],
}


def decode(data: bytes, cuts: list[int]) -> tuple[list[GnssFix], dict[str, int | float]]:
    dec = NmeaDecoder(NmeaOptions())
    out: list[GnssFix] = []
    pos = 0
    for i, c in enumerate(sorted(set(cuts)) + [len(data)]):
        out += dec.feed(data[pos:c], float(i))
        pos = c
    return out + dec.flush(), dec.counters()


CLEAN = {k: decode(b"".join(v), [])[0] for k, v in STREAMS.items()}


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=0, abs_tol=1e-9)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def check_no_corrupt_fix(fixes: list[GnssFix], clean: list[GnssFix]) -> None:
    by_tod: dict[float, list[GnssFix]] = {}
    for f in clean:
        assert f.tod_utc_s is not None
        by_tod.setdefault(f.tod_utc_s, []).append(f)
    for f in fixes:
        assert f.tod_utc_s in by_tod, f"fix at a time the clean stream never had: {f}"
        ok = False
        for ref in by_tod[f.tod_utc_s]:
            if all(getattr(f, k) is None or _same(getattr(f, k), getattr(ref, k)) for k in FIELDS if k != "quality"):
                ok = f.quality == ref.quality or f.quality == 0 and f.lat_deg is None
            if ok:
                break
        assert ok, f"corrupt fix {f}\nclean: {by_tod[f.tod_utc_s]}"
        if f.quality == 0:
            assert f.lat_deg is None and f.lon_deg is None


fault = st.one_of(
    st.tuples(st.just("sub"), st.integers(0, 200), st.integers(0, 255)),
    st.tuples(st.just("del"), st.integers(0, 200), st.just(0)),
    st.tuples(st.just("ins"), st.integers(0, 200), st.integers(0, 255)),
    st.tuples(st.just("cut"), st.integers(1, 200), st.just(0)),
    st.tuples(st.just("drop"), st.just(0), st.just(0)),
    st.tuples(st.just("dup"), st.just(0), st.just(0)),
    st.tuples(st.just("garbage"), st.integers(1, 300), st.integers(0, 2**31)),
)


def apply(lines: list[bytes], faults: dict[int, tuple[str, int, int]]) -> bytes:
    out = []
    for i, ln in enumerate(lines):
        if i not in faults:
            out.append(ln)
            continue
        kind, pos, val = faults[i]
        body = ln.rstrip(b"\r\n")
        p = pos % max(1, len(body))
        if kind == "sub":
            out.append(body[:p] + bytes([val]) + body[p + 1 :] + b"\r\n")
        elif kind == "del":
            out.append(body[:p] + body[p + 1 :] + b"\r\n")
        elif kind == "ins":
            out.append(body[:p] + bytes([val]) + body[p:] + b"\r\n")
        elif kind == "cut":
            out.append(body[:p])  # no line end: the next line is spliced onto it
        elif kind == "drop":
            continue
        elif kind == "dup":
            out += [ln, ln]
        else:  # garbage: random bytes (may be overlong) on their own line, then the sentence
            import random

            rnd = random.Random(val)
            out.append(bytes(rnd.randrange(256) for _ in range(pos)) + b"\r\n")
            out.append(ln)
    return b"".join(out)


@settings(max_examples=int(os.environ.get("NAVD_HYPOTHESIS_EXAMPLES", "150")), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    stream=st.sampled_from(sorted(STREAMS)),
    faults=st.dictionaries(st.integers(0, 119), fault, max_size=40),
    cuts=st.lists(st.integers(0, 20000), max_size=30),
)
# found by this test (CI, 2026-12-22): GGA and GLL of one epoch and RMC of the next lost; the first epoch's VTG
# floated past its GSAs and went into the next epoch (its speed one epoch stale)
@example(stream="neo-m8n", faults={0: ("drop", 0, 0), 1: ("drop", 0, 0), 2: ("drop", 0, 0), 58: ("drop", 0, 0),
                                   68: ("sub", 162, 1), 69: ("sub", 73, 147)}, cuts=[])
def test_random_corruption_gives_no_corrupt_fix(stream: str, faults: dict[int, tuple[str, int, int]],
                                                cuts: list[int]) -> None:
    lines = STREAMS[stream]
    data = apply(lines, {i % len(lines): f for i, f in faults.items()})
    fixes, c = decode(data, [x % (len(data) + 1) for x in cuts])
    check_no_corrupt_fix(fixes, CLEAN[stream])
    judged = c["used"] + c["ignored"] + c["bad_checksums"] + c["no_checksum"] + c["unparsable"] + c["unknown_types"]
    assert judged == c["sentences"]


def test_clean_streams_decode_fully() -> None:
    assert len(CLEAN["synth"]) == 15 and all(f.has_fix for f in CLEAN["synth"])
    assert len(CLEAN["bu353s4"]) == 25


def test_single_byte_errors_each_caught() -> None:
    """Every single-byte substitution anywhere in a GGA is rejected or harmless."""
    gga = STREAMS["synth"][1]
    assert b"GGA" in gga
    for p in range(len(gga) - 2):
        for v in (0x00, 0x01, 0x7F, 0xFF, 0x20, 0x30, 0x39, 0x2C, 0x2A, 0x24, 0x41):
            bad = gga[:p] + bytes([v]) + gga[p + 1 :]
            if bad.upper() == gga.upper():
                continue
            fixes, c = decode(STREAMS["synth"][0] + bad + b"".join(STREAMS["synth"][2:8]), [])
            check_no_corrupt_fix(fixes, CLEAN["synth"])


def test_malformed_real_logs_give_no_corrupt_fix() -> None:
    """isync (collisions spliced in on purpose), firefly-II, garmin48, com-1289: every fix's
    position equals the position in a sentence of the log that has a valid checksum."""
    import pynmea2

    for name in ("isync.log", "firefly-II.log", "garmin48.log", "com-1289.log", "mtk-3301.log"):
        data = (DATA / name).read_bytes()
        valid: list[tuple[float, float]] = []
        for ln in data.decode("ascii", "replace").splitlines():
            try:
                msg = pynmea2.parse(ln.strip(), check=True)
            except Exception:
                continue
            if getattr(msg, "lat", "") and getattr(msg, "lon", ""):
                valid.append((msg.latitude, msg.longitude))
        fixes, _ = decode(data, list(range(0, len(data), 61)))
        for f in fixes:
            if f.has_fix and f.lat_deg is not None and f.lon_deg is not None:
                assert any(abs(f.lat_deg - a) < 1e-9 and abs(f.lon_deg - b) < 1e-9 for a, b in valid), (name, f)
