"""NMEA 0183 stream decoder: receiver bytes -> one GnssFix per epoch (pure; the same live and in replay).

:class:`NmeaDecoder` frames lines itself (CR, LF or CRLF), drops overlong lines,
judges each sentence (:func:`drivers.nmea_sentences.parse_sentence`: checksum
required unless told otherwise) and groups the sentences that share one UTC
time of day into an epoch; untimed ones (VTG, GSA) are placed by the order
learnt from the last complete epoch.  An epoch goes out as soon as the sentence
that ended the last epochs arrives (no one-epoch delay).  Every sentence lands
in exactly one counter, so

    sentences == used + ignored + bad_checksums + no_checksum + unparsable + unknown_types

(``no_checksum`` counts the sentences dropped for a missing checksum; with
``require_checksum=False`` they are parsed and ``no_checksum_accepted`` counts them).

Time: the fix time is the arrival mapped by the smallest (host - receiver time)
offset over a window, so the fastest epoch gets the configured latency floor;
dates come from ZDA or a valid RMC, with GPS week rollovers undone.
Units: degrees at the edges (lat/lon/course), m, m/s, s inside.
"""

from __future__ import annotations

import calendar
import re
from collections import Counter, deque
from dataclasses import dataclass
from dataclasses import field as dc_field
from datetime import date, timedelta
from typing import Any

from drivers.nmea_sentences import (
    POSITION_ORDER,
    TIMED_TYPES,
    field,
    heights_dops,
    parse_sentence,
    position,
    same_time,
    speed_course,
    std_devs,
    to_int,
    velocity_ne,
)
from navd.model.samples import GnssFix

GPS_WEEK_ROLLOVER = timedelta(weeks=1024)
_SENTENCE_START = re.compile(r"[$!]")
_LINE_END = re.compile(rb"[\r\n]")  # found by the regex engine, not a Python loop per byte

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



@dataclass
class _Epoch:
    tod_s: float | None  # UTC seconds of day, None for an epoch of untimed sentences only
    t_host: float = 0.0
    parts: dict[str, Any] = dc_field(default_factory=dict)  # sentence type -> first pynmea2 message
    gsa: list[Any] = dc_field(default_factory=list)
    date: date | None = None
    last_type: str = ""  # "<type>#<n>": the n-th sentence of that type in this epoch
    has_timed: bool = False
    seen: dict[str, int] = dc_field(default_factory=dict)
    order: list[str] = dc_field(default_factory=list)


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
        for m in _LINE_END.finditer(data):  # LF, CR: a line ends (CRLF gives one empty line, skipped)
            i = m.start()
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
        p = parse_sentence(text, self.opt.require_checksum)
        if p.unchecked:
            c["no_checksum_accepted"] += 1
        c[p.outcome] += 1
        if p.outcome == "used":
            self._add(p.kind, p.msg, p.tod_s, t_host, out)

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
        if tod is not None and self._emitted_tod is not None and same_time(tod, self._emitted_tod):
            self._c["late_sentences"] += 1  # the epoch went out already: our "last sentence" guess was wrong
            self._enders.clear()
            return
        # A new epoch starts when the time changes, or (no time: a no-fix receiver) when a type repeats.
        boundary = ep is not None and (not same_time(ep.tod_s, tod) or (tod is None and kind in ep.seen))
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
        learned from the last complete epoch decides; without one they are dropped (counted).

        At a boundary the new epoch's head is a suffix of what floated, in arrival order: as many of
        each kind as the learned order has before ``timed_kind``; everything that came before the
        suffix is the old epoch's tail.  (Deciding kind by kind instead put an old epoch's VTG into
        the next epoch when the timed sentences in between were lost: a speed one epoch stale.)"""
        order = self._learned or []
        floating = self._floating
        if not boundary:
            for kind, msg in floating:
                self._put(ep, kind, msg, t_host)
        elif timed_kind not in order:
            self._c["unassigned"] += len(floating)
        else:
            room = Counter(order[: order.index(timed_kind)])  # what the head of an epoch holds
            split = len(floating)
            while split > 0 and room[floating[split - 1][0]] > 0:
                room[floating[split - 1][0]] -= 1
                split -= 1
            for kind, msg in floating[:split]:
                if kind in order:
                    self._put(ep, kind, msg, t_host)  # tail of the old one
                else:
                    self._c["unassigned"] += 1
            self._pending_untimed.extend(floating[split:])  # head of the new epoch
        floating.clear()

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
        """Undo GPS week rollover: dates before ``earliest_date`` move forward by 1024 weeks, and so
        does a date 1024 weeks (to a day) before the last one (the receiver's rollover struck while
        running: its dates are after ``earliest_date`` but 19.6 years off)."""
        n = 0
        while d < self.opt.earliest_date and n < 4:
            d += GPS_WEEK_ROLLOVER
            n += 1
        last = self._date
        while last is not None and n < 4 and abs((d + GPS_WEEK_ROLLOVER - last).days) <= 1:
            d += GPS_WEEK_ROLLOVER
            n += 1
        if n:
            self._c["rollover_fixed"] += 1
        return d

    def _epoch_date(self, ep: _Epoch) -> date | None:
        zda = ep.parts.get("ZDA")
        if zda is not None:
            day, month, year = to_int(field(zda, "day")), to_int(field(zda, "month")), to_int(field(zda, "year"))
            if day and month and year:
                try:
                    return self._resolve_date(date(year, month, day))
                except ValueError:
                    self._c["bad_dates"] += 1
        rmc = ep.parts.get("RMC")
        if rmc is not None and field(rmc, "status") == "A":  # before a fix the date is RTC guesswork
            text = field(rmc, "datestamp")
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

        quality, lat, lon = position(p)
        hd = heights_dops(p, ep.gsa)
        alt_msl, sep, hdop, nsat = hd.alt_msl_m, hd.geoid_sep_m, hd.hdop, hd.num_sats
        speed, course = speed_course(p)
        h_std, v_std = std_devs(p.get("GST"), hdop, hd.vdop, self.opt.uere_m)
        if quality == 0:
            self._c["nofix_epochs"] += 1
            alt_msl = sep = None
            speed = course = None
            h_std = v_std = None
        vel_ne = velocity_ne(speed, course)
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
