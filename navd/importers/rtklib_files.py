"""Readers of rtklibexplorer's drive files: the IMU CSV, its RTKLIB ``.tag`` and the RTKLIB ``.pos``.

Formats (see :mod:`navd.importers.rtklib` for the drive and the time base):

* ``imu_*.csv``: ``acc_x,acc_y,acc_z`` [g], ``gyro_x,gyro_y,gyro_z`` [deg/s], ``t_ms`` (integer
  milliseconds since IMU power-up), no header; partial first/last lines are skipped and counted;
* ``*.csv.tag``: RTKLIB time tags: the GPST start of the log and host ticks at byte offsets;
* ``*.pos``: RTKLIB solution format (GPST), with the Q code, std and optionally velocity.

Errors are :class:`~navd.model.errors.UsageError` naming the file and line.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from navd.model.errors import UsageError

log = logging.getLogger("navd.importers.rtklib")

GPST_UTC_LEAP_S = 18.0  # GPST - UTC since 2017
DAY_S = 86400
TAG_HEADER_BYTES = 60


@dataclass(frozen=True)
class TagInfo:
    start_gpst_s: float  # GPST seconds since 1970 of tick 0 (float: ~0.2 us resolution)
    day0_gpst_s: int  # GPST seconds since 1970 of that day's 00:00:00
    tick_f: int
    records: int
    last_tick_ms: int
    start_int_s: int = 0  # the .tag's integer and fractional start, kept apart for precision
    start_frac_s: float = 0.0
    # Host tick [ms] at which the logged file had reached each byte offset.
    ticks_ms: np.ndarray | None = field(default=None, compare=False, repr=False)
    offsets: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def start_day_s(self) -> float:
        if self.start_int_s:
            return (self.start_int_s - self.day0_gpst_s) + self.start_frac_s
        return self.start_gpst_s - self.day0_gpst_s


@dataclass
class ImuLog:
    acc_g: np.ndarray  # (n, 3)
    gyro_dps: np.ndarray  # (n, 3)
    tick_ms: np.ndarray  # (n,) int64
    lines: int = 0
    skipped_edges: int = 0
    bad_lines: int = 0
    # Byte offset just after each kept line, and the line's index in the file (for the .tag fit).
    line_end_bytes: np.ndarray | None = None
    line_index: np.ndarray | None = None
    file_bytes: int = 0


@dataclass
class PosLog:
    t_day_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    h_m: np.ndarray
    q: np.ndarray
    ns: np.ndarray
    sdn: np.ndarray
    sde: np.ndarray
    sdu: np.ndarray
    vel_neu: np.ndarray | None  # (n, 3) north, east, up
    sdv_neu: np.ndarray | None
    day0_gpst_s: int
    bad_lines: int = 0

    def __len__(self) -> int:
        return len(self.t_day_s)


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise UsageError(f"cannot read {what} {path}: {e.strerror or e}") from None


def read_tag(path: str | Path) -> TagInfo:
    """Parse an RTKLIB 'TIMETAG RTKLIB demo5' file (little endian)."""
    p = Path(path)
    data = _read_bytes(p, "time-tag file")
    if len(data) < TAG_HEADER_BYTES + 16 or not data.startswith(b"TIMETAG"):
        raise UsageError(f"{p}: not an RTKLIB time-tag file (no TIMETAG header)")
    tick_f, time_s, sec = struct.unpack_from("<IId", data, TAG_HEADER_BYTES)
    body = data[TAG_HEADER_BYTES + 16 :]
    n = len(body) // 8
    recs = np.frombuffer(body[: n * 8], dtype="<u4").reshape(n, 2).astype(np.int64)
    last_tick = int(recs[-1, 0]) if n else 0
    start = time_s + sec
    return TagInfo(
        start_gpst_s=start,
        day0_gpst_s=(time_s // DAY_S) * DAY_S,
        tick_f=tick_f,
        records=n,
        last_tick_ms=last_tick,
        start_int_s=int(time_s),
        start_frac_s=float(sec),
        ticks_ms=recs[:, 0],
        offsets=recs[:, 1],
    )


def _text_lines(path: Path, what: str) -> list[str]:
    data = _read_bytes(path, what)
    try:
        return data.decode("utf-8").splitlines()
    except UnicodeDecodeError:
        raise UsageError(f"{path}: {what} is not text") from None


def read_imu_csv(path: str | Path) -> ImuLog:
    """Read the IMU CSV; skips the first and last line (possibly partial) and counts bad lines."""
    p = Path(path)
    raw = _read_bytes(p, "IMU file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{p}: IMU file is not text") from None
    # (line, byte offset after it, index in the file); blank lines are not data lines
    lines: list[tuple[str, int, int]] = []
    end = 0
    for i, ln in enumerate(text.splitlines(keepends=True)):
        end += len(ln.encode("utf-8"))
        if ln.strip():
            lines.append((ln.strip(), end, i))
    if len(lines) < 3:
        raise UsageError(f"{p}: IMU file has {len(lines)} lines, need at least 3")
    kept = lines[1:-1]
    rows: list[list[float]] = []
    ticks: list[int] = []
    ends: list[int] = []
    index: list[int] = []
    bad = 0
    for ln, ln_end, ln_index in kept:
        parts = ln.split(",")
        try:
            if len(parts) < 7:
                raise ValueError
            vals = [float(x) for x in parts[:6]]
            tick = int(float(parts[6]))
            if not all(math.isfinite(v) for v in vals):
                raise ValueError
        except ValueError:
            bad += 1
            continue
        if ticks and tick <= ticks[-1]:
            bad += 1  # a tick that does not advance cannot be placed in time
            continue
        rows.append(vals)
        ticks.append(tick)
        ends.append(ln_end)
        index.append(ln_index)
    if len(rows) < 2:
        raise UsageError(f"{p}: no IMU lines of the form acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z,t_ms")
    a = np.asarray(rows, dtype=np.float64)
    log.info(
        "%s: %d lines; skipped the first and the last line (possibly partial): 2; bad lines skipped: %d; kept %d",
        p.name, len(lines), bad, len(rows),
    )
    return ImuLog(
        acc_g=a[:, 0:3], gyro_dps=a[:, 3:6], tick_ms=np.asarray(ticks, dtype=np.int64),
        lines=len(lines), skipped_edges=2, bad_lines=bad,
        line_end_bytes=np.asarray(ends, dtype=np.int64), line_index=np.asarray(index, dtype=np.int64),
        file_bytes=len(raw),
    )


def _parse_gpst(date: str, clock: str) -> tuple[int, float]:
    """'2025/07/08', '19:34:18.499' -> (GPST seconds since 1970 of that day, seconds of day)."""
    import calendar

    y, mo, d = (int(x) for x in date.split("/"))
    hh, mm, ss = clock.split(":")
    day0 = calendar.timegm((y, mo, d, 0, 0, 0, 0, 0, 0))
    return day0, int(hh) * 3600 + int(mm) * 60 + float(ss)


def read_pos(path: str | Path) -> PosLog:
    """Read an RTKLIB solution file (lat/lon/height, GPST 'yyyy/mm/dd hh:mm:ss.sss')."""
    p = Path(path)
    cols: list[list[float]] = []
    day0_first: int | None = None
    bad = 0
    has_vel = True
    for ln in _text_lines(p, "RTKLIB solution file"):
        if not ln.strip() or ln.startswith("%"):
            continue
        parts = ln.split()
        try:
            if len(parts) < 10:
                raise ValueError
            day0, sod = _parse_gpst(parts[0], parts[1])
            if day0_first is None:
                day0_first = day0
            t = sod + (day0 - day0_first)  # a drive over midnight keeps counting
            nums = [float(x) for x in parts[2:]]
        except ValueError:
            bad += 1
            continue
        if len(nums) < 22:
            has_vel = False
            nums = nums[:8] + [math.nan] * 14
        cols.append([t, *nums[:22]])
    if not cols or day0_first is None:
        raise UsageError(f"{p}: no solution epochs (expected RTKLIB 'yyyy/mm/dd hh:mm:ss lat lon height Q ns sdn ...' lines)")
    a = np.asarray(cols, dtype=np.float64)
    order = np.argsort(a[:, 0], kind="stable")
    if np.any(order != np.arange(len(a))):
        log.warning("%s: epochs out of time order; sorted", p.name)
        a = a[order]
    if bad:
        log.warning("%s: %d unparsable lines skipped", p.name, bad)
    return PosLog(
        t_day_s=a[:, 0], lat_deg=a[:, 1], lon_deg=a[:, 2], h_m=a[:, 3], q=a[:, 4].astype(int),
        ns=a[:, 5].astype(int), sdn=a[:, 6], sde=a[:, 7], sdu=a[:, 8],
        vel_neu=a[:, 14:17] if has_vel else None, sdv_neu=a[:, 17:20] if has_vel else None,
        day0_gpst_s=day0_first, bad_lines=bad,
    )
