"""Walk all 20 gpsd regression logs and compare navd's fixes with gpsd's own decode (.chk).

The .chk files echo each input sentence followed by the JSON reports gpsd emitted for it.
A TPV report belongs to the epoch of the last timed sentence before it.  gpsd's dates are
produced by a fake test clock, so only time of day, position, altitude and speed are compared.

Where navd disagrees with gpsd on purpose, the case is named in KNOWN_DISAGREEMENTS and
the test checks that exactly that case occurs (not a blanket skip).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import UTC
from pathlib import Path
from typing import Any

import pytest

from drivers.nmea_decoder import NmeaDecoder
from drivers.nmea_sentences import time_of_day
from navd.model.samples import GnssFix

DATA = Path(__file__).parent / "data" / "gpsd"
LOGS = sorted(p.name for p in DATA.glob("*.log"))

# (log, UTC time of day) -> reason.  gpsd reports a position there, navd reports no fix.
NOFIX_ON_PURPOSE = {
    ("mtk-3301.log", 29674.59): (
        "GGA quality 0 and RMC status V: the receiver says 'no fix'; gpsd keeps mode 2 from "
        "its previous state and prints the (stale) coordinates, navd reports quality 0"
    ),
}
# Logs where gpsd's altMSL does not come from GGA.
ALT_FROM_PGRMZ = {
    "garmin-geko201.log": "gpsd takes altitude from Garmin's proprietary $PGRMZ (feet); navd ignores "
    "proprietary sentences and uses GGA altitude",
}

EXPECTED_ERRORS = {  # what SOURCES.md says about the malformed logs, checked from the counters
    "firefly-II.log": {"bad_checksums": 23},
    "garmin48.log": {"bad_checksums": 1},  # '*7' truncated checksum
    "mtk-3301.log": {"no_checksum": 3},  # $POLYN without checksum
    "com-1289.log": {"bad_checksums": 1},
    "garmin-geko201.log": {"bad_checksums": 1},  # '$GPBOD,,T,,M,,*' empty checksum
    "humminbird-M37.log": {"backwards_time": 1},  # 194124 -> 194111
    "april6_2019.log": {"bad_dates": 1, "rollover_fixed": 1},  # '2208-1' and year 99
}


def _sentence_tod(line: str) -> float | None:
    """Time of day of a timed sentence in the .chk echo (independent of the decoder's framing)."""
    parts = line.split("*")[0].split(",")
    if not parts[0].startswith("$") or parts[0].startswith("$P") or len(parts[0]) != 6:
        return None
    idx = {"RMC": 1, "GGA": 1, "GNS": 1, "GST": 1, "ZDA": 1, "GLL": 5}.get(parts[0][3:6])
    if idx is None or idx >= len(parts):
        return None
    return time_of_day(parts[idx])


@dataclass
class ChkEpoch:
    tod: float
    occurrence: int = 0  # a time of day that comes again (clock went backwards) counts up
    tpvs: list[dict[str, Any]] = field(default_factory=list)


def parse_chk(path: Path) -> list[ChkEpoch]:
    epochs: list[ChkEpoch] = []
    cur: ChkEpoch | None = None
    seen: dict[int, int] = {}
    for line in path.read_text(encoding="ascii", errors="replace").splitlines():
        if line.startswith("{"):
            j = json.loads(line)
            if j.get("class") == "TPV" and "lat" in j and cur is not None:
                cur.tpvs.append(j)
            continue
        tod = _sentence_tod(line)
        if tod is not None and (cur is None or abs(cur.tod - tod) > 0.0105):
            key = round(tod * 100)
            cur = ChkEpoch(tod, seen.get(key, 0))
            seen[key] = cur.occurrence + 1
            epochs.append(cur)
    return [e for e in epochs if e.tpvs]


def decode(name: str) -> tuple[list[GnssFix], dict[str, int | float]]:
    dec = NmeaDecoder()
    data = (DATA / name).read_bytes()
    fixes: list[GnssFix] = []
    t = 0.0
    for i in range(0, len(data), 97):  # odd chunk size: framing must not depend on chunking
        t += 0.01
        fixes += dec.feed(data[i : i + 97], t)
    fixes += dec.flush()
    return fixes, dec.counters()


def _fix_at(fixes: list[GnssFix], tod: float) -> list[GnssFix]:
    return [f for f in fixes if f.tod_utc_s is not None and abs(f.tod_utc_s - tod) <= 0.0105]


def pair_epochs(fixes: list[GnssFix], epochs: list[ChkEpoch]) -> list[tuple[ChkEpoch, GnssFix]]:
    """Pair each gpsd epoch with navd's epoch of the same time of day; a time of day that comes
    twice (humminbird's clock goes backwards) pairs in order of appearance."""
    out = []
    for ep in epochs:
        cands = _fix_at(fixes, ep.tod)
        assert ep.occurrence < len(cands), f"no navd epoch at {ep.tod} (occurrence {ep.occurrence + 1})"
        out.append((ep, cands[ep.occurrence]))
    return out


def test_all_twenty_logs_present() -> None:
    assert len(LOGS) == 20
    assert all((DATA / (n + ".chk")).exists() for n in LOGS)
    assert (DATA / "COPYING.gpsd").exists()


@pytest.mark.parametrize("name", LOGS)
def test_counters_account_for_every_sentence(name: str) -> None:
    fixes, c = decode(name)
    text = (DATA / name).read_bytes().decode("ascii", "replace")
    # every '$'/'!' in the file starts one candidate sentence
    assert c["sentences"] == text.count("$") + text.count("!")
    judged = c["used"] + c["ignored"] + c["bad_checksums"] + c["no_checksum"] + c["unparsable"] + c["unknown_types"]
    assert judged == c["sentences"]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # the '#' header and fragments of cut lines (isync: '5,34,060,...*71'), nothing else
    assert c["garbage_lines"] == sum(1 for ln in lines if ln[0] not in "$!")
    assert c["lines"] == len(lines)
    assert c["epochs"] == len([f for f in fixes])
    assert c["nofix_epochs"] == len([f for f in fixes if f.quality == 0])
    for k, v in EXPECTED_ERRORS.get(name, {}).items():
        assert c[k] == v, k
    for f in fixes:
        if f.quality == 0:
            assert f.lat_deg is None and f.lon_deg is None and f.alt_m is None
        else:
            assert f.lat_deg is not None and f.lon_deg is not None
            assert (f.lat_deg, f.lon_deg) != (0.0, 0.0)


@pytest.mark.parametrize("name", LOGS)
def test_positions_match_gpsd(name: str) -> None:
    fixes, _ = decode(name)
    epochs = parse_chk(DATA / (name + ".chk"))
    checked = 0
    on_purpose = 0
    for ep, f in pair_epochs(fixes, epochs):
        if (name, ep.tod) in NOFIX_ON_PURPOSE:
            assert f.quality == 0 and f.lat_deg is None
            on_purpose += 1
            continue
        assert f.quality > 0 and f.lat_deg is not None and f.lon_deg is not None
        # gpsd's TPV mixes RMC and GGA as they come; each must match navd's (GGA-first) position
        for tpv in ep.tpvs:
            assert abs(f.lat_deg - tpv["lat"]) <= 1e-7, (name, ep.tod)
            assert abs(f.lon_deg - tpv["lon"]) <= 1e-7, (name, ep.tod)
            if "altMSL" in tpv and name not in ALT_FROM_PGRMZ:
                assert f.alt_msl_m is not None and abs(f.alt_msl_m - tpv["altMSL"]) <= 0.01, (name, ep.tod)
                if f.geoid_sep_m is not None:
                    # receiver gave the geoid separation: navd's ellipsoidal height == gpsd's altHAE
                    assert f.alt_m is not None and abs(f.alt_m - tpv["altHAE"]) <= 0.01
                    if "geoidSep" in tpv:
                        assert abs(f.geoid_sep_m - tpv["geoidSep"]) <= 0.001
                else:
                    # Named disagreement: no separation in GGA. gpsd fills it from its built-in
                    # geoid model; navd has none, so alt_m (ellipsoidal) stays null, never a guess.
                    assert f.alt_m is None
            checked += 1
    assert on_purpose == sum(1 for k in NOFIX_ON_PURPOSE if k[0] == name)
    assert checked > 0


@pytest.mark.parametrize("name", LOGS)
def test_speed_matches_gpsd(name: str) -> None:
    """Speed of the epoch's final TPV.  gpsd derives a speed from position differences when an
    epoch carries no speed field; navd never invents one (speed stays null), so those are skipped."""
    fixes, _ = decode(name)
    compared = 0
    for ep, f in pair_epochs(fixes, parse_chk(DATA / (name + ".chk"))):
        last = ep.tpvs[-1]
        if "speed" not in last or f.speed_mps is None or (name, ep.tod) in NOFIX_ON_PURPOSE:
            continue
        assert abs(f.speed_mps - last["speed"]) <= 0.001, (name, ep.tod, f.speed_mps, last["speed"])
        if "track" in last and f.course_deg is not None and f.speed_mps > 0:
            assert abs(f.course_deg - last["track"]) <= 1e-3
            assert f.vel_ne_mps is not None
        compared += 1
    if name not in ("GPSmap-76S.log", "garmin-geko201.log"):  # those TPVs carry no speed
        assert compared > 0


def test_rollover_and_two_digit_year_resolved() -> None:
    fixes, _ = decode("april6_2019.log")
    dated = [f for f in fixes if f.t_utc is not None]
    # '220899' is 1999-08-22 from a receiver hit by the 2019-04-06 GPS week rollover
    from datetime import datetime

    assert len(dated) == 1
    assert datetime.fromtimestamp(dated[0].t_utc or 0, UTC).date().isoformat() == "2019-04-07"
    fixes, _ = decode("bu353s4.log")  # 2014-12-31, two-digit year 14: no shift
    assert datetime.fromtimestamp(fixes[0].t_utc or 0, UTC).date().isoformat() == "2014-12-31"


def test_talkers_and_sentence_mix() -> None:
    """BD/GN/GL/IN talkers and GNS-only epochs all decode."""
    for name, min_fixes in (("beidou-bd.log", 5), ("neo-m8n.log", 20), ("humminbird-M37.log", 20)):
        fixes, _ = decode(name)
        assert sum(f.has_fix for f in fixes) >= min_fixes, name


def test_import_every_log_to_mcap(tmp_path: Path) -> None:
    """`navd import nmea` on every log: no crash, all lines kept raw, the fixes as decoded."""
    from navd.cli import main
    from navd.recording.reader import open_recording

    for name in LOGS:
        out = tmp_path / (name + ".mcap")
        assert main(["import", "nmea", str(DATA / name), "--out", str(out)]) == 0
        rec = open_recording(out)
        fixes, _ = decode(name)
        got = [m.value for m in rec.messages(topics=["/gnss/fix"], log_time_order=False)]
        assert [(f.lat_deg, f.lon_deg, f.quality) for f in got] == [(f.lat_deg, f.lon_deg, f.quality) for f in fixes]
        raw = b"".join(m.value for m in rec.messages(topics=["/raw/nmea"], log_time_order=False))
        assert raw == (DATA / name).read_bytes()
