"""navd's configuration: one TOML file, every key with a default.

Each section is a frozen dataclass below; its fields (with :func:`navd.schema.spec`
metadata) are the documentation, the defaults and the validation at once.
``navd config --print-default`` renders them as the commented default file
(shipped as ``systemd/navd.toml``).  An unknown key or a bad value raises
:class:`ConfigError` naming ``[section] key`` and what is allowed.

The ``[zenoh]`` table is the one exception: it is passed to Zenoh as JSON5
unchanged (any Zenoh option can be set there).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args, get_origin

from navd.schema import ValidationError, _parse_value, _unwrap_optional, spec

DEFAULT_PATH = Path("/etc/navd/navd.toml")

FILTER_NAMES = ("baseline", "lkf", "kpka", "ikf", "ekf", "aekf", "ukf", "pf", "ins", "ins-ukf", "deadreckoning")


class ConfigError(ValueError):
    """A configuration problem; str() is a one-line reason naming the key."""


@dataclass(frozen=True)
class VehicleConfig:
    id: str = spec(doc="vehicle id used in Zenoh key expressions navd/<id>/...", default="car-1")


@dataclass(frozen=True)
class ImuConfig:
    driver: str = spec(doc="IMU driver", choices=("motionnode", "none"), default="motionnode")
    url: str = spec(
        doc="pyserial URL: /dev/motionnode, socket://host:32079 (Motion Service), ...",
        default="/dev/motionnode",
    )
    protocol: str = spec(
        doc="wire format: sdk = Motion SDK stream (documented); legacy-serial = direct USB "
        "serial packets (partly inferred, see firmware_interface/PROTOCOL.md)",
        choices=("sdk", "legacy-serial"),
        default="sdk",
    )
    baud: int = spec(doc="serial baud rate", minimum=1200, default=57600)
    rate_hz: float = spec(doc="requested sample rate", unit="Hz", minimum=1, maximum=1000, default=100.0)
    mounting_rpy_deg: list[float] = spec(
        doc="rotation IMU (body) frame -> vehicle frame (forward-right-down) as roll, pitch, yaw Euler angles (ZYX)",
        unit="deg",
        length=3,
        default_factory=lambda: [0.0, 0.0, 0.0],
    )


@dataclass(frozen=True)
class GnssConfig:
    driver: str = spec(doc="GNSS driver", choices=("nmea", "none"), default="nmea")
    url: str = spec(doc="pyserial URL of the receiver", default="/dev/ttyACM0")
    baud: int = spec(doc="serial baud rate", minimum=1200, default=9600)
    require_checksum: bool = spec(doc="drop sentences without a checksum", default=True)
    uere_m: float = spec(
        doc="user equivalent range error used for position std = HDOP * UERE when GST is absent",
        unit="m",
        minimum=0.1,
        default=4.0,
    )
    latency_s: float = spec(doc="receiver output latency assumed before it is estimated", unit="s", minimum=0, default=0.0)
    antenna_lever_arm_m: list[float] = spec(
        doc="IMU to GNSS antenna in the vehicle frame (forward, right, down)",
        unit="m",
        length=3,
        default_factory=lambda: [0.0, 0.0, 0.0],
    )


@dataclass(frozen=True)
class CanConfig:
    enabled: bool = spec(doc="read wheel speeds from CAN", default=False)
    interface: str = spec(doc="python-can interface (socketcan, pcan, kvaser, slcan, virtual, ...)", default="socketcan")
    channel: str = spec(doc="python-can channel", default="can0")
    bitrate: int = spec(doc="bus bit rate (where the interface sets it)", minimum=10000, default=500000)
    dbc: str = spec(doc="DBC file that decodes the wheel-speed message", default="")
    message: str = spec(doc="DBC message name carrying the wheel speeds", default="WHEEL_SPEEDS")
    wheel_signals: list[str] = spec(
        doc="signal names, one per wheel, in the order fl, fr, rl, rr",
        default_factory=lambda: ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"],
    )
    wheel_names: list[str] = spec(doc="names of the wheels, same order", default_factory=lambda: ["fl", "fr", "rl", "rr"])
    counted_wheels: list[str] = spec(doc="wheels averaged into the vehicle speed", default_factory=lambda: ["rl", "rr"])
    speed_signal: str = spec(doc="optional vehicle speed signal (empty: mean of counted wheels)", default="")
    unit: str = spec(doc="unit of the signals", choices=("km/h", "m/s", "mph"), default="km/h")
    silent_timeout_s: float = spec(doc="bus reported silent after this long without the message", unit="s", minimum=0.1, default=1.0)


@dataclass(frozen=True)
class EngineConfig:
    filter: str = spec(doc="estimation filter", choices=FILTER_NAMES, default="ekf")
    rate_hz: float = spec(doc="filter (prediction) rate", unit="Hz", minimum=1, maximum=1000, default=50.0)
    horizon_s: float = spec(doc="delayed fusion horizon: samples older than now - horizon are fused", unit="s", minimum=0, maximum=5, default=0.3)
    seed: int = spec(doc="random seed for stochastic filters (particle filter)", minimum=0, default=1)


@dataclass(frozen=True)
class NoiseConfig:
    """Sensor noise in the units Allan analysis gives (defaults: the thesis' MotionNode Tables 3.1/3.2)."""

    accel_vrw_mps_sqrth: float = spec(doc="accelerometer velocity random walk N", unit="m/s/sqrt(h)", minimum=0, default=0.06)
    gyro_arw_deg_sqrth: float = spec(doc="gyro angle random walk N", unit="deg/sqrt(h)", minimum=0, default=2.3)
    accel_bias_instability_mps2: float = spec(doc="accelerometer bias instability B", unit="m/s^2", minimum=0, default=2.9e-4)
    gyro_bias_instability_degph: float = spec(doc="gyro bias instability B", unit="deg/h", minimum=0, default=75.0)
    accel_bias_tau_s: float = spec(doc="accelerometer bias correlation time", unit="s", minimum=1, default=300.0)
    gyro_bias_tau_s: float = spec(doc="gyro bias correlation time", unit="s", minimum=1, default=300.0)


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = spec(doc="record inputs and outputs to MCAP", default=True)
    dir: str = spec(doc="directory for recordings", default="/var/lib/navd/recordings")
    compression: str = spec(doc="MCAP chunk compression", choices=("zstd", "lz4", "none"), default="zstd")
    chunk_size_kib: int = spec(doc="MCAP chunk size", unit="KiB", minimum=16, default=512)
    flush_interval_s: float = spec(doc="flush + fsync period (bounds loss on a crash)", unit="s", minimum=0.05, maximum=1.0, default=1.0)
    rotate_size_mb: float = spec(doc="start a new file after this size", unit="MB", minimum=1, default=512.0)
    rotate_minutes: float = spec(doc="start a new file after this long", unit="min", minimum=0.1, default=60.0)
    max_total_mb: float = spec(doc="delete oldest closed recordings beyond this total", unit="MB", minimum=1, default=20000.0)


@dataclass(frozen=True)
class PublisherConfig:
    enabled: bool = spec(doc="publish over Zenoh", default=True)
    listen: list[str] = spec(doc="Zenoh listen endpoints", default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = spec(doc="Zenoh endpoints to connect to (routers)", default_factory=list)
    publish_imu: bool = spec(doc="also publish every IMU sample on navd/<id>/imu", default=False)
    diagnostics_period_s: float = spec(doc="diagnostics period", unit="s", minimum=0.1, default=1.0)


@dataclass(frozen=True)
class LoggingConfig:
    level: str = spec(doc="log level", choices=("debug", "info", "warning", "error"), default="info")


@dataclass(frozen=True)
class Config:
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    can: CanConfig = field(default_factory=CanConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    publisher: PublisherConfig = field(default_factory=PublisherConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    zenoh: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def _section_types() -> dict[str, type]:
    hints = typing.get_type_hints(Config)
    return {f.name: hints[f.name] for f in dataclasses.fields(Config) if f.name != "zenoh"}


def _allowed(meta: dict[str, Any], tp: Any) -> str:
    base, _ = _unwrap_optional(tp)
    if meta.get("choices"):
        return "one of " + ", ".join(meta["choices"])
    parts = []
    name = getattr(base, "__name__", str(base))
    if get_origin(base) is list:
        (item,) = get_args(base)
        name = f"a list of {item.__name__}"
        if meta.get("length"):
            name += f" with {meta['length']} values"
    parts.append(name)
    if meta.get("minimum") is not None:
        parts.append(f">= {meta['minimum']}")
    if meta.get("maximum") is not None:
        parts.append(f"<= {meta['maximum']}")
    return " ".join(parts)


def _build_section(name: str, cls: type, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"[{name}] must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ConfigError(f"[{name}] {key}: unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for key, value in data.items():
        f = fields[key]
        meta = dict(f.metadata)
        try:
            kwargs[key] = _parse_value(f"[{name}] {key}", hints[key], meta, value)
        except ValidationError as e:
            raise ConfigError(f"{e} (allowed: {_allowed(meta, hints[key])})") from None
    return cls(**kwargs)


def from_dict(data: dict[str, Any]) -> Config:
    sections = _section_types()
    for key in data:
        if key not in sections and key != "zenoh":
            raise ConfigError(f"[{key}]: unknown section (known: {', '.join([*sections, 'zenoh'])})")
    kwargs: dict[str, Any] = {}
    for name, cls in sections.items():
        if name in data:
            kwargs[name] = _build_section(name, cls, data[name])
    if "zenoh" in data:
        if not isinstance(data["zenoh"], dict):
            raise ConfigError("[zenoh] must be a table")
        kwargs["zenoh"] = dict(data["zenoh"])
    return Config(**kwargs)


def loads(text: str, source: str = "<config>") -> Config:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML ({e})") from None
    return from_dict(data)


def load(path: str | Path | None) -> Config:
    """Load a TOML file; None gives the defaults."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"cannot read config {p}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"cannot read config {p}: not UTF-8 text") from None
    return loads(text, str(p))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def render_default() -> str:
    """The documented default configuration file."""
    lines = [
        "# navd configuration (TOML). Every key is optional; shown are the defaults.",
        "# Units are in the key names or the comments; SI inside, degrees where named *_deg.",
        "",
    ]
    defaults = Config()
    for name, cls in _section_types().items():
        if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):
            lines.append("# " + " ".join(cls.__doc__.split()))
        lines.append(f"[{name}]")
        section = getattr(defaults, name)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            meta = dict(f.metadata)
            doc = meta.get("doc", "")
            if meta.get("unit"):
                doc += f" [{meta['unit']}]"
            doc += f"; {_allowed(meta, hints[f.name])}"
            lines.append(f"# {doc}")
            lines.append(f"{f.name} = {_toml_value(getattr(section, f.name))}")
        lines.append("")
    lines += [
        "# Passed to Zenoh unchanged as JSON5 (any Zenoh option), merged over navd's defaults",
        "# (peer mode, listening on [publisher] listen, multicast and gossip scouting off).",
        "[zenoh]",
        "",
    ]
    return "\n".join(lines)


def reference_markdown() -> str:
    """Markdown table of every key (for the README's configuration reference)."""
    out = []
    defaults = Config()
    for name, cls in _section_types().items():
        out.append(f"\n#### `[{name}]`\n\n| key | default | allowed | meaning |\n|---|---|---|---|")
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            meta = dict(f.metadata)
            doc = meta.get("doc", "") + (f" [{meta['unit']}]" if meta.get("unit") else "")
            val = _toml_value(getattr(getattr(defaults, name), f.name))
            out.append(f"| `{f.name}` | `{val}` | {_allowed(meta, hints[f.name])} | {doc} |")
    return "\n".join(out) + "\n"
