"""NMEA 0183 GNSS receiver driver over a pyserial URL (``/dev/ttyACM0``, ``socket://``, ``rfc2217://``...).

The device specifics only (open, optional receiver configuration); the
reconnect loop, flush markers and raw recording (``topics.RAW_NMEA``) are
:class:`drivers.base.DeviceDriver`'s, the decoding is
:class:`drivers.nmea_decoder.NmeaDecoder`'s.  Silence is measured on bytes:
a receiver without a fix still talks.
"""

from __future__ import annotations

from datetime import date
from typing import Any

from drivers.base import Backoff, Clock, host_time_s
from drivers.nmea_decoder import NmeaDecoder, NmeaOptions
from drivers.nmea_sentences import time_of_day, with_checksum
from drivers.serial_port import SerialDriver
from navd.config import Config, ConfigError, GnssConfig
from navd.model import topics

__all__ = ["NmeaDecoder", "NmeaDriver", "NmeaOptions", "decoder_from_config", "driver_from_config",
           "options_from_config", "time_of_day", "with_checksum"]


class NmeaDriver(SerialDriver):
    """Reads an NMEA receiver; ``init_commands`` (e.g. ``"$PMTK220,200"``) are sent after each open."""

    name = "gnss"
    raw_topic = topics.RAW_NMEA

    def __init__(
        self,
        url: str,
        baud: int = 9600,
        options: NmeaOptions | None = None,
        *,
        silent_timeout_s: float = 3.0,
        backoff: Backoff | None = None,
        init_commands: list[str] | None = None,
        clock: Clock = host_time_s,
    ) -> None:
        self.decoder: NmeaDecoder = NmeaDecoder(options)
        super().__init__(self.decoder, url, baud, silent_timeout_s=silent_timeout_s,
                         backoff=backoff or Backoff(0.2, 5.0), clock=clock)
        self.init_commands = list(init_commands or [])  # optional receiver configuration

    def configure(self, ser: Any) -> None:
        for cmd in self.init_commands:
            ser.write(with_checksum(cmd).encode("ascii") + b"\r\n")


def options_from_config(gnss: GnssConfig) -> NmeaOptions:
    """NmeaOptions from a ``[gnss]`` config section."""
    kw: dict[str, Any] = {
        "require_checksum": gnss.require_checksum,
        "uere_m": gnss.uere_m,
        "latency_s": gnss.latency_s,
    }
    if gnss.max_line_bytes:
        kw["max_line_bytes"] = int(gnss.max_line_bytes)
    if gnss.earliest_date:
        try:
            kw["earliest_date"] = date.fromisoformat(gnss.earliest_date)
        except ValueError:
            raise ConfigError(f"[gnss] earliest_date: {gnss.earliest_date!r} is not an ISO date (YYYY-MM-DD)") from None
    return NmeaOptions(**kw)


def driver_from_config(config: Config) -> NmeaDriver:
    """The driver for navd's ``[gnss]`` section."""
    gnss = config.gnss
    return NmeaDriver(gnss.url, gnss.baud, options_from_config(gnss), init_commands=list(gnss.init_commands))


def decoder_from_config(config: Config) -> NmeaDecoder:
    """The decoder the live driver uses, for replaying ``/raw/nmea``."""
    return NmeaDecoder(options_from_config(config.gnss))
