"""NMEA 0183 sentences: checksum, parsing, and the fields a fix is made of (no state).

pynmea2 parses (``check=True``); the fields are read from its raw strings,
because its typed attributes are inconsistent (0.0 for an empty latitude).
Degrees at the edges (lat/lon/course), m, m/s, s inside.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import pynmea2

KNOT_MPS = 1852.0 / 3600.0

# Sentence types that feed a fix; every other well-formed sentence is "ignored".
FIX_TYPES = frozenset({"RMC", "GGA", "GNS", "VTG", "GSA", "GST", "ZDA", "GLL"})
TIMED_TYPES = frozenset({"RMC", "GGA", "GNS", "GST", "ZDA", "GLL"})
# Position sources, best first (GGA/GNS carry altitude and quality).
POSITION_ORDER = ("GGA", "GNS", "RMC", "GLL")
# FAA mode indicator (RMC, GNS, GLL, VTG) -> GGA quality code.
MODE_QUALITY = {"N": 0, "A": 1, "D": 2, "P": 3, "R": 4, "F": 5, "E": 6, "M": 7, "S": 8}

_CHECKSUM_RE = re.compile(r"\*([0-9A-Fa-f]{2})$")


# ---------------------------------------------------------------------- fields
def field(msg: Any, name: str) -> str:
    """Raw text of a named field ('' when absent): pynmea2's typed getters are not reliable."""
    idx = msg.name_to_idx.get(name)
    if idx is None or idx >= len(msg.data):
        return ""
    return str(msg.data[idx]).strip()


def to_float(text: str) -> float | None:
    if not text:
        return None
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def to_int(text: str) -> int | None:
    v = to_float(text)
    return int(v) if v is not None and v == int(v) else None


def angle(value: str, hemi: str, limit: float) -> float | None:
    """NMEA ``(d)ddmm.mmmm`` + hemisphere -> signed degrees; None when empty or out of range."""
    v = to_float(value)
    if v is None or hemi not in ("N", "S", "E", "W") or v < 0:
        return None
    deg = math.floor(v / 100.0)
    minutes = v - deg * 100.0
    if minutes >= 60.0:
        return None
    out = deg + minutes / 60.0
    if out > limit:
        return None
    return -out if hemi in ("S", "W") else out


def knots(text: str) -> float | None:
    v = to_float(text)
    return v * KNOT_MPS if v is not None else None


def time_of_day(text: str) -> float | None:
    """``hhmmss(.sss)`` -> seconds of day, None when empty or malformed."""
    if len(text) < 6 or not text[:6].isdigit():
        return None
    h, m = int(text[0:2]), int(text[2:4])
    s = to_float(text[4:])
    if s is None or h > 23 or m > 59 or not 0 <= s < 61:
        return None
    return round(h * 3600 + m * 60 + s, 3)


def same_time(a: float | None, b: float | None) -> bool:
    """Same epoch: equal times of day, allowing 10 ms for sentences printed with fewer decimals."""
    if a is None or b is None:
        return a is b
    return abs(a - b) <= 0.0105


# ---------------------------------------------------------------------- sentences
@dataclass(frozen=True, slots=True)
class Parsed:
    """One sentence judged: ``outcome`` names the decoder counter it lands in (``used`` when it feeds a fix)."""

    outcome: str
    kind: str = ""
    msg: Any = None
    tod_s: float | None = None  # UTC seconds of day of a timed sentence
    unchecked: bool = False  # accepted without a checksum


def parse_sentence(text: str, require_checksum: bool) -> Parsed:
    """Checksum, then pynmea2; never raises."""
    if not (text.isascii() and text.isprintable()):
        return Parsed("unparsable")  # NMEA is printable ASCII; a NUL or control byte would not change the XOR
    star = text.rfind("*")
    unchecked = False
    if star < 0:
        if require_checksum:
            return Parsed("no_checksum")
        unchecked = True
    else:
        m = _CHECKSUM_RE.search(text)
        if m is None or m.start() != star:
            return Parsed("bad_checksums")  # malformed checksum ('*', '*7', '*7Z')
        if pynmea2.NMEASentence.checksum(text[1:star]) != int(m.group(1), 16):
            return Parsed("bad_checksums")
    if text[0] == "!":  # encapsulated (AIS VDM/VDO): valid, not GNSS, pynmea2 cannot read it
        return Parsed("ignored", unchecked=unchecked)
    try:
        msg = pynmea2.parse(text, check=not unchecked)
    except pynmea2.SentenceTypeError:
        return Parsed("unknown_types", unchecked=unchecked)
    except pynmea2.ChecksumError:
        return Parsed("bad_checksums", unchecked=unchecked)
    except Exception:  # noqa: BLE001 - pynmea2 raises ParseError, ValueError, IndexError... on junk
        return Parsed("unparsable", unchecked=unchecked)
    kind = str(getattr(msg, "sentence_type", ""))
    if isinstance(msg, pynmea2.ProprietarySentence) or kind not in FIX_TYPES:
        return Parsed("ignored", unchecked=unchecked)
    tod: float | None = None
    if kind in TIMED_TYPES:
        tod = time_of_day(field(msg, "timestamp"))
        if tod is None and kind in ("ZDA", "GST"):
            return Parsed("unparsable", unchecked=unchecked)  # these carry nothing useful without their time
    return Parsed("used", kind, msg, tod, unchecked)


def with_checksum(body: str) -> str:
    """``"$PMTK220,200"`` -> ``"$PMTK220,200*2C"`` (a sentence with its NMEA checksum)."""
    core = body.strip().lstrip("$!").split("*")[0]
    return f"${core}*{pynmea2.NMEASentence.checksum(core):02X}"


# ---------------------------------------------------------------------- fix fields
def position(parts: dict[str, Any]) -> tuple[int, float | None, float | None]:
    """(quality, lat [deg], lon [deg]) from the best position source of an epoch; quality 0: no fix."""
    for kind in POSITION_ORDER:
        msg = parts.get(kind)
        if msg is None:
            continue
        q = quality(kind, msg)
        if q is None:
            continue  # says nothing about the fix (e.g. empty GGA quality): ask the next source
        if q == 0:
            break  # the best source present says: no fix
        la = angle(field(msg, "lat"), field(msg, "lat_dir"), 90.0)
        lo = angle(field(msg, "lon"), field(msg, "lon_dir"), 180.0)
        if la is None or lo is None:
            break  # a fix without a position is no fix (never 0/0)
        return q, la, lo
    return 0, None, None


@dataclass(frozen=True, slots=True)
class Heights:
    alt_msl_m: float | None
    geoid_sep_m: float | None
    hdop: float | None
    vdop: float | None
    num_sats: int | None


def heights_dops(parts: dict[str, Any], gsa: list[Any]) -> Heights:
    """Altitude above MSL, geoid separation (GGA, GNS), DOPs (GGA/GNS, else GSA), satellites."""
    alt_msl = sep = None
    hdop: float | None = None
    nsat: int | None = None
    for msg, hname in ((parts.get("GGA"), "horizontal_dil"), (parts.get("GNS"), "hdop")):
        if msg is None:
            continue
        if alt_msl is None:
            alt_msl = to_float(field(msg, "altitude"))
            sep = to_float(field(msg, "geo_sep")) if alt_msl is not None else None
        hdop = hdop if hdop is not None else to_float(field(msg, hname))
        nsat = nsat if nsat is not None else to_int(field(msg, "num_sats"))
    vdop = None
    for g in gsa:  # GSA repeats per constellation with the same (combined) DOPs
        hdop = hdop if hdop is not None else to_float(field(g, "hdop"))
        vdop = vdop if vdop is not None else to_float(field(g, "vdop"))
    return Heights(alt_msl, sep, hdop, vdop, nsat)


def std_devs(gst: Any, hdop: float | None, vdop: float | None, uere_m: float) -> tuple[float | None, float | None]:
    """(horizontal, vertical) position std [m]: GST, else DOP * UERE."""
    h_std = v_std = None
    if gst is not None:
        slat, slon = to_float(field(gst, "std_dev_latitude")), to_float(field(gst, "std_dev_longitude"))
        if slat is not None and slon is not None:
            h_std = math.sqrt((slat * slat + slon * slon) / 2.0)
        v_std = to_float(field(gst, "std_dev_altitude"))
    if h_std is None and hdop is not None:
        h_std = hdop * uere_m / math.sqrt(2.0)  # HDOP*UERE is the 2-D RMS
    if v_std is None and vdop is not None:
        v_std = vdop * uere_m
    return h_std, v_std


def quality(kind: str, msg: Any) -> int | None:
    if kind == "GGA":
        q = to_int(field(msg, "gps_qual"))
        return q if q is not None and 0 <= q <= 9 else None
    if kind == "GNS":
        mode = field(msg, "mode_indicator").upper()
        qs = [MODE_QUALITY[ch] for ch in mode if ch in MODE_QUALITY]
        good = [q for q in qs if q > 0]
        return good[0] if good else (0 if qs else None)
    status = field(msg, "status")
    if status == "V":
        return 0
    if status != "A":
        return None
    mode = field(msg, "mode_indicator" if kind == "RMC" else "faa_mode")[:1].upper()
    return MODE_QUALITY.get(mode, 1) if mode else 1

def speed_course(p: dict[str, Any]) -> tuple[float | None, float | None]:
    speed = course = None
    vtg, rmc = p.get("VTG"), p.get("RMC")
    # Knots first: receivers print them with at least the km/h precision (gpsd does the same).
    if rmc is not None and field(rmc, "status") == "A":
        speed = knots(field(rmc, "spd_over_grnd"))
        course = to_float(field(rmc, "true_course"))
    if vtg is not None and field(vtg, "faa_mode")[:1].upper() != "N":
        if speed is None:
            speed = knots(field(vtg, "spd_over_grnd_kts"))
        if speed is None:
            kmh = to_float(field(vtg, "spd_over_grnd_kmph"))
            speed = kmh / 3.6 if kmh is not None else None
        if course is None and field(vtg, "true_track_sym") in ("", "T"):
            course = to_float(field(vtg, "true_track"))
    if speed is not None and speed < 0:
        speed = None
    if course is not None:
        course = course % 360.0 if 0 <= course <= 360 else None
    return speed, course


def velocity_ne(speed: float | None, course_deg: float | None) -> list[float] | None:
    """North, east velocity [m/s] from speed over ground and course."""
    if speed is None:
        return None
    if speed == 0.0:
        return [0.0, 0.0]
    if course_deg is None:
        return None
    c = math.radians(course_deg)
    return [speed * math.cos(c), speed * math.sin(c)]
