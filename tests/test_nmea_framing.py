"""Line framing and options of the NMEA decoder (CR / LF / CRLF, overlong, checksums)."""

from __future__ import annotations

from datetime import date

import pytest

from drivers.nmea import NmeaDecoder, NmeaOptions, options_from_config, with_checksum
from navd import config as navd_config
from navd.config import ConfigError

GGA = with_checksum("$GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
RMC = with_checksum("$GPRMC,123519.00,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A")
GGA2 = with_checksum("$GPGGA,123520.00,4807.040,N,01131.000,E,1,08,0.9,545.5,M,46.9,M,,")


@pytest.mark.parametrize("eol", [b"\r", b"\n", b"\r\n", b"\n\r"])
def test_line_ends(eol: bytes) -> None:
    dec = NmeaDecoder(NmeaOptions(earliest_date=date(1990, 1, 1)))  # the textbook sentence is from 1994
    data = GGA.encode() + eol + RMC.encode() + eol + GGA2.encode() + eol
    fixes = [f for b in data for f in dec.feed(bytes([b]), 1.0)] + dec.flush()  # byte by byte
    assert len(fixes) == 2 and dec.counters()["sentences"] == 3
    f = fixes[0]
    assert f.quality == 1 and f.lat_deg == pytest.approx(48.1173) and f.lon_deg == pytest.approx(11.516666667)
    assert f.alt_m == pytest.approx(545.4 + 46.9) and f.alt_msl_m == 545.4
    assert f.speed_mps == pytest.approx(22.4 * 1852 / 3600) and f.course_deg == 84.4
    assert f.vel_ne_mps is not None and f.vel_ne_mps[1] > f.vel_ne_mps[0] > 0  # heading ~east-north-east
    assert f.t_utc == pytest.approx(764426119.0)  # 1994-03-23 12:35:19 UTC
    assert f.h_std_m == pytest.approx(0.9 * 4.0 / 2**0.5)


def test_default_window_moves_1994_by_1024_weeks() -> None:
    dec = NmeaDecoder()  # earliest_date 2000-01-01: a 1994 date is a rollover victim
    fixes = dec.feed((GGA + "\r\n" + RMC + "\r\n" + GGA2 + "\r\n").encode(), 0.0)
    assert fixes[0].t_utc == pytest.approx(764426119.0 + 1024 * 7 * 86400)
    assert dec.counters()["rollover_fixed"] == 1


def test_overlong_lines_dropped_and_counted() -> None:
    dec = NmeaDecoder(NmeaOptions(max_line_bytes=100))
    junk = b"$GPGGA," + b"1" * 500
    fixes = dec.feed(junk[:250], 0.0) + dec.feed(junk[250:] + b"\r\n" + GGA.encode() + b"\r\n", 0.1)
    fixes += dec.flush()
    c = dec.counters()
    assert c["overlong"] == 1 and c["sentences"] == 1 and len(fixes) == 1 and fixes[0].has_fix


def test_missing_checksum_dropped_unless_configured() -> None:
    line = GGA.split("*")[0].encode() + b"\r\n"
    dec = NmeaDecoder()
    assert dec.feed(line, 0.0) + dec.flush() == [] and dec.counters()["no_checksum"] == 1
    dec = NmeaDecoder(NmeaOptions(require_checksum=False))
    fixes = dec.feed(line, 0.0) + dec.flush()
    assert len(fixes) == 1 and fixes[0].has_fix and dec.counters()["no_checksum_accepted"] == 1


def test_nofix_is_never_zero_zero() -> None:
    dec = NmeaDecoder()
    data = (with_checksum("$GNRMC,,V,,,,,,,,,,N") + "\r\n" + with_checksum("$GNGGA,,,,,,0,00,99.99,,,,,,") + "\r\n"
            + with_checksum("$GNRMC,,V,,,,,,,,,,N") + "\r\n").encode()
    fixes = dec.feed(data, 0.0) + dec.flush()
    assert len(fixes) == 2 and all(f.quality == 0 and f.lat_deg is None and f.lon_deg is None for f in fixes)
    assert dec.counters()["nofix_epochs"] == 2


def test_early_emission_after_learning_the_cycle() -> None:
    """After three epochs ending in the same sentence, a fix goes out with its last sentence."""
    dec = NmeaDecoder()
    out = []
    for k in range(6):
        t = f"1235{10 + k:02d}.00"
        for s in (f"$GPGGA,{t},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
                  f"$GPRMC,{t},A,4807.038,N,01131.000,E,0.0,,230394,,,A"):
            out.append(len(dec.feed((with_checksum(s) + "\r\n").encode(), float(k))))
    # epochs 0-3 close when the next one starts; from epoch 4 on the RMC closes its own epoch
    assert out[-1] == 1 and out[-3] == 1 and sum(out) == 6


def test_latency_estimate() -> None:
    dec = NmeaDecoder(NmeaOptions(latency_s=0.05))
    fixes = []
    delays = [0.10, 0.30, 0.12, 0.50]
    for k, d in enumerate(delays):
        t = f"1235{10 + k:02d}.00"
        s = with_checksum(f"$GPGGA,{t},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") + "\r\n"
        fixes += dec.feed(s.encode(), 1000.0 + k + d)
    fixes += dec.flush()
    lat = [f.latency_s for f in fixes]
    assert lat == pytest.approx([0.05, 0.25, 0.07, 0.45])
    assert [f.t for f in fixes] == pytest.approx([1000.05 + k for k in range(4)])


def test_options_from_config() -> None:
    cfg = navd_config.from_dict({"gnss": {"require_checksum": False, "uere_m": 3.0, "earliest_date": "2024-01-01"}})
    o = options_from_config(cfg.gnss)
    assert not o.require_checksum and o.uere_m == 3.0 and o.earliest_date.year == 2024
    with pytest.raises(ConfigError, match="earliest_date"):
        options_from_config(navd_config.from_dict({"gnss": {"earliest_date": "soon"}}).gnss)
