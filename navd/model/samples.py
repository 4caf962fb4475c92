"""navd's message types (architecture.md section 4).

Every type here is the single definition that yields its JSON Schema, its
JSON encoding and its validation (see :mod:`navd.model.schema`).  SI units inside;
degrees only where the contract names them (``*_deg``).

Time: ``t`` is float seconds on the navd timeline (host monotonic clock live,
the dataset's own time base for imported data).  MCAP ``log_time`` keeps the
integer nanoseconds of arrival; :func:`t_to_ns` converts.

Frames: ``body`` is the IMU's own sensor frame; ``vehicle`` is forward-right-
down; the navigation frame is local ENU (east-north-up).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from navd.model import topics
from navd.model.fast_init import fast_frozen_init
from navd.model.schema import decode, encode, from_dict, json_schema, message, spec, to_dict, validate

NAV_MODES = ("warming", "aligning", "navigating", "zvu", "outage", "degraded")

__all__ = [
    "NAV_MODES",
    "Diagnostics",
    "Event",
    "GnssFix",
    "ImuSample",
    "NavBiases",
    "NavState",
    "NavStd",
    "ReferencePose",
    "WheelSpeed",
    "decode",
    "encode",
    "from_dict",
    "json_schema",
    "ns_to_t",
    "replace",
    "t_to_ns",
    "to_dict",
    "validate",
]


def t_to_ns(t_s: float) -> int:
    """Seconds on the navd timeline to integer nanoseconds (MCAP log_time)."""
    return int(round(t_s * 1e9))


def ns_to_t(t_ns: int) -> float:
    return t_ns / 1e9


@message("navd.ImuSample")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU sample: specific force, angular rate and magnetic field in the body (IMU) frame."""

    t: float = spec(doc="sample time on the navd timeline", unit="s")
    accel_mps2: list[float] = spec(doc="specific force, body frame x/y/z", unit="m/s^2", length=3)
    gyro_radps: list[float] = spec(doc="angular rate, body frame x/y/z", unit="rad/s", length=3)
    mag_ut: list[float] | None = spec(
        doc="magnetic field, body frame x/y/z", unit="uT", length=3, default=None
    )
    t_device: float | None = spec(doc="device clock, unwrapped", unit="s", default=None)
    seq: int = spec(doc="sample counter (device sequence or running count)", minimum=0, default=0)


@message("navd.GnssFix")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class GnssFix:
    """One GNSS epoch. quality 0 means no fix: then position fields are null, never 0/0."""

    t: float = spec(doc="time of the fix on the navd timeline", unit="s")
    quality: int = spec(
        doc="0 no fix, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning (NMEA GGA codes)",
        minimum=0,
        maximum=9,
    )
    lat_deg: float | None = spec(doc="WGS-84 latitude", unit="deg", minimum=-90, maximum=90, default=None)
    lon_deg: float | None = spec(
        doc="WGS-84 longitude", unit="deg", minimum=-180, maximum=180, default=None
    )
    alt_m: float | None = spec(doc="height above the WGS-84 ellipsoid", unit="m", default=None)
    t_utc: float | None = spec(doc="UTC time of fix, seconds since 1970", unit="s", default=None)
    vel_ne_mps: list[float] | None = spec(
        doc="horizontal velocity north/east", unit="m/s", length=2, default=None
    )
    vel_u_mps: float | None = spec(doc="vertical velocity, up", unit="m/s", default=None)
    speed_mps: float | None = spec(doc="speed over ground", unit="m/s", minimum=0, default=None)
    course_deg: float | None = spec(
        doc="course over ground, clockwise from true north", unit="deg", minimum=0, maximum=360,
        default=None,
    )
    hdop: float | None = spec(doc="horizontal dilution of precision", minimum=0, default=None)
    num_sats: int | None = spec(doc="satellites used", minimum=0, default=None)
    h_std_m: float | None = spec(doc="horizontal position std (per axis)", unit="m", minimum=0, default=None)
    v_std_m: float | None = spec(doc="vertical position std", unit="m", minimum=0, default=None)
    vel_std_mps: float | None = spec(doc="velocity std (per axis)", unit="m/s", minimum=0, default=None)
    t_host: float | None = spec(doc="host arrival time of the epoch's last sentence", unit="s", default=None)
    latency_s: float | None = spec(doc="estimated receiver output latency (arrival - fix time)", unit="s", default=None)
    alt_msl_m: float | None = spec(doc="height above mean sea level (geoid) as the receiver reported it", unit="m", default=None)
    tod_utc_s: float | None = spec(
        doc="UTC time of day of the fix (known even when the date is not)", unit="s", minimum=0, maximum=86401, default=None
    )
    geoid_sep_m: float | None = spec(
        doc="geoid separation (ellipsoid - geoid) from the receiver; when null alt_m is null too", unit="m", default=None
    )

    @property
    def has_fix(self) -> bool:
        return self.quality > 0 and self.lat_deg is not None and self.lon_deg is not None


@message("navd.WheelSpeed")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class WheelSpeed:
    """Wheel speeds from the CAN bus, an OBD-II adapter (speed only) or a dataset, on the navd timeline."""

    t: float = spec(doc="time on the navd timeline", unit="s")
    wheel_mps: list[float] = spec(doc="per-wheel speeds in the configured order (e.g. fl, fr, rl, rr)", unit="m/s")
    speed_mps: float | None = spec(doc="vehicle speed (mean of the counted wheels or the car's own signal)", unit="m/s", default=None)
    wheels: list[str] | None = spec(doc="names of the wheels, same order as wheel_mps", default=None)
    speed_std_mps: float | None = spec(doc="std of speed_mps when the source states it (OBD-II: 1 km/h steps, ECU "
                                       "filtering); null: [fusion] wheel_std_mps", unit="m/s", minimum=0, default=None)


@message("navd.NavStd")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class NavStd:
    """One-sigma uncertainties of the navigation state."""

    position_m: float = spec(doc="horizontal position std (RMS of east and north)", unit="m", minimum=0)
    velocity_mps: float = spec(doc="horizontal velocity std (RMS of east and north)", unit="m/s", minimum=0)
    heading_deg: float = spec(doc="heading std", unit="deg", minimum=0)


@message("navd.NavBiases")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class NavBiases:
    """Estimated sensor biases (body frame; a filter fills what it models, zeros otherwise)."""

    accel_mps2: list[float] = spec(doc="accelerometer bias x/y/z", unit="m/s^2", length=3)
    gyro_radps: list[float] = spec(doc="gyroscope bias x/y/z", unit="rad/s", length=3)


@message("navd.NavState")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class NavState:
    """The navigation solution published by the engine."""

    t: float = spec(doc="state time (newest IMU sample) on the navd timeline", unit="s")
    mode: str = spec(doc="engine mode", choices=NAV_MODES)
    filter: str = spec(doc="name of the filter that produced the state")
    lat_deg: float | None = spec(doc="WGS-84 latitude", unit="deg", minimum=-90, maximum=90)
    lon_deg: float | None = spec(doc="WGS-84 longitude", unit="deg", minimum=-180, maximum=180)
    alt_m: float | None = spec(doc="height above the ellipsoid", unit="m")
    vel_enu_mps: list[float] = spec(doc="velocity east/north/up", unit="m/s", length=3)
    speed_mps: float = spec(doc="horizontal speed", unit="m/s", minimum=0)
    heading_deg: float | None = spec(doc="vehicle heading, clockwise from north", unit="deg")
    roll_deg: float | None = spec(doc="roll of the vehicle frame", unit="deg")
    pitch_deg: float | None = spec(doc="pitch of the vehicle frame", unit="deg")
    distance_m: float = spec(doc="travelled distance since start", unit="m", minimum=0)
    std: NavStd = spec(doc="one-sigma uncertainties")
    biases: NavBiases | None = spec(doc="estimated sensor biases", default=None)
    t_fused: float | None = spec(doc="time of the fused state on the delayed horizon", unit="s", default=None)
    extra: dict[str, Any] | None = spec(doc="filter-specific states (e.g. scale factors, mounting angles)", default=None)


@message("navd.Event")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened: alignment done, ZVU start/end, GPS lost, a vehicle event, ..."""

    t: float = spec(doc="time on the navd timeline", unit="s")
    kind: str = spec(doc="event kind, dotted lower case (e.g. gnss.lost, zvu.start, vehicle.gear_shift)")
    detail: str = spec(doc="human-readable detail", default="")
    confidence: float | None = spec(doc="confidence 0..1 for detected events", minimum=0, maximum=1, default=None)
    data: dict[str, Any] | None = spec(doc="structured detail", default=None)


@message("navd.Diagnostics")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class Diagnostics:
    """Per-device state and counters, and the engine's health."""

    t: float = spec(doc="time on the navd timeline", unit="s")
    devices: dict[str, Any] = spec(doc="per device: {state, counters{...}, rate_hz, ...}")
    engine: dict[str, Any] | None = spec(doc="engine health: mode, test ratios, overruns, ...", default=None)
    recorder: dict[str, Any] | None = spec(doc="recording state: file, bytes, drops", default=None)


@message("navd.ReferencePose")
@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ReferencePose:
    """Reference truth from a dataset (e.g. an RTK-fixed solution)."""

    t: float = spec(doc="time on the navd timeline", unit="s")
    lat_deg: float = spec(doc="WGS-84 latitude", unit="deg", minimum=-90, maximum=90)
    lon_deg: float = spec(doc="WGS-84 longitude", unit="deg", minimum=-180, maximum=180)
    alt_m: float = spec(doc="height above the ellipsoid", unit="m")
    vel_enu_mps: list[float] | None = spec(doc="velocity east/north/up", unit="m/s", length=3, default=None)
    roll_deg: float | None = spec(doc="roll", unit="deg", default=None)
    pitch_deg: float | None = spec(doc="pitch", unit="deg", default=None)
    heading_deg: float | None = spec(doc="heading clockwise from north", unit="deg", default=None)
    h_std_m: float | None = spec(doc="horizontal std of the reference", unit="m", minimum=0, default=None)
    quality: int | None = spec(doc="source quality code (e.g. RTKLIB Q)", default=None)


MESSAGE_TYPES: tuple[type, ...] = (
    ImuSample,
    GnssFix,
    WheelSpeed,
    NavState,
    Event,
    Diagnostics,
    ReferencePose,
)

# The MCAP topics of the contract and the type each carries (JSON channels).
TOPIC_TYPES: dict[str, type] = {
    topics.IMU: ImuSample,
    topics.GNSS_FIX: GnssFix,
    topics.WHEEL: WheelSpeed,
    topics.NAV_STATE: NavState,
    topics.NAV_EVENTS: Event,
    topics.DIAGNOSTICS: Diagnostics,
    topics.REFERENCE: ReferencePose,
}
RAW_TOPICS = topics.RAW_TOPICS
LOCATION_TOPICS = topics.LOCATION_TOPICS
