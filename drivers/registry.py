"""The device drivers and stream decoders by name: the one place that maps configuration to devices.

The daemon builds its drivers here and ``navd replay`` its decoders, so a replay
decodes the recorded raw bytes with exactly the decoder the live driver used.
"""

from __future__ import annotations

import logging
from typing import Any

from drivers.base import Driver
from navd.config import Config
from navd.model import topics

log = logging.getLogger(__name__)


def build_drivers(config: Config) -> list[Driver]:
    """The configured device drivers (imports only what is configured)."""
    out: list[Driver] = []
    if config.imu.driver == "motionnode":
        from drivers import motionnode

        out.append(motionnode.from_config(config))
    if config.gnss.driver == "nmea":
        from drivers import nmea

        out.append(nmea.NmeaDriver(config.gnss.url, config.gnss.baud, options=nmea.options_from_config(config.gnss)))
    if config.can.enabled:
        from drivers import can_odometry

        out.append(can_odometry.driver_from_config(config))
    return out


def make_decoder(raw_topic: str, config: Config) -> Any | None:
    """The stream decoder a live driver uses for ``raw_topic`` (None if not available)."""
    try:
        if raw_topic == topics.RAW_NMEA:
            from drivers import nmea

            return nmea.NmeaDecoder(nmea.options_from_config(config.gnss))
        if raw_topic == topics.RAW_IMU:
            from drivers import motionnode

            return motionnode.decoder_from_config(config)
        if raw_topic == topics.RAW_CAN:
            from drivers import can_odometry

            return can_odometry.decoder_from_config(config)
    except Exception as e:  # ImportError, a DBC that does not load, ...: replay the recorded samples
        log.warning("no decoder for %s: %s", raw_topic, e)
    return None
