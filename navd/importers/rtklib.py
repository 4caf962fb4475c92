"""Import an RTKLIB-logged drive (IMU CSV + .tag + RTKLIB .pos) into navd's MCAP layout.

Made for rtklibexplorer's GNSS_IMU ``drive_0708`` (BSD-3, bundled in ``navd/data/``):

* ``imu_1934.csv``: ``acc_x,acc_y,acc_z`` [g], ``gyro_x,gyro_y,gyro_z`` [deg/s], ``t_ms`` (integer
  milliseconds since IMU power-up), no header.  The first and the last line may be partial and
  are skipped (as upstream does), and counted in a log line.
* ``imu_1934.csv.tag``: RTKLIB time-tag file giving the GPST start of the log and, every few
  lines, the host tick at which the file had reached a byte offset.  IMU clock (``imu_clock``):
  ``tag-fit`` (default) maps the IMU ticks to the host arrival times by a least-squares line
  through those records (drive_0708: the IMU clock runs 13 ppm fast against the host, 4.6 ms
  residual jitter); ``upstream`` rescales the ticks like the author's converter, so that the
  first..last kept line spans tag start .. tag start + last tag tick, which on drive_0708 puts
  a 280 ppm rate error (about 0.1 s over the drive) on the IMU times.
* ``gnss_1934_sf.pos``: the receiver's 4 Hz RTK solution (RTKLIB solution format, GPST).

Time base: ``t`` = **GPST seconds since 00:00:00 GPST of the drive's day** (about 70,460 s for
drive_0708; float resolution there is ~1e-11 s).  It is the same for the IMU and the GNSS
epochs, it is never negative (the RTK log starts 3.4 s before the IMU log, so seconds since the
IMU start would be), and MCAP log_time is ``t`` in integer ns.  ``t_device`` keeps the raw IMU tick
in seconds; GnssFix ``t_utc`` is Unix time (GPST - 18 leap seconds).

IMU: accel -> m/s^2 (g = 9.80665), gyro -> rad/s, in the sensor's own frame as recorded.  The
mounting goes into the stored configuration: ``[imu] mounting_rpy_deg = [180, -6.79, 185.35]`` (the
author's two angle triples summed and used as one Euler set, see SOURCES.md) and
``[gnss] antenna_lever_arm_m = [0, -0.05, 0]`` (antenna 5 cm left of the IMU).  IMU time offset
(added to the IMU times): default -0.22 s with ``tag-fit`` (the IMU yaw rate matches the RTK
course rate best at -0.20..-0.225 s in every quarter of the drive, bench/rtklib_time_alignment.py),
-0.21 s with ``upstream`` (the best offset a reference GNSS/INS run found with that mapping; the
author used -0.125 s).

Topics: ``/imu`` (one per kept IMU line), ``/reference`` (every .pos epoch with its RTKLIB Q
code and std: filter on ``quality == 1`` for RTK-fixed truth), ``/gnss/fix`` (the solution
degraded like a plain receiver, see :class:`Degradation`; or the RTK solution itself with
``gnss_mode="rtk"``), ``/gnss/location`` (foxglove.LocationFix of each fix).
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from navd import config as navd_config
from navd.importers.writer import write_streams
from navd.model import topics
from navd.model.constants import STANDARD_GRAVITY_MPS2
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ImuSample, ReferencePose

log = logging.getLogger(__name__)

G0_MPS2 = STANDARD_GRAVITY_MPS2
GPST_UTC_LEAP_S = 18.0  # GPST - UTC since 2017
DAY_S = 86400

# What the author's files say about the installation (SOURCES.md section 2).
DRIVE_0708_MOUNTING_RPY_DEG = [180.0, -6.79, 185.35]
DRIVE_0708_LEVER_ARM_M = [0.0, -0.05, 0.0]
# IMU time offsets [s] added to the IMU times, per IMU clock mapping (bench/rtklib_time_alignment.py):
# tag-fit: yaw rate vs RTK course rate is best at -0.20..-0.225 s in every quarter of the drive.
# upstream: the best offset drifts from -0.095 s (first quarter) to -0.200 s (last) because the
# rescale puts a 280 ppm rate error on the IMU clock; -0.21 s is what a reference GNSS/INS run
# found best with it (SOURCES.md), the author used -0.125 s.
DEFAULT_IMU_CLOCK = "tag-fit"
DEFAULT_IMU_TIME_OFFSET_S = {"tag-fit": -0.22, "upstream": -0.21}
AUTHOR_IMU_TIME_OFFSET_S = -0.125

# WGS-84
_A = 6378137.0
_E2 = 6.69437999014e-3

TAG_HEADER_BYTES = 60


@dataclass(frozen=True)
class Degradation:
    """How the RTK solution is turned into a plain-receiver fix (seeded, reproducible).

    Position error per axis (north, east, up): a first-order Gauss-Markov process (std
    ``sigma_*_m``, correlation time ``tau_s``) plus white noise; velocity: the receiver's NAV-PVT
    velocity plus white noise ``vel_sigma_mps`` per axis.  ``h_std_m``/``v_std_m`` are set to the
    simulated sigmas; HDOP is a plausible 3/sqrt(satellites), not a simulated geometry.
    """

    rate_hz: float = 1.0
    sigma_h_m: float = 1.0
    sigma_v_m: float = 2.5
    tau_s: float = 45.0
    white_h_m: float = 0.3
    white_v_m: float = 0.5
    vel_sigma_mps: float = 0.07
    vel_sigma_u_mps: float = 0.1
    seed: int = 1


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


@dataclass
class ImportResult:
    path: Path
    counts: dict[str, int]
    options: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- readers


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


# ----------------------------------------------------------------------------- conversion


def tag_clock_fit(imu: ImuLog, tag: TagInfo) -> dict[str, Any] | None:
    """Least-squares fit of the host arrival tick of each IMU line against its IMU tick.

    The .tag records say at which host tick the log file had reached which byte offset, so each
    line's arrival time is known to the tag resolution.  The offsets count the file as logged:
    with CRLF line ends (drive_0708's copy has LF: then each line is one byte longer).  None
    when the offsets match neither.
    """
    if tag.ticks_ms is None or tag.offsets is None or imu.line_end_bytes is None or imu.line_index is None:
        return None
    if len(tag.offsets) < 2:
        return None
    n_lines = int(imu.line_index[-1]) + 2  # the kept lines plus the skipped last one
    last = int(tag.offsets[-1])
    if last == imu.file_bytes:
        ends, layout = imu.line_end_bytes, "as stored"
    elif abs(last - (imu.file_bytes + n_lines)) <= 1:
        ends, layout = imu.line_end_bytes + imu.line_index + 1, "CRLF (stored with LF)"
    else:
        return None
    idx = np.searchsorted(tag.offsets, ends, side="left")
    ok = idx < len(tag.offsets)
    if ok.sum() < 10:
        return None
    arrival = tag.ticks_ms[idx[ok]].astype(np.float64)
    rel = (imu.tick_ms[ok] - imu.tick_ms[0]).astype(np.float64)
    a = np.column_stack([rel, np.ones_like(rel)])
    (slope, intercept), *_ = np.linalg.lstsq(a, arrival, rcond=None)
    resid = arrival - a @ np.array([slope, intercept])
    span = float(imu.tick_ms[-1] - imu.tick_ms[0])
    return {
        "slope": float(slope),
        "intercept_ms": float(intercept),
        "drift_ppm": float((slope - 1.0) * 1e6),
        "residual_std_ms": float(resid.std()),
        "upstream_ppm": float((tag.last_tick_ms / span - 1.0) * 1e6) if span > 0 else 0.0,
        "lines_fitted": int(ok.sum()),
        "offsets": layout,
    }


IMU_CLOCKS = ("upstream", "tag-fit")


def imu_times_day_s(
    imu: ImuLog, tag: TagInfo, time_offset_s: float, clock: str = "upstream", clock_fit: dict[str, Any] | None = None
) -> np.ndarray:
    """IMU sample times [s of the GPST day] plus ``time_offset_s``.

    ``upstream``: the first..last kept tick spans tag start .. tag start + last tag tick (the
    author's converter).  ``tag-fit``: the host arrival time from :func:`tag_clock_fit`.
    """
    rel_ms = (imu.tick_ms - imu.tick_ms[0]).astype(np.float64)
    if clock == "tag-fit":
        fit = clock_fit if clock_fit is not None else tag_clock_fit(imu, tag)
        if fit is None:
            raise UsageError("--imu-clock tag-fit: the .tag offsets do not match the IMU file")
        return tag.start_day_s + (fit["intercept_ms"] + fit["slope"] * rel_ms) / 1000.0 + time_offset_s
    if clock != "upstream":
        raise UsageError(f"--imu-clock: {clock!r} is not one of {', '.join(IMU_CLOCKS)}")
    span_s = tag.last_tick_ms / 1000.0 if tag.last_tick_ms > 0 else rel_ms[-1] / 1000.0
    return tag.start_day_s + rel_ms * (span_s / rel_ms[-1]) + time_offset_s


def _radii(lat_rad: np.ndarray | float) -> tuple[Any, Any]:
    s2 = np.sin(lat_rad) ** 2
    n = _A / np.sqrt(1.0 - _E2 * s2)
    m = _A * (1.0 - _E2) / (1.0 - _E2 * s2) ** 1.5
    return m, n


def differenced_velocity(pos: PosLog, max_dt_s: float = 0.6) -> np.ndarray:
    """ENU velocity [m/s] by central differences of the positions (one-sided at ends and gaps).

    The receiver's NAV-PVT velocity lags its own RTK positions by ~0.13 s on drive_0708; the
    differenced one does not.  Epochs whose neighbours are not RTK-fixed (or are missing) fall
    back to the NAV-PVT velocity when present.
    """
    n = len(pos)
    lat = np.radians(pos.lat_deg)
    lon = np.radians(pos.lon_deg)
    m, nn = _radii(lat)
    out = np.full((n, 3), np.nan)
    for i in range(n):
        lo, hi = max(i - 1, 0), min(i + 1, n - 1)
        if pos.t_day_s[i] - pos.t_day_s[lo] > max_dt_s:
            lo = i
        if pos.t_day_s[hi] - pos.t_day_s[i] > max_dt_s:
            hi = i
        fixed = pos.q[lo] == 1 and pos.q[hi] == 1
        dt = pos.t_day_s[hi] - pos.t_day_s[lo]
        if hi == lo or dt <= 0 or not fixed:
            if pos.vel_neu is not None:
                vn, ve, vu = pos.vel_neu[i]
                out[i] = (ve, vn, vu)
            continue
        dn = (lat[hi] - lat[lo]) * (m[i] + pos.h_m[i])
        de = (lon[hi] - lon[lo]) * (nn[i] + pos.h_m[i]) * math.cos(lat[i])
        du = pos.h_m[hi] - pos.h_m[lo]
        out[i] = (de / dt, dn / dt, du / dt)
    return out


def _r6(x: float) -> float:
    return round(float(x), 6)


def imu_samples(imu: ImuLog, t_day: np.ndarray) -> list[ImuSample]:
    # Rounded to 1e-6 m/s^2 and 1e-8 rad/s: far below the source's 0.001 g / 0.001 deg/s steps,
    # and it keeps the bundled MCAP small.
    acc = np.round(imu.acc_g * G0_MPS2, 6).tolist()
    gyr = np.round(np.radians(imu.gyro_dps), 8).tolist()
    tt = np.round(t_day, 6).tolist()
    tdev = (imu.tick_ms / 1000.0).tolist()
    return [
        ImuSample(t=tt[i], accel_mps2=acc[i], gyro_radps=gyr[i], t_device=tdev[i], seq=i)
        for i in range(len(tt))
    ]


def reference_poses(pos: PosLog, velocity: str = "diff") -> list[ReferencePose]:
    if velocity == "diff":
        v = differenced_velocity(pos)
    elif velocity == "pvt":
        v = (
            np.column_stack([pos.vel_neu[:, 1], pos.vel_neu[:, 0], pos.vel_neu[:, 2]])
            if pos.vel_neu is not None
            else np.full((len(pos), 3), np.nan)
        )
    else:
        raise UsageError(f"--reference-velocity: {velocity!r} is not one of diff, pvt")
    out = []
    for i in range(len(pos)):
        vel = None if np.any(np.isnan(v[i])) else [round(float(x), 4) for x in v[i]]
        h_std = float(math.sqrt((pos.sdn[i] ** 2 + pos.sde[i] ** 2) / 2.0))
        out.append(
            ReferencePose(
                t=_r6(pos.t_day_s[i]),
                lat_deg=float(pos.lat_deg[i]),
                lon_deg=float(pos.lon_deg[i]),
                alt_m=float(pos.h_m[i]),
                vel_enu_mps=vel,
                h_std_m=round(h_std, 5),
                quality=int(pos.q[i]),
            )
        )
    return out


def _course_speed(vn: float, ve: float) -> tuple[float, float | None]:
    speed = math.hypot(vn, ve)
    if speed < 0.3:  # course of a standing car is noise
        return speed, None
    c = math.degrees(math.atan2(ve, vn)) % 360.0
    return speed, (0.0 if c >= 360.0 else c)


def _t_utc(pos: PosLog, t_day: float) -> float:
    return round(pos.day0_gpst_s + t_day - GPST_UTC_LEAP_S, 6)


# RTKLIB Q -> NMEA GGA quality for the RTK pass-through (1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp)
_Q_TO_GGA = {1: 4, 2: 5, 3: 2, 4: 2, 5: 1, 6: 1}


def rtk_fixes(pos: PosLog) -> list[GnssFix]:
    """The RTK solution itself as GnssFix (4 Hz, GGA quality 4 fixed / 5 float)."""
    out = []
    for i in range(len(pos)):
        vel_ne = vel_u = None
        speed = course = None
        vel_std = None
        if pos.vel_neu is not None and not np.any(np.isnan(pos.vel_neu[i])):
            vn, ve, vu = (float(x) for x in pos.vel_neu[i])
            vel_ne, vel_u = [vn, ve], vu
            speed, course = _course_speed(vn, ve)
            assert pos.sdv_neu is not None
            vel_std = float(pos.sdv_neu[i, 0])
        out.append(
            GnssFix(
                t=_r6(pos.t_day_s[i]),
                quality=_Q_TO_GGA.get(int(pos.q[i]), 1),
                lat_deg=float(pos.lat_deg[i]),
                lon_deg=float(pos.lon_deg[i]),
                alt_m=float(pos.h_m[i]),
                t_utc=_t_utc(pos, float(pos.t_day_s[i])),
                vel_ne_mps=vel_ne,
                vel_u_mps=vel_u,
                speed_mps=speed,
                course_deg=course,
                num_sats=int(pos.ns[i]),
                hdop=round(3.0 / math.sqrt(max(int(pos.ns[i]), 1)), 2),
                h_std_m=round(float(math.sqrt((pos.sdn[i] ** 2 + pos.sde[i] ** 2) / 2.0)), 5),
                v_std_m=round(float(pos.sdu[i]), 5),
                vel_std_mps=vel_std,
            )
        )
    return out


def _select_rate(pos: PosLog, rate_hz: float) -> np.ndarray:
    """Indices of the epochs on the whole 1/rate grid (e.g. x.999 for 1 Hz, the receiver's second)."""
    if rate_hz <= 0:
        raise UsageError("--gnss-rate-hz must be > 0")
    period = 1.0 / rate_hz
    k = np.round(pos.t_day_s / period)
    near = np.abs(pos.t_day_s - k * period) < 0.02
    idx = np.nonzero(near)[0]
    # One epoch per grid slot.
    _, first = np.unique(k[idx], return_index=True)
    return np.asarray(idx[first], dtype=np.int64)


def degraded_fixes(pos: PosLog, d: Degradation) -> list[GnssFix]:
    """The RTK solution degraded like a plain GPS receiver (see :class:`Degradation`)."""
    rng = np.random.default_rng(d.seed)
    idx = _select_rate(pos, d.rate_hz)
    lat = np.radians(pos.lat_deg)
    m, nn = _radii(lat)
    sig = np.array([d.sigma_h_m, d.sigma_h_m, d.sigma_v_m])
    white = np.array([d.white_h_m, d.white_h_m, d.white_v_m])
    vsig = np.array([d.vel_sigma_mps, d.vel_sigma_mps, d.vel_sigma_u_mps])
    err = rng.standard_normal(3) * sig  # start in the stationary distribution
    h_std = math.hypot(d.sigma_h_m, d.white_h_m)
    v_std = math.hypot(d.sigma_v_m, d.white_v_m)
    out = []
    t_prev: float | None = None
    for i in idx:
        t = float(pos.t_day_s[i])
        if t_prev is not None:
            phi = math.exp(-(t - t_prev) / d.tau_s)
            err = phi * err + math.sqrt(1.0 - phi * phi) * sig * rng.standard_normal(3)
        t_prev = t
        e_n, e_e, e_u = err + white * rng.standard_normal(3)
        lat_d = float(pos.lat_deg[i] + math.degrees(e_n / (m[i] + pos.h_m[i])))
        lon_d = float(pos.lon_deg[i] + math.degrees(e_e / ((nn[i] + pos.h_m[i]) * math.cos(lat[i]))))
        dv = vsig * rng.standard_normal(3)
        vel_ne = vel_u = speed = course = vel_std = None
        if pos.vel_neu is not None and not np.any(np.isnan(pos.vel_neu[i])):
            vn, ve, vu = (float(x) for x in pos.vel_neu[i] + dv)
            vel_ne, vel_u = [round(vn, 3), round(ve, 3)], round(vu, 3)
            speed, course = _course_speed(vn, ve)
            speed = round(speed, 3)
            course = None if course is None else round(course, 2)
            assert pos.sdv_neu is not None
            vel_std = round(math.hypot(d.vel_sigma_mps, float(pos.sdv_neu[i, 0])), 4)
        ns = int(pos.ns[i])
        out.append(
            GnssFix(
                t=_r6(t),
                quality=1,
                lat_deg=round(lat_d, 8),  # ~1 mm, like a receiver's output resolution
                lon_deg=round(lon_d, 8),
                alt_m=round(float(pos.h_m[i] + e_u), 3),
                t_utc=_t_utc(pos, t),
                vel_ne_mps=vel_ne,
                vel_u_mps=vel_u,
                speed_mps=speed,
                course_deg=course,
                hdop=round(3.0 / math.sqrt(max(ns, 1)), 2),
                num_sats=ns,
                h_std_m=round(h_std, 4),
                v_std_m=round(v_std, 4),
                vel_std_mps=vel_std,
            )
        )
    return out


def drive_config(base: navd_config.Config | None = None) -> navd_config.Config:
    """The configuration stored with the drive: the base config plus the installation's mounting."""
    cfg = base if base is not None else navd_config.Config()
    return replace(
        cfg,
        imu=replace(cfg.imu, mounting_rpy_deg=list(DRIVE_0708_MOUNTING_RPY_DEG), rate_hz=100.0),
        gnss=replace(cfg.gnss, antenna_lever_arm_m=list(DRIVE_0708_LEVER_ARM_M)),
    )


SOURCE_DESCRIPTION = (
    "rtklibexplorer/GNSS_IMU data/drive_0708 (Tim Everett, BSD-3-Clause, commit 8235ee6c): "
    "car drive 2025-07-08 19:34-19:43 GPST near 40.097 N 105.147 W; roof-mounted MEMS IMU 100 Hz "
    "(g, deg/s, ms ticks) and u-blox NAV-PVT RTK solution 4 Hz"
)


def import_rtklib(
    imu_csv: str | Path,
    pos_file: str | Path,
    out: str | Path,
    *,
    tag_file: str | Path | None = None,
    gnss_mode: str = "degraded",
    degradation: Degradation | None = None,
    imu_time_offset_s: float | None = None,
    imu_clock: str = DEFAULT_IMU_CLOCK,
    reference_velocity: str = "diff",
    config: navd_config.Config | None = None,
    apply_drive_0708_mounting: bool = True,
    compression: str = "zstd",
    source: str = SOURCE_DESCRIPTION,
) -> ImportResult:
    """Convert the drive; returns the output path and the message counts per topic."""
    if gnss_mode not in ("degraded", "rtk"):
        raise UsageError(f"--gnss: {gnss_mode!r} is not one of degraded, rtk")
    d = degradation or Degradation()
    imu_path, pos_path = Path(imu_csv), Path(pos_file)
    tag_path = Path(tag_file) if tag_file is not None else imu_path.with_name(imu_path.name + ".tag")
    tag = read_tag(tag_path)
    imu = read_imu_csv(imu_path)
    pos = read_pos(pos_path)
    if pos.day0_gpst_s != tag.day0_gpst_s:
        # Express the IMU on the .pos day (keeps one time base if the logs straddle midnight).
        tag = replace(tag, day0_gpst_s=pos.day0_gpst_s)

    if imu_clock not in IMU_CLOCKS:
        raise UsageError(f"--imu-clock: {imu_clock!r} is not one of {', '.join(IMU_CLOCKS)}")
    if imu_time_offset_s is None:
        imu_time_offset_s = DEFAULT_IMU_TIME_OFFSET_S[imu_clock]
    fit = tag_clock_fit(imu, tag)
    if fit is not None:
        log.info(
            "%s: IMU clock %+.1f ppm against the host arrival ticks (residual %.1f ms); "
            "the upstream rescale implies %+.1f ppm",
            tag_path.name, fit["drift_ppm"], fit["residual_std_ms"], fit["upstream_ppm"],
        )
    t_imu = imu_times_day_s(imu, tag, imu_time_offset_s, clock=imu_clock, clock_fit=fit)
    imus = imu_samples(imu, t_imu)
    refs = reference_poses(pos, reference_velocity)
    fixes = rtk_fixes(pos) if gnss_mode == "rtk" else degraded_fixes(pos, d)

    cfg = drive_config(config) if apply_drive_0708_mounting else (config or navd_config.Config())
    options: dict[str, Any] = {
        "format": "rtklib",
        "imu_file": imu_path.name,
        "pos_file": pos_path.name,
        "tag_file": tag_path.name,
        "time_base": "t = GPST seconds since 00:00:00 GPST of the drive's day; log_time = t in ns",
        "gpst_day_start_s": pos.day0_gpst_s,
        "tag_start_gpst_s": tag.start_gpst_s,
        "imu_tick_scale": float((tag.last_tick_ms) / max(int(imu.tick_ms[-1] - imu.tick_ms[0]), 1)),
        "imu_time_offset_s": imu_time_offset_s,
        "imu_clock": imu_clock,
        "imu_clock_fit": fit,
        "imu_lines": imu.lines,
        "imu_edge_lines_skipped": imu.skipped_edges,
        "imu_bad_lines_skipped": imu.bad_lines,
        "pos_bad_lines_skipped": pos.bad_lines,
        "gnss_mode": gnss_mode,
        "reference_velocity": reference_velocity,
        "reference_quality": "RTKLIB Q: 1 fixed, 2 float, 5 single; all epochs kept",
    }
    if gnss_mode == "degraded":
        options["degradation"] = asdict(d)
    path, counts = write_streams(
        out, cfg, source, options, compression, [(topics.REFERENCE, refs), (topics.GNSS_FIX, fixes), (topics.IMU, imus)]
    )
    return ImportResult(path=path, counts=counts, options=options)

