"""Import a folder in navd's neutral CSV layout (architecture.md section 4) into MCAP.

Files (header row with these names; extra columns ignored; empty cells = missing; ``t_s`` one
time base for all files, seconds, any epoch >= 0):

* ``imu.csv`` (required): t_s, accel_x_mps2, accel_y_mps2, accel_z_mps2, gyro_x_radps,
  gyro_y_radps, gyro_z_radps; optional mag_x_ut, mag_y_ut, mag_z_ut.  IMU (body) frame; the
  mounting comes from the configuration ``[imu] mounting_rpy_deg``.
* ``gnss.csv`` (required): t_s, lat_deg, lon_deg, alt_m; optional vel_n_mps, vel_e_mps, vel_u_mps,
  speed_mps, course_deg, h_std_m, v_std_m, vel_std_mps, quality, num_sats, hdop.  A row with empty
  lat/lon is a no-fix epoch (quality 0).  Without h_std_m and hdop the engine uses the default std
  of the fix quality ([fusion] no_accuracy_pos_std_m); the import says so in one warning.
* ``wheel.csv`` (optional): t_s, speed_mps; optional fl_mps, fr_mps, rl_mps, rr_mps.
* ``reference.csv`` (optional): t_s, lat_deg, lon_deg, alt_m; optional vel_n_mps, vel_e_mps,
  vel_u_mps, roll_deg, pitch_deg, heading_deg.

A missing file or column stops the import (UsageError naming it); a row that does not parse
(bad number, value out of range) is skipped, counted and logged with its line number.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from navd import config as navd_config
from navd.importers.writer import write_streams
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ImuSample, ReferencePose, WheelSpeed
from navd.model.schema import ValidationError, validate

log = logging.getLogger(__name__)

IMU_REQUIRED = ("t_s", "accel_x_mps2", "accel_y_mps2", "accel_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps")
IMU_OPTIONAL = ("mag_x_ut", "mag_y_ut", "mag_z_ut")
GNSS_REQUIRED = ("t_s", "lat_deg", "lon_deg", "alt_m")
GNSS_OPTIONAL = (
    "vel_n_mps", "vel_e_mps", "vel_u_mps", "speed_mps", "course_deg", "h_std_m", "v_std_m",
    "vel_std_mps", "quality", "num_sats", "hdop",
)
ACCURACY_COLUMNS = ("h_std_m", "hdop")
WHEEL_REQUIRED = ("t_s", "speed_mps")
WHEEL_OPTIONAL = ("fl_mps", "fr_mps", "rl_mps", "rr_mps")
REFERENCE_REQUIRED = ("t_s", "lat_deg", "lon_deg", "alt_m")
REFERENCE_OPTIONAL = ("vel_n_mps", "vel_e_mps", "vel_u_mps", "roll_deg", "pitch_deg", "heading_deg")


class _RowError(ValueError):
    pass


@dataclass
class CsvImportResult:
    path: Path
    counts: dict[str, int]
    skipped: dict[str, int] = field(default_factory=dict)
    no_accuracy: str = ""  # the warning given when fixes lack h_std_m and hdop


Row = dict[str, str | None]


def _num(name: str, text: str | None) -> float | None:
    if text is None:
        return None
    s = text.strip()
    if not s or s.lower() in ("nan", "na", "null"):
        return None
    try:
        v = float(s)
    except ValueError:
        raise _RowError(f"{name} {s!r} is not a number") from None
    if not math.isfinite(v):
        raise _RowError(f"{name} {s!r} is not finite")
    return v


def _read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...]) -> tuple[list[tuple[int, Row]], list[str]]:
    """Rows as {column: float | None} with their line numbers; the optional columns present."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise UsageError(f"cannot read {path}: no such file") from None
    except OSError as e:
        raise UsageError(f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not UTF-8 text") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise UsageError(f"{path.name}: empty file (header needed: {', '.join(required)})") from None
    missing = [c for c in required if c not in header]
    if missing:
        raise UsageError(
            f"{path.name}: missing column {missing[0]} (required: {', '.join(required)})"
        )
    cols = {c: header.index(c) for c in (*required, *optional) if c in header}
    rows: list[tuple[int, Row]] = []
    for lineno, cells in enumerate(reader, start=2):
        if not cells or all(not c.strip() for c in cells):
            continue
        row: Row = {c: (cells[i] if i < len(cells) else None) for c, i in cols.items()}
        rows.append((lineno, row))
    return rows, [c for c in optional if c in header]


def _convert(
    path: Path,
    rows: list[tuple[int, Row]],
    build: Callable[[dict[str, float | None]], Any],
    skipped: dict[str, int],
) -> list[Any]:
    out = []
    bad = 0
    first_reason = ""
    for lineno, raw in rows:
        try:
            vals = {k: _num(k, v) for k, v in raw.items()}
            if vals.get("t_s") is None:
                raise _RowError("t_s is empty")
            assert vals["t_s"] is not None
            if vals["t_s"] < 0:
                raise _RowError("t_s is negative (MCAP log times are unsigned)")
            out.append(build(vals))
        except (_RowError, ValidationError) as e:
            bad += 1
            if not first_reason:
                first_reason = f"line {lineno}: {e}"
    if bad:
        skipped[path.name] = bad
        log.warning("%s: skipped %d of %d rows that do not parse (first: %s)", path.name, bad, len(rows), first_reason)
    if rows and not out:
        raise UsageError(f"{path.name}: no usable rows ({first_reason})")
    # One time base, in time order (stable for equal times).
    out.sort(key=lambda m: m.t)
    return out


def _req(vals: dict[str, float | None], name: str) -> float:
    v = vals.get(name)
    if v is None:
        raise _RowError(f"{name} is empty")
    return v


def _imu(vals: dict[str, float | None], seq: list[int]) -> ImuSample:
    mag = None
    if all(vals.get(c) is not None for c in IMU_OPTIONAL):
        mag = [vals[c] for c in IMU_OPTIONAL]
    s = ImuSample(
        t=_req(vals, "t_s"),
        accel_mps2=[_req(vals, c) for c in IMU_REQUIRED[1:4]],
        gyro_radps=[_req(vals, c) for c in IMU_REQUIRED[4:7]],
        mag_ut=mag,  # type: ignore[arg-type]
        seq=seq[0],
    )
    seq[0] += 1
    return s


def _gnss(vals: dict[str, float | None]) -> GnssFix:
    t = _req(vals, "t_s")
    lat, lon, alt = vals.get("lat_deg"), vals.get("lon_deg"), vals.get("alt_m")
    q = vals.get("quality")
    if lat is None or lon is None:
        return GnssFix(t=t, quality=0)
    vn, ve = vals.get("vel_n_mps"), vals.get("vel_e_mps")
    speed = vals.get("speed_mps")
    if speed is None and vn is not None and ve is not None:
        speed = math.hypot(vn, ve)
    ns = vals.get("num_sats")
    fix = GnssFix(
        t=t,
        quality=int(q) if q is not None else 1,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
        vel_ne_mps=[vn, ve] if vn is not None and ve is not None else None,
        vel_u_mps=vals.get("vel_u_mps"),
        speed_mps=speed,
        course_deg=vals.get("course_deg"),
        h_std_m=vals.get("h_std_m"),
        v_std_m=vals.get("v_std_m"),
        vel_std_mps=vals.get("vel_std_mps"),
        num_sats=int(ns) if ns is not None else None,
        hdop=vals.get("hdop"),
    )
    validate(fix)  # out-of-range values (lat 95, quality 12, ...) make the row a skipped one
    return fix


def _wheel(vals: dict[str, float | None], counted: list[str]) -> WheelSpeed:
    names = [c[:-4] for c in WHEEL_OPTIONAL if vals.get(c) is not None]
    speeds = [vals[f"{n}_mps"] for n in names]
    speed = vals.get("speed_mps")
    if speed is None:
        use = [v for n, v in zip(names, speeds, strict=True) if n in counted] or speeds
        if not use:
            raise _RowError("speed_mps is empty and no wheel speeds are given")
        speed = sum(v for v in use if v is not None) / len(use)
    return WheelSpeed(t=_req(vals, "t_s"), wheel_mps=speeds, speed_mps=speed, wheels=names or None)  # type: ignore[arg-type]


def _reference(vals: dict[str, float | None]) -> ReferencePose:
    vel = [vals.get("vel_e_mps"), vals.get("vel_n_mps"), vals.get("vel_u_mps")]
    ref = ReferencePose(
        t=_req(vals, "t_s"),
        lat_deg=_req(vals, "lat_deg"),
        lon_deg=_req(vals, "lon_deg"),
        alt_m=_req(vals, "alt_m"),
        vel_enu_mps=vel if all(v is not None for v in vel) else None,  # type: ignore[arg-type]
        roll_deg=vals.get("roll_deg"),
        pitch_deg=vals.get("pitch_deg"),
        heading_deg=vals.get("heading_deg"),
    )
    validate(ref)
    return ref


def import_csv(
    src_dir: str | Path,
    out: str | Path,
    *,
    config: navd_config.Config | None = None,
    compression: str = "zstd",
) -> CsvImportResult:
    """Convert a neutral-CSV folder; returns the output path, counts per topic and skipped rows."""
    d = Path(src_dir)
    if not d.is_dir():
        raise UsageError(f"cannot read {d}: not a directory (expected a folder with imu.csv and gnss.csv)")
    cfg = config or navd_config.Config()
    skipped: dict[str, int] = {}
    seq = [0]

    imu_rows, imu_opt = _read_table(d / "imu.csv", IMU_REQUIRED, IMU_OPTIONAL)
    gnss_rows, gnss_opt = _read_table(d / "gnss.csv", GNSS_REQUIRED, GNSS_OPTIONAL)
    streams: list[tuple[str, list[Any]]] = [
        (topics.IMU, _convert(d / "imu.csv", imu_rows, lambda v: _imu(v, seq), skipped)),
        (topics.GNSS_FIX, _convert(d / "gnss.csv", gnss_rows, _gnss, skipped)),
    ]
    present = {"imu.csv": imu_opt, "gnss.csv": gnss_opt}
    no_accuracy = no_accuracy_note(streams[1][1], cfg)
    if no_accuracy:
        log.warning("%s", no_accuracy)
    if (d / "wheel.csv").exists():
        rows, opt = _read_table(d / "wheel.csv", WHEEL_REQUIRED, WHEEL_OPTIONAL)
        counted = list(cfg.can.counted_wheels)
        streams.append((topics.WHEEL, _convert(d / "wheel.csv", rows, lambda v: _wheel(v, counted), skipped)))
        present["wheel.csv"] = opt
    if (d / "reference.csv").exists():
        rows, opt = _read_table(d / "reference.csv", REFERENCE_REQUIRED, REFERENCE_OPTIONAL)
        streams.append((topics.REFERENCE, _convert(d / "reference.csv", rows, _reference, skipped)))
        present["reference.csv"] = opt
    # The IMU counter follows time order.
    imu_sorted = streams[0][1]
    for i, s in enumerate(imu_sorted):
        if s.seq != i:
            imu_sorted[i] = ImuSample(t=s.t, accel_mps2=s.accel_mps2, gyro_radps=s.gyro_radps, mag_ut=s.mag_ut, seq=i)

    options = {
        "format": "csv",
        "dir": d.name,
        "optional_columns": present,
        "skipped_rows": skipped,
        "time_base": "t = t_s of the CSV files; log_time = t in ns",
    }
    if no_accuracy:
        options["no_accuracy"] = no_accuracy
    path, counts = write_streams(out, cfg, f"neutral CSV folder {d.name}", options, compression, streams)
    return CsvImportResult(path=path, counts=counts, skipped=skipped, no_accuracy=no_accuracy)


def no_accuracy_note(fixes: list[GnssFix], cfg: navd_config.Config) -> str:
    """The one warning for fixes without h_std_m and hdop ("" when every fix has an accuracy)."""
    from navd.estimation.measurements import QUALITY_CLASS_NAMES, has_accuracy, quality_class

    lacking = [f for f in fixes if f.has_fix and not has_accuracy(f)]
    if not lacking:
        return ""
    fu = cfg.fusion
    used = sorted({quality_class(f.quality) for f in lacking})
    stds = ", ".join(f"{QUALITY_CLASS_NAMES[c]} {fu.no_accuracy_pos_std_m[c]:g} m / {fu.no_accuracy_vel_std_mps[c]:g} m/s"
                     for c in used)
    n_fix = sum(1 for f in fixes if f.has_fix)
    return (f"no accuracy in gnss.csv: using the default std by fix quality ({stds}; [fusion] "
            f"no_accuracy_pos_std_m, no_accuracy_vel_std_mps) for {len(lacking)} of {n_fix} fixes "
            f"(columns h_std_m and hdop are empty or absent)")
