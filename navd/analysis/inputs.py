"""Load IMU logs for analysis: navd MCAP (/imu), CSV (neutral imu.csv or mapped columns), R .rda.

Everything comes back as :class:`ImuLog`: SI channels (rad/s, m/s^2, uT) named gyro_x..z,
accel_x..z, mag_x..z, a time vector in seconds and the sample rate.  Analyses assume uniform
sampling; :attr:`ImuLog.gaps` counts intervals longer than 1.5 sample periods so a command can
say so instead of silently averaging over holes.

``--columns`` mapping (CSV): comma-separated ``channel=column[:unit]`` items, where column is a
header name or a 0-based index (then the file may have no header), e.g.
``t=6:ms,accel_x=0:g,accel_y=1:g,accel_z=2:g,gyro_x=3:deg/s,gyro_y=4:deg/s,gyro_z=5:deg/s``.
"""

from __future__ import annotations

import csv
import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from navd.model import topics
from navd.model.constants import STANDARD_GRAVITY_MPS2
from navd.model.errors import UsageError

log = logging.getLogger(__name__)

G0 = STANDARD_GRAVITY_MPS2  # used for the unit g

CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z", "mag_x", "mag_y", "mag_z")
GROUPS = {"gyro": CHANNELS[0:3], "accel": CHANNELS[3:6], "mag": CHANNELS[6:9]}
SI_UNIT = {"gyro": "rad/s", "accel": "m/s^2", "mag": "uT", "t": "s"}

# unit -> (kind, factor to SI)
UNITS: dict[str, tuple[str, float]] = {
    "rad/s": ("gyro", 1.0),
    "deg/s": ("gyro", math.pi / 180.0),
    "deg/h": ("gyro", math.pi / 180.0 / 3600.0),
    "m/s^2": ("accel", 1.0),
    "mps2": ("accel", 1.0),
    "g": ("accel", G0),
    "mg": ("accel", G0 * 1e-3),
    "ut": ("mag", 1.0),
    "nt": ("mag", 1e-3),
    "gauss": ("mag", 100.0),
    "mgauss": ("mag", 0.1),
    "t": ("mag", 1e6),
    "s": ("t", 1.0),
    "ms": ("t", 1e-3),
    "us": ("t", 1e-6),
    "ns": ("t", 1e-9),
}

# neutral imu.csv layout (architecture.md section 4)
NEUTRAL = {
    "t": "t_s",
    "accel_x": "accel_x_mps2",
    "accel_y": "accel_y_mps2",
    "accel_z": "accel_z_mps2",
    "gyro_x": "gyro_x_radps",
    "gyro_y": "gyro_y_radps",
    "gyro_z": "gyro_z_radps",
    "mag_x": "mag_x_ut",
    "mag_y": "mag_y_ut",
    "mag_z": "mag_z_ut",
}


@dataclass
class ImuLog:
    """IMU channels in SI units (rad/s, m/s^2, uT), uniform rate assumed."""

    t_s: NDArray[np.float64]
    channels: dict[str, NDArray[np.float64]]
    rate_hz: float
    source: str
    gaps: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def names(self, wanted: Sequence[str] | None = None) -> list[str]:
        """Channel names present, optionally filtered by names or groups (gyro, accel, mag)."""
        if not wanted:
            return [c for c in CHANNELS if c in self.channels]
        out: list[str] = []
        for w in wanted:
            for c in GROUPS.get(w, (w,)):
                if c not in self.channels:
                    raise UsageError(f"channel {c!r} is not in {self.source} (has: {', '.join(self.channels)})")
                if c not in out:
                    out.append(c)
        return out

    def matrix(self, names: Sequence[str]) -> NDArray[np.float64]:
        return np.stack([self.channels[c] for c in names], axis=1)

    def window(self, start_s: float | None = None, end_s: float | None = None) -> ImuLog:
        """The part between start_s and end_s, in seconds from the first sample."""
        if start_s is None and end_s is None:
            return self
        t0 = self.t_s[0] if self.n else 0.0
        rel = self.t_s - t0
        sel = np.ones(self.n, dtype=bool)
        if start_s is not None:
            sel &= rel >= start_s
        if end_s is not None:
            sel &= rel < end_s
        if not np.any(sel):
            raise UsageError(f"{self.source}: no samples between {start_s} and {end_s} s")
        return ImuLog(
            t_s=self.t_s[sel],
            channels={k: v[sel] for k, v in self.channels.items()},
            rate_hz=self.rate_hz,
            source=self.source,
            gaps=count_gaps(self.t_s[sel], self.rate_hz),
            notes=list(self.notes),
        )


def kind(channel: str) -> str:
    return channel.split("_", 1)[0]


def count_gaps(t_s: NDArray[np.float64], rate_hz: float) -> int:
    if t_s.size < 2:
        return 0
    return int(np.count_nonzero(np.diff(t_s) > 1.5 / rate_hz))


def _rate_from_t(t_s: NDArray[np.float64], source: str) -> float:
    if t_s.size < 2:
        raise UsageError(f"{source}: too few samples to know the rate (give --rate)")
    dt = float(np.median(np.diff(t_s)))
    if not dt > 0:
        raise UsageError(f"{source}: time column is not increasing (give --rate)")
    return 1.0 / dt


def _finish(t: NDArray[np.float64] | None, ch: dict[str, NDArray[np.float64]], rate_hz: float | None, source: str) -> ImuLog:
    if not ch:
        raise UsageError(f"{source}: no IMU channels found")
    n = next(iter(ch.values())).size
    if n < 4:
        raise UsageError(f"{source}: only {n} samples")
    if t is None:
        if rate_hz is None:
            raise UsageError(f"{source}: no time column: give --rate")
        t = np.arange(n) / rate_hz
    rate = float(rate_hz) if rate_hz else _rate_from_t(t, source)
    # rows with a missing value in any channel are dropped, counted and said
    good = np.isfinite(t)
    for v in ch.values():
        good &= np.isfinite(v)
    notes = []
    if not np.all(good):
        notes.append(f"dropped {int(np.count_nonzero(~good))} rows with missing values")
        log.warning("%s: %s", source, notes[-1])
        t = t[good]
        ch = {k: v[good] for k, v in ch.items()}
    gaps = count_gaps(t, rate)
    if gaps:
        notes.append(f"{gaps} gaps longer than 1.5 sample periods (analysis treats samples as uniform)")
        log.warning("%s: %s", source, notes[-1])
    return ImuLog(t_s=t, channels=ch, rate_hz=rate, source=source, gaps=gaps, notes=notes)


def parse_columns(spec: str) -> dict[str, tuple[str, str | None]]:
    """``channel=column[:unit],...`` -> {channel: (column, unit)}."""
    out: dict[str, tuple[str, str | None]] = {}
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise UsageError(f"--columns item {item!r}: expected channel=column[:unit]")
        name, rhs = item.split("=", 1)
        name = name.strip()
        if name not in CHANNELS and name != "t":
            raise UsageError(f"--columns: unknown channel {name!r} (t, {', '.join(CHANNELS)})")
        col, _, unit = rhs.partition(":")
        if unit and unit.lower() not in UNITS:
            raise UsageError(f"--columns {name}: unknown unit {unit!r} (known: {', '.join(UNITS)})")
        if unit and UNITS[unit.lower()][0] != ("t" if name == "t" else kind(name)):
            raise UsageError(f"--columns {name}: unit {unit!r} does not fit the channel")
        out[name] = (col.strip(), unit.lower() if unit else None)
    if not out:
        raise UsageError("--columns is empty")
    return out


def load_csv(path: Path, columns: str | None = None, rate_hz: float | None = None) -> ImuLog:
    source = str(path)
    mapping: dict[str, tuple[str, str | None]]
    if columns:
        mapping = parse_columns(columns)
    else:
        mapping = {k: (v, None) for k, v in NEUTRAL.items()}
    by_index = all(col.isdigit() for col, _ in mapping.values())
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except UnicodeDecodeError:
        raise UsageError(f"{source}: not a UTF-8 text CSV") from None
    if not rows:
        raise UsageError(f"{source}: empty file")
    header = [h.strip() for h in rows[0]]
    if by_index:
        first_numeric = all(_is_number(x) for x in rows[0] if x.strip())
        data_rows = rows if first_numeric else rows[1:]
        idx = {k: int(col) for k, (col, _) in mapping.items()}
    else:
        data_rows = rows[1:]
        idx = {}
        for k, (col, _) in mapping.items():
            if col in header:
                idx[k] = header.index(col)
            elif columns or (k in ("t", "accel_x", "gyro_x") and not any(c in header for c in NEUTRAL.values())):
                raise UsageError(
                    f"{source}: no column {col!r} (header: {', '.join(header[:12])}); "
                    "use --columns channel=column[:unit],..."
                )
    width = max(idx.values()) + 1 if idx else 0
    arr = np.full((len(data_rows), len(idx)), np.nan)
    keys = list(idx)
    bad = 0
    for r, row in enumerate(data_rows):
        if len(row) < width:
            bad += 1
            continue
        for j, k in enumerate(keys):
            cell = row[idx[k]].strip()
            if cell:
                try:
                    arr[r, j] = float(cell)
                except ValueError:
                    bad += 1
                    break
    if bad:
        log.warning("%s: %d malformed rows skipped", source, bad)
    ch: dict[str, NDArray[np.float64]] = {}
    t: NDArray[np.float64] | None = None
    for j, k in enumerate(keys):
        unit = mapping[k][1]
        factor = UNITS[unit][1] if unit else 1.0
        values = arr[:, j] * factor
        if k == "t":
            t = values
        else:
            ch[k] = values
    # a mag triple that is entirely empty (optional columns) is not a channel
    for k in list(ch):
        if np.all(np.isnan(ch[k])):
            del ch[k]
    out = _finish(t, ch, rate_hz, source)
    if bad:
        out.notes.append(f"{bad} malformed rows skipped")
    return out


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def load_mcap(path: Path, rate_hz: float | None = None, topic: str = topics.IMU) -> ImuLog:
    from navd.recording.reader import RecordingError, open_recording

    try:
        rec = open_recording(path)
        t: list[float] = []
        acc: list[list[float]] = []
        gyr: list[list[float]] = []
        mag: list[list[float] | None] = []
        for msg in rec.messages(topics=[topic]):
            s = msg.value
            t.append(float(s.t))
            acc.append(list(s.accel_mps2))
            gyr.append(list(s.gyro_radps))
            mag.append(list(s.mag_ut) if s.mag_ut is not None else None)
    except RecordingError as e:
        raise UsageError(str(e)) from None
    if not t:
        raise UsageError(f"{path}: no messages on {topic}")
    ch: dict[str, NDArray[np.float64]] = {}
    a, g = np.asarray(acc), np.asarray(gyr)
    for i, ax in enumerate("xyz"):
        ch[f"gyro_{ax}"] = g[:, i]
        ch[f"accel_{ax}"] = a[:, i]
    if all(m is not None for m in mag):
        mm = np.asarray(mag, dtype=float)
        for i, ax in enumerate("xyz"):
            ch[f"mag_{ax}"] = mm[:, i]
    order = np.argsort(np.asarray(t), kind="stable")
    ta = np.asarray(t)[order]
    return _finish(ta, {k: v[order] for k, v in ch.items()}, rate_hz, str(path))


def load_rda(path: Path, rate_hz: float | None = None, gyro_unit: str = "deg/s", accel_unit: str = "g") -> ImuLog:
    """An R data file holding one IMU matrix (e.g. the imudata package's ADIS16405 runs).

    Columns are recognised by name (``Gyro. X``, ``Accel. Y``, ...); the R ``freq`` attribute
    gives the rate.  The files carry no units: gyro deg/s and accel g are assumed (as in the
    imudata ADIS16405 runs), overridable with gyro_unit/accel_unit.
    """
    try:
        import rdata
    except ImportError:
        raise UsageError("reading .rda needs the 'rdata' package (pip install 'navd[analysis]')") from None
    attrs: dict[str, object] = {}

    def _imu(obj: Any, a: Any) -> Any:
        attrs.update(a)
        return obj

    try:
        parsed = rdata.parser.parse_file(path)
        cmap = dict(rdata.conversion.DEFAULT_CLASS_MAP)
        cmap["imu"] = _imu
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            conv = rdata.conversion.convert(parsed, cmap)
    except Exception as e:  # rdata raises many kinds on foreign files
        raise UsageError(f"{path}: not a readable R data file ({type(e).__name__}: {e})") from None
    objs = [v for v in conv.values() if hasattr(v, "shape") and len(getattr(v, "shape", ())) == 2]
    if not objs:
        raise UsageError(f"{path}: no matrix object inside")
    obj = objs[0]
    values = np.asarray(obj, dtype=float)
    names: list[str] = []
    dimnames = attrs.get("dimnames")
    if isinstance(dimnames, list) and len(dimnames) == 2 and dimnames[1] is not None:
        names = [str(x) for x in dimnames[1]]
    elif hasattr(obj, "coords") and len(obj.dims) == 2 and obj.dims[1] in obj.coords:
        names = [str(x) for x in obj.coords[obj.dims[1]].values]
    if not names:
        names = ["Gyro. X", "Gyro. Y", "Gyro. Z", "Accel. X", "Accel. Y", "Accel. Z"][: values.shape[1]]
    freq = attrs.get("freq")
    rate = rate_hz or (float(np.asarray(freq).ravel()[0]) if freq is not None else None)
    gf, af = UNITS[gyro_unit][1], UNITS[accel_unit][1]
    ch: dict[str, NDArray[np.float64]] = {}
    for j, nm in enumerate(names):
        low = nm.lower().replace(".", "").replace(" ", "")
        axis = low[-1]
        if axis not in "xyz":
            continue
        if low.startswith("gyro"):
            ch[f"gyro_{axis}"] = values[:, j] * gf
        elif low.startswith("accel") or low.startswith("acc"):
            ch[f"accel_{axis}"] = values[:, j] * af
        elif low.startswith("mag"):
            ch[f"mag_{axis}"] = values[:, j]
    out = _finish(None, ch, rate, str(path))
    out.notes.append(f"units assumed: gyro {gyro_unit}, accel {accel_unit}")
    return out


def load_imu(path: str | Path, rate_hz: float | None = None, columns: str | None = None) -> ImuLog:
    """Load an IMU log by its extension: .mcap, .csv/.txt, .rda/.rdata."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"cannot read {p}: no such file")
    if p.is_dir():
        cand = p / "imu.csv"
        if not cand.exists():
            raise UsageError(f"{p} is a directory without imu.csv")
        p = cand
    suffix = "".join(p.suffixes[-1:]).lower()
    name = p.name.lower()
    try:
        if name.endswith(".mcap") or name.endswith(".mcap.part"):
            if columns:
                raise UsageError("--columns applies to CSV input only")
            return load_mcap(p, rate_hz)
        if suffix in (".rda", ".rdata"):
            return load_rda(p, rate_hz)
        if suffix in (".csv", ".txt", ".tsv") or columns:
            return load_csv(p, columns, rate_hz)
    except OSError as e:
        raise UsageError(f"cannot read {p}: {e.strerror or e}") from None
    raise UsageError(f"{p}: unknown input format (use .mcap, .csv or .rda)")
