"""NMEA 0183 GNSS: a pure stream decoder and the async serial driver.

:class:`NmeaDecoder` turns receiver bytes into one :class:`~navd.model.samples.GnssFix`
per epoch (all sentences that share one UTC time of day).  It frames lines
itself (CR, LF or CRLF), drops overlong lines, requires a checksum unless told
otherwise, parses with ``pynmea2.parse(check=True)`` and reads the fields from
the raw strings (pynmea2's typed attributes are inconsistent and return 0.0 for
an empty latitude).  Every sentence lands in exactly one counter, so

    sentences == used + ignored + bad_checksums + no_checksum + unparsable + unknown_types

(``no_checksum`` counts the sentences dropped for a missing checksum; with
``require_checksum=False`` they are parsed and ``no_checksum_accepted`` counts them).

:class:`NmeaDriver` reads a pyserial URL (``/dev/ttyACM0``, ``socket://``,
``rfc2217://``, ``loop://``...) with asyncio, emits every chunk as
``RawChunk(topics.RAW_NMEA)`` and every fix, and reconnects with backoff.

Units: degrees at the edges (lat/lon/course), m, m/s, s inside.
"""

from __future__ import annotations

import asyncio
import calendar
import contextlib
import logging
import math
import re
from collections import deque
from dataclasses import dataclass, field
from datetime import date, timedelta
from typing import Any

import pynmea2

from drivers.base import Emit, RawChunk, host_time_s
from navd.model import topics
from navd.model.samples import GnssFix, t_to_ns

log = logging.getLogger(__name__)

KNOT_MPS = 1852.0 / 3600.0
GPS_WEEK_ROLLOVER = timedelta(weeks=1024)
RAW_TOPIC = topics.RAW_NMEA

# Sentence types that feed a fix; every other well-formed sentence is "ignored".
FIX_TYPES = frozenset({"RMC", "GGA", "GNS", "VTG", "GSA", "GST", "ZDA", "GLL"})
TIMED_TYPES = frozenset({"RMC", "GGA", "GNS", "GST", "ZDA", "GLL"})
# Position sources, best first (GGA/GNS carry altitude and quality).
POSITION_ORDER = ("GGA", "GNS", "RMC", "GLL")
# FAA mode indicator (RMC, GNS, GLL, VTG) -> GGA quality code.
MODE_QUALITY = {"N": 0, "A": 1, "D": 2, "P": 3, "R": 4, "F": 5, "E": 6, "M": 7, "S": 8}

_CHECKSUM_RE = re.compile(r"\*([0-9A-Fa-f]{2})$")
_SENTENCE_START = re.compile(r"[$!]")

COUNTER_NAMES = (
    "bytes",
    "lines",
    "garbage_lines",
    "overlong",
    "sentences",
    "used",
    "ignored",
    "bad_checksums",
    "no_checksum",
    "no_checksum_accepted",
    "unparsable",
    "unknown_types",
    "epochs",
    "nofix_epochs",
    "backwards_time",
    "late_sentences",
    "unassigned",
    "bad_dates",
    "time_jumps",
    "rollover_fixed",
)


def _field(msg: Any, name: str) -> str:
    """Raw text of a named field ('' when absent): pynmea2's typed getters are not reliable."""
    idx = msg.name_to_idx.get(name)
    if idx is None or idx >= len(msg.data):
        return ""
    return str(msg.data[idx]).strip()


def _float(text: str) -> float | None:
    if not text:
        return None
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _int(text: str) -> int | None:
    v = _float(text)
    return int(v) if v is not None and v == int(v) else None


def _angle(value: str, hemi: str, limit: float) -> float | None:
    """NMEA ``(d)ddmm.mmmm`` + hemisphere -> signed degrees; None when empty or out of range."""
    v = _float(value)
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


def _knots(text: str) -> float | None:
    v = _float(text)
    return v * KNOT_MPS if v is not None else None


def _time_of_day(text: str) -> float | None:
    """``hhmmss(.sss)`` -> seconds of day, None when empty or malformed."""
    if len(text) < 6 or not text[:6].isdigit():
        return None
    h, m = int(text[0:2]), int(text[2:4])
    s = _float(text[4:])
    if s is None or h > 23 or m > 59 or not 0 <= s < 61:
        return None
    return round(h * 3600 + m * 60 + s, 3)


def _same_time(a: float | None, b: float | None) -> bool:
    """Same epoch: equal times of day, allowing 10 ms for sentences printed with fewer decimals."""
    if a is None or b is None:
        return a is b
    return abs(a - b) <= 0.0105


@dataclass
class _Epoch:
    tod_s: float | None  # UTC seconds of day, None for an epoch of untimed sentences only
    t_host: float = 0.0
    parts: dict[str, Any] = field(default_factory=dict)  # sentence type -> first pynmea2 message
    gsa: list[Any] = field(default_factory=list)
    date: date | None = None
    last_type: str = ""  # "<type>#<n>": the n-th sentence of that type in this epoch
    has_timed: bool = False
    seen: dict[str, int] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class NmeaOptions:
    require_checksum: bool = True
    uere_m: float = 4.0  # position std = HDOP * UERE (2-D RMS) when there is no GST
    latency_s: float = 0.0  # latency of the fastest epoch seen (the floor of the estimate)
    max_line_bytes: int = 256
    earliest_date: date = date(2000, 1, 1)  # older dates are GPS-week-rollover victims
    latency_window: int = 64  # epochs in the min-offset window of the latency estimate
    max_latency_s: float = 5.0  # a larger offset change is a time jump, not latency


class NmeaDecoder:
    """Pure NMEA stream decoder: ``feed(bytes, t_host_s) -> list[GnssFix]`` (see module doc)."""

    def __init__(self, options: NmeaOptions | None = None) -> None:
        self.opt = options or NmeaOptions()
        self._buf = bytearray()
        self._dropping = False  # inside an overlong line until its terminator
        self._c: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self._epoch: _Epoch | None = None
        self._pending_untimed: list[tuple[str, Any]] = []
        self._floating: list[tuple[str, Any]] = []
        self._learned: list[str] | None = None  # sentence types of the last complete epoch, in order
        self._emitted_tod: float | None = None  # time of day of the epoch just emitted early
        self._last_tod: float | None = None
        self._rx_days = 0
        self._date: date | None = None  # last resolved UTC date
        self._enders: deque[str] = deque(maxlen=3)  # last fix sentence of recent epochs
        self._offsets: deque[float] = deque()  # host - receiver time, for the latency estimate
        self.last_receiver_time_s: float | None = None

    # ------------------------------------------------------------------ public
    def counters(self) -> dict[str, int | float]:
        return dict(self._c)

    def feed(self, data: bytes, t_host_s: float) -> list[GnssFix]:
        """Decode a chunk of bytes that arrived at host time ``t_host_s`` (navd timeline, s)."""
        out: list[GnssFix] = []
        self._c["bytes"] += len(data)
        start = 0
        for i, b in enumerate(data):
            if b in (10, 13):  # LF, CR: a line ends (CRLF gives one empty line, skipped)
                self._take(data[start:i])
                self._end_line(t_host_s, out)
                start = i + 1
        self._take(data[start:])
        return out

    def flush(self, t_host_s: float | None = None) -> list[GnssFix]:
        """End of stream: decode a last unterminated line and emit the open epoch."""
        out: list[GnssFix] = []
        t = self._epoch.t_host if t_host_s is None and self._epoch else (t_host_s or 0.0)
        if self._buf and not self._dropping:
            self._end_line(t, out)
        self._buf.clear()
        self._dropping = False
        order = self._learned or []
        for kind, msg in self._floating:  # no next epoch: they can only belong to the open one
            if self._epoch is not None and kind in order:
                self._put(self._epoch, kind, msg, t)
            else:
                self._c["unassigned"] += 1
        self._floating.clear()
        self._close_epoch(out)
        return out

    # ------------------------------------------------------------------ framing
    def _take(self, chunk: bytes) -> None:
        if self._dropping or not chunk:
            return
        if len(self._buf) + len(chunk) > self.opt.max_line_bytes:
            self._c["overlong"] += 1
            self._buf.clear()
            self._dropping = True
            return
        self._buf.extend(chunk)

    def _end_line(self, t_host: float, out: list[GnssFix]) -> None:
        if self._dropping:
            self._dropping = False
            return
        if not self._buf:
            return
        line = self._buf.decode("ascii", "replace").strip()
        self._buf.clear()
        if not line:
            return
        self._c["lines"] += 1
        starts = [m.start() for m in _SENTENCE_START.finditer(line)]
        if not starts:
            self._c["garbage_lines"] += 1
            return
        if starts[0] > 0 and line[: starts[0]].strip():
            self._c["garbage_lines"] += 1  # text spliced in front of a sentence
        # A line with several '$' is a collision of sentences: each piece is judged alone.
        for a, b in zip(starts, [*starts[1:], len(line)], strict=True):
            self._sentence(line[a:b].strip(), t_host, out)

    # ------------------------------------------------------------------ sentences
    def _sentence(self, text: str, t_host: float, out: list[GnssFix]) -> None:
        c = self._c
        c["sentences"] += 1
        if not (text.isascii() and text.isprintable()):
            c["unparsable"] += 1  # NMEA is printable ASCII; a NUL or control byte would not change the XOR
            return
        star = text.rfind("*")
        if star < 0:
            if self.opt.require_checksum:
                c["no_checksum"] += 1
                return
            c["no_checksum_accepted"] += 1
            check = False
        else:
            m = _CHECKSUM_RE.search(text)
            if m is None or m.start() != star:
                c["bad_checksums"] += 1  # malformed checksum ('*', '*7', '*7Z')
                return
            if pynmea2.NMEASentence.checksum(text[1:star]) != int(m.group(1), 16):
                c["bad_checksums"] += 1
                return
            check = True
        if text[0] == "!":  # encapsulated (AIS VDM/VDO): valid, not GNSS, pynmea2 cannot read it
            c["ignored"] += 1
            return
        try:
            msg = pynmea2.parse(text, check=check)
        except pynmea2.SentenceTypeError:
            c["unknown_types"] += 1
            return
        except pynmea2.ChecksumError:
            c["bad_checksums"] += 1
            return
        except Exception:  # pynmea2 raises ParseError, ValueError, IndexError... on junk
            c["unparsable"] += 1
            return
        kind = getattr(msg, "sentence_type", "")
        if isinstance(msg, pynmea2.ProprietarySentence) or kind not in FIX_TYPES:
            c["ignored"] += 1
            return
        tod: float | None = None
        if kind in TIMED_TYPES:
            tod = _time_of_day(_field(msg, "timestamp"))
            if tod is None and kind in ("ZDA", "GST"):
                c["unparsable"] += 1  # these carry nothing useful without their time
                return
        c["used"] += 1
        self._add(kind, msg, tod, t_host, out)

    def _add(self, kind: str, msg: Any, tod: float | None, t_host: float, out: list[GnssFix]) -> None:
        ep = self._epoch
        if kind not in TIMED_TYPES:
            # VTG, GSA carry no time.  After the open epoch went out they start the next one; in the
            # learned tail of the cycle they join the open one; otherwise they wait ("floating")
            # for the next timed sentence to show which epoch they belong to.
            if ep is None:
                self._pending_untimed.append((kind, msg))
            elif self._in_learned_tail(ep, kind):
                self._put(ep, kind, msg, t_host)
                self._maybe_emit_early(out)
            else:
                self._floating.append((kind, msg))
            return
        if tod is not None and self._emitted_tod is not None and _same_time(tod, self._emitted_tod):
            self._c["late_sentences"] += 1  # the epoch went out already: our "last sentence" guess was wrong
            self._enders.clear()
            return
        # A new epoch starts when the time changes, or (no time: a no-fix receiver) when a type repeats.
        boundary = ep is not None and (not _same_time(ep.tod_s, tod) or (tod is None and kind in ep.seen))
        if ep is not None and self._floating:
            self._resolve_floating(ep, kind, boundary, t_host)
        if boundary:
            self._close_epoch(out)
            ep = None
        if ep is None:
            ep = self._open(tod, t_host)
        self._put(ep, kind, msg, t_host)
        self._maybe_emit_early(out)

    def _in_learned_tail(self, ep: _Epoch, kind: str) -> bool:
        """True when the last complete epoch had (more of) this type after its last timed sentence."""
        order = self._learned
        if not order:
            return False
        last_timed = max((i for i, k in enumerate(order) if k in TIMED_TYPES), default=-1)
        tail = order[last_timed + 1 :]
        return tail.count(kind) > ep.seen.get(kind, 0) and order[last_timed] in ep.seen

    def _resolve_floating(self, ep: _Epoch, timed_kind: str, boundary: bool, t_host: float) -> None:
        """Untimed sentences between two timed ones: same epoch, or at an epoch boundary the order
        learned from the last complete epoch decides; without one they are dropped (counted)."""
        order = self._learned or []
        for kind, msg in self._floating:
            if not boundary:
                self._put(ep, kind, msg, t_host)
            elif kind in order and timed_kind in order:
                if order.index(kind) < order.index(timed_kind):
                    self._pending_untimed.append((kind, msg))  # head of the new epoch
                else:
                    self._put(ep, kind, msg, t_host)  # tail of the old one
            else:
                self._c["unassigned"] += 1
        self._floating.clear()

    def _open(self, tod: float | None, t_host: float) -> _Epoch:
        ep = _Epoch(tod_s=tod, t_host=t_host)
        self._epoch = ep
        self._emitted_tod = None
        for kind, msg in self._pending_untimed:
            self._put(ep, kind, msg, t_host)
        self._pending_untimed.clear()
        return ep

    def _put(self, ep: _Epoch, kind: str, msg: Any, t_host: float) -> None:
        ep.t_host = t_host
        ep.seen[kind] = ep.seen.get(kind, 0) + 1
        ep.order.append(kind)
        ep.last_type = f"{kind}#{ep.seen[kind]}"
        if kind in TIMED_TYPES:
            ep.has_timed = True
        if kind == "GSA":
            ep.gsa.append(msg)
            return
        prev = ep.parts.get(kind)
        # Several talkers in one epoch (GPGGA + GLGGA): keep the first, unless a combined GN one comes.
        if prev is None or (getattr(msg, "talker", "") == "GN" and getattr(prev, "talker", "") != "GN"):
            ep.parts[kind] = msg

    def _maybe_emit_early(self, out: list[GnssFix]) -> None:
        """Emit as soon as the sentence that ended the last epochs arrives (no 1-epoch delay)."""
        ep = self._epoch
        if ep is None or len(self._enders) < (self._enders.maxlen or 0):
            return
        if all(e == ep.last_type for e in self._enders):
            tod = ep.tod_s
            self._close_epoch(out, learn=False)
            self._emitted_tod = tod

    def _close_epoch(self, out: list[GnssFix], learn: bool = True) -> None:
        ep = self._epoch
        self._epoch = None
        if ep is None:
            return
        if learn:
            self._enders.append(ep.last_type)
            self._learned = list(ep.order)
        fix = self._assemble(ep)
        if fix is not None:
            out.append(fix)

    # ------------------------------------------------------------------ dates and time
    def _resolve_date(self, d: date) -> date:
        """Undo GPS week rollover: dates before ``earliest_date`` move forward by 1024 weeks."""
        n = 0
        while d < self.opt.earliest_date and n < 4:
            d += GPS_WEEK_ROLLOVER
            n += 1
        if n:
            self._c["rollover_fixed"] += 1
        return d

    def _epoch_date(self, ep: _Epoch) -> date | None:
        zda = ep.parts.get("ZDA")
        if zda is not None:
            day, month, year = _int(_field(zda, "day")), _int(_field(zda, "month")), _int(_field(zda, "year"))
            if day and month and year:
                try:
                    return self._resolve_date(date(year, month, day))
                except ValueError:
                    self._c["bad_dates"] += 1
        rmc = ep.parts.get("RMC")
        if rmc is not None and _field(rmc, "status") == "A":  # before a fix the date is RTC guesswork
            text = _field(rmc, "datestamp")
            if text:
                try:
                    if len(text) != 6 or not text.isdigit():
                        raise ValueError(text)
                    yy = int(text[4:6])
                    # two-digit year: GPS time starts 1980, so 80..99 -> 19xx, 00..79 -> 20xx
                    year = 1900 + yy if yy >= 80 else 2000 + yy
                    return self._resolve_date(date(year, int(text[2:4]), int(text[0:2])))
                except ValueError:
                    self._c["bad_dates"] += 1
        return None

    def _receiver_time(self, ep: _Epoch) -> tuple[float | None, float | None]:
        """(UTC seconds since 1970 or None, a monotonic-ish receiver time used for latency)."""
        tod = ep.tod_s
        if tod is None:
            return None, None
        d = self._epoch_date(ep)
        if d is None and self._date is not None and self._last_tod is not None:
            d = self._date
            if tod < self._last_tod - 43200:  # midnight passed since the last dated epoch
                d = d + timedelta(days=1)
        if self._last_tod is not None and tod < self._last_tod - 43200:
            self._rx_days += 1  # midnight: keep the receiver time used for the latency continuous
        elif self._last_tod is not None and tod <= self._last_tod:
            self._c["backwards_time"] += 1
            self._offsets.clear()  # a receiver time jump must not poison the latency estimate
        self._last_tod = tod
        t_rx = self._rx_days * 86400.0 + tod  # continuous also when the date becomes known
        if d is not None:
            self._date = d
            return calendar.timegm(d.timetuple()) + tod, t_rx
        return None, t_rx

    # ------------------------------------------------------------------ assembly
    def _assemble(self, ep: _Epoch) -> GnssFix | None:
        p = ep.parts
        if not any(k in p for k in POSITION_ORDER):
            return None  # GST/ZDA/VTG alone: nothing to report
        self._c["epochs"] += 1
        t_utc, t_rx = self._receiver_time(ep)
        self.last_receiver_time_s = t_rx

        quality, lat, lon = 0, None, None
        gga, gns, _rmc = p.get("GGA"), p.get("GNS"), p.get("RMC")
        for kind in POSITION_ORDER:
            msg = p.get(kind)
            if msg is None:
                continue
            q = self._quality(kind, msg)
            if q is None:
                continue  # says nothing about the fix (e.g. empty GGA quality): ask the next source
            if q == 0:
                break  # the best source present says: no fix
            la = _angle(_field(msg, "lat"), _field(msg, "lat_dir"), 90.0)
            lo = _angle(_field(msg, "lon"), _field(msg, "lon_dir"), 180.0)
            if la is None or lo is None:
                break  # a fix without a position is no fix (never 0/0)
            quality, lat, lon = q, la, lo
            break

        alt_msl = sep = None
        hdop: float | None = None
        nsat: int | None = None
        for msg, hname in ((gga, "horizontal_dil"), (gns, "hdop")):
            if msg is None:
                continue
            if alt_msl is None:
                alt_msl = _float(_field(msg, "altitude"))
                sep = _float(_field(msg, "geo_sep")) if alt_msl is not None else None
            hdop = hdop if hdop is not None else _float(_field(msg, hname))
            nsat = nsat if nsat is not None else _int(_field(msg, "num_sats"))
        vdop = None
        for g in ep.gsa:  # GSA repeats per constellation with the same (combined) DOPs
            hdop = hdop if hdop is not None else _float(_field(g, "hdop"))
            vdop = vdop if vdop is not None else _float(_field(g, "vdop"))

        speed, course = self._speed_course(p)
        h_std = v_std = None
        gst = p.get("GST")
        if gst is not None:
            slat, slon = _float(_field(gst, "std_dev_latitude")), _float(_field(gst, "std_dev_longitude"))
            if slat is not None and slon is not None:
                h_std = math.sqrt((slat * slat + slon * slon) / 2.0)
            v_std = _float(_field(gst, "std_dev_altitude"))
        if h_std is None and hdop is not None:
            h_std = hdop * self.opt.uere_m / math.sqrt(2.0)  # HDOP*UERE is the 2-D RMS
        if v_std is None and vdop is not None:
            v_std = vdop * self.opt.uere_m

        if quality == 0:
            self._c["nofix_epochs"] += 1
            alt_msl = sep = None
            speed = course = None
            h_std = v_std = None
        vel_ne = None
        if speed is not None:
            if speed == 0.0:
                vel_ne = [0.0, 0.0]
            elif course is not None:
                c = math.radians(course)
                vel_ne = [speed * math.cos(c), speed * math.sin(c)]
        alt = alt_msl + sep if alt_msl is not None and sep is not None else None

        latency, t_fix = self._latency(ep.t_host, t_rx)
        return GnssFix(
            t=t_fix,
            quality=quality,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            t_utc=t_utc,
            vel_ne_mps=vel_ne,
            speed_mps=speed,
            course_deg=course,
            hdop=hdop if hdop is not None and hdop >= 0 else None,
            num_sats=nsat if nsat is not None and nsat >= 0 else None,
            h_std_m=h_std if h_std is not None and h_std >= 0 else None,
            v_std_m=v_std if v_std is not None and v_std >= 0 else None,
            t_host=ep.t_host,
            latency_s=latency,
            alt_msl_m=alt_msl,
            tod_utc_s=ep.tod_s,
            geoid_sep_m=sep if alt is not None else None,
        )

    @staticmethod
    def _quality(kind: str, msg: Any) -> int | None:
        if kind == "GGA":
            q = _int(_field(msg, "gps_qual"))
            return q if q is not None and 0 <= q <= 9 else None
        if kind == "GNS":
            mode = _field(msg, "mode_indicator").upper()
            qs = [MODE_QUALITY[ch] for ch in mode if ch in MODE_QUALITY]
            good = [q for q in qs if q > 0]
            return good[0] if good else (0 if qs else None)
        status = _field(msg, "status")
        if status == "V":
            return 0
        if status != "A":
            return None
        mode = _field(msg, "mode_indicator" if kind == "RMC" else "faa_mode")[:1].upper()
        return MODE_QUALITY.get(mode, 1) if mode else 1

    @staticmethod
    def _speed_course(p: dict[str, Any]) -> tuple[float | None, float | None]:
        speed = course = None
        vtg, rmc = p.get("VTG"), p.get("RMC")
        # Knots first: receivers print them with at least the km/h precision (gpsd does the same).
        if rmc is not None and _field(rmc, "status") == "A":
            speed = _knots(_field(rmc, "spd_over_grnd"))
            course = _float(_field(rmc, "true_course"))
        if vtg is not None and _field(vtg, "faa_mode")[:1].upper() != "N":
            if speed is None:
                speed = _knots(_field(vtg, "spd_over_grnd_kts"))
            if speed is None:
                kmh = _float(_field(vtg, "spd_over_grnd_kmph"))
                speed = kmh / 3.6 if kmh is not None else None
            if course is None and _field(vtg, "true_track_sym") in ("", "T"):
                course = _float(_field(vtg, "true_track"))
        if speed is not None and speed < 0:
            speed = None
        if course is not None:
            course = course % 360.0 if 0 <= course <= 360 else None
        return speed, course

    def _latency(self, t_host: float, t_rx: float | None) -> tuple[float, float]:
        """Latency = arrival - fix time, with the fix time mapped to the host clock by the minimum
        (host - receiver) offset over a window: the fastest epoch gets the configured floor."""
        if t_rx is None:
            return self.opt.latency_s, t_host - self.opt.latency_s
        off = t_host - t_rx
        if self._offsets and abs(off - min(self._offsets)) > self.opt.max_latency_s:
            self._c["time_jumps"] += 1  # receiver time (or host clock) jumped: start the estimate again
            self._offsets.clear()
        self._offsets.append(off)
        while len(self._offsets) > self.opt.latency_window:
            self._offsets.popleft()
        latency = off - min(self._offsets) + self.opt.latency_s
        return latency, t_host - latency


def options_from_config(gnss: Any) -> NmeaOptions:
    """NmeaOptions from a ``[gnss]`` config section (navd.config.GnssConfig)."""
    kw: dict[str, Any] = {
        "require_checksum": gnss.require_checksum,
        "uere_m": gnss.uere_m,
        "latency_s": gnss.latency_s,
    }
    if getattr(gnss, "max_line_bytes", None):
        kw["max_line_bytes"] = int(gnss.max_line_bytes)
    if getattr(gnss, "earliest_date", None):
        try:
            kw["earliest_date"] = date.fromisoformat(gnss.earliest_date)
        except ValueError:
            from navd.config import ConfigError

            raise ConfigError(f"[gnss] earliest_date: {gnss.earliest_date!r} is not an ISO date (YYYY-MM-DD)") from None
    return NmeaOptions(**kw)


# ====================================================================== async driver
class NmeaDriver:
    """Async NMEA receiver driver over a pyserial URL (see drivers/base.py for the contract)."""

    name = "gnss"

    def __init__(
        self,
        url: str,
        baud: int = 9600,
        options: NmeaOptions | None = None,
        silent_timeout_s: float = 3.0,
        backoff_s: tuple[float, float] = (0.2, 5.0),
        init_commands: list[str] | None = None,
    ) -> None:
        self.url = url
        self.baud = baud
        self.decoder = NmeaDecoder(options)
        self.silent_timeout_s = silent_timeout_s
        self.backoff_s = backoff_s
        self.init_commands = init_commands or []  # optional receiver configuration, e.g. "$PMTK220,200"
        self._state = "connecting"
        self._last_data = 0.0
        self._d: dict[str, int] = {"connects": 0, "disconnects": 0, "open_errors": 0}

    @classmethod
    def from_config(cls, gnss: Any, **kw: Any) -> NmeaDriver:
        """Driver from a ``[gnss]`` config section (url, baud and the decoder options)."""
        kw.setdefault("init_commands", list(getattr(gnss, "init_commands", []) or []))
        return cls(gnss.url, gnss.baud, options_from_config(gnss), **kw)

    def state(self) -> str:
        if self._state == "ok" and host_time_s() - self._last_data > self.silent_timeout_s:
            return "silent"
        return self._state

    def counters(self) -> dict[str, int | float]:
        return {**self.decoder.counters(), **self._d}

    def _open(self) -> Any:
        import serial  # pyserial

        ser = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, do_not_open=True)
        with contextlib.suppress(AttributeError, ValueError):
            ser.exclusive = True  # only real device ports support the flock
        ser.open()
        for cmd in self.init_commands:
            ser.write(with_checksum(cmd).encode("ascii") + b"\r\n")
        return ser

    async def run(self, emit: Emit) -> None:
        """Read until cancelled; reconnect with exponential backoff; never raise on device errors."""
        loop = asyncio.get_running_loop()
        delay = self.backoff_s[0]
        while True:
            self._state = "connecting"
            try:
                ser = await loop.run_in_executor(None, self._open)
            except Exception as e:  # no device yet, permission, busy...
                self._d["open_errors"] += 1
                self._state = "disconnected"
                log.debug("gnss: cannot open %s: %s", self.url, e)
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.backoff_s[1])
                continue
            self._d["connects"] += 1
            self._state = "ok"
            self._last_data = host_time_s()
            log.info("gnss: reading %s", self.url)
            try:
                await self._read(loop, ser, emit)
                delay = self.backoff_s[0]
            except asyncio.CancelledError:
                raise
            except Exception as e:  # unplug: SerialException / OSError
                log.warning("gnss: %s lost: %s", self.url, e)
            finally:
                with contextlib.suppress(Exception):
                    ser.close()
                self._d["disconnects"] += 1
                self._state = "disconnected"
                for fix in self.decoder.flush(host_time_s()):
                    emit(fix)
            await asyncio.sleep(delay)

    async def _read(self, loop: asyncio.AbstractEventLoop, ser: Any, emit: Emit) -> None:
        fd = None
        with contextlib.suppress(Exception):
            fd = ser.fileno()
        if fd is None:  # loop:// and friends: poll
            while True:
                data = ser.read(4096)
                if data:
                    self._deliver(data, emit)
                else:
                    await asyncio.sleep(0.01)
        ready: asyncio.Queue[bytes | Exception] = asyncio.Queue()

        def on_readable() -> None:
            try:
                data = ser.read(ser.in_waiting or 1)
                if not data:
                    raise OSError("device reports readiness to read but returned no data")
                ready.put_nowait(data)
            except Exception as e:
                loop.remove_reader(fd)
                ready.put_nowait(e)

        loop.add_reader(fd, on_readable)
        try:
            while True:
                item = await ready.get()
                if isinstance(item, Exception):
                    raise item
                self._deliver(item, emit)
        finally:
            with contextlib.suppress(Exception):
                loop.remove_reader(fd)

    def _deliver(self, data: bytes, emit: Emit) -> None:
        t = host_time_s()
        self._last_data = t
        emit(RawChunk(RAW_TOPIC, t_to_ns(t), bytes(data)))
        try:
            fixes = self.decoder.feed(data, t)
        except Exception:  # a decoder bug must not stop the daemon; count and keep reading
            log.exception("gnss: decoder failed on %d bytes", len(data))
            self._d["decoder_errors"] = self._d.get("decoder_errors", 0) + 1
            return
        for fix in fixes:
            emit(fix)


def with_checksum(body: str) -> str:
    """``"$PMTK220,200"`` -> ``"$PMTK220,200*2C"`` (a sentence with its NMEA checksum)."""
    core = body.strip().lstrip("$!").split("*")[0]
    return f"${core}*{pynmea2.NMEASentence.checksum(core):02X}"
