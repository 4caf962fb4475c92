"""Unit conversion of MotionNode values to SI, in one place.

The Motion SDK's Sensor/Configurable channels are accelerometer in g,
magnetometer in uT and gyroscope in deg/s (SDK17 ``Format.hpp``); navd is SI
inside: m/s^2, rad/s, uT.  Raw formats carry 12-bit counts whose scale the
public sources give only for the accelerometer of old units (ORCA); the other
scales here are *inferred nominal* values, marked as such.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

STANDARD_GRAVITY_MPS2 = 9.80665  # 1 g, SDK17 Format.hpp
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi

Vec3 = tuple[float, float, float]


def sensor_to_si(values: tuple[float, ...] | list[float]) -> tuple[Vec3, Vec3, Vec3]:
    """Sensor-format values ``ax ay az mx my mz gx gy gz`` (g, uT, deg/s) -> (accel m/s^2, gyro rad/s, mag uT)."""
    g = STANDARD_GRAVITY_MPS2
    d = DEG_TO_RAD
    return (
        (values[0] * g, values[1] * g, values[2] * g),
        (values[6] * d, values[7] * d, values[8] * d),
        (values[3], values[4], values[5]),
    )


def si_to_sensor(accel_mps2: Vec3 | list[float], gyro_radps: Vec3 | list[float], mag_ut: Vec3 | list[float]) -> tuple[float, ...]:
    """Inverse of :func:`sensor_to_si`: SI vectors -> the nine Sensor-format values (g, uT, deg/s)."""
    g = STANDARD_GRAVITY_MPS2
    r = RAD_TO_DEG
    return (
        accel_mps2[0] / g, accel_mps2[1] / g, accel_mps2[2] / g,
        mag_ut[0], mag_ut[1], mag_ut[2],
        gyro_radps[0] * r, gyro_radps[1] * r, gyro_radps[2] * r,
    )


@dataclass(frozen=True, slots=True)
class RawScale:
    """Linear count -> unit scale per sensor: value = (count - zero_count) * per_count.

    Only the accelerometer numbers have a source (ORCA / ORCAWEB: +/-2 g over
    12 bits, 4.0/4095 g per count, zero at -2 g).  Gyro and magnetometer are
    inferred nominal scales (full 12-bit span = the SDK's documented domains,
    +/-500 deg/s and +/-120 uT): replace them after calibrating a real unit.
    """

    accel_g_per_count: float = 4.0 / 4095.0
    accel_zero_count: float = 2047.5
    gyro_dps_per_count: float = 1000.0 / 4095.0  # inferred
    gyro_zero_count: float = 2047.5  # inferred
    mag_ut_per_count: float = 240.0 / 4095.0  # inferred
    mag_zero_count: float = 2047.5  # inferred


NOMINAL_RAW_SCALE = RawScale()


def raw_to_sensor(counts: tuple[int, ...] | list[int], scale: RawScale = NOMINAL_RAW_SCALE) -> tuple[float, ...]:
    """Raw counts ``ax..gz`` -> Sensor-format values (g, uT, deg/s) with a nominal scale."""
    s = scale
    return (
        *((c - s.accel_zero_count) * s.accel_g_per_count for c in counts[0:3]),
        *((c - s.mag_zero_count) * s.mag_ut_per_count for c in counts[3:6]),
        *((c - s.gyro_zero_count) * s.gyro_dps_per_count for c in counts[6:9]),
    )


def sensor_to_raw(values: tuple[float, ...] | list[float], scale: RawScale = NOMINAL_RAW_SCALE) -> tuple[int, ...]:
    """Sensor-format values -> 12-bit counts (rounded, clipped to [0, 4095]); the emulator uses it."""
    s = scale

    def q(v: float, per: float, zero: float) -> int:
        return max(0, min(4095, int(round(v / per + zero))))

    return (
        *(q(v, s.accel_g_per_count, s.accel_zero_count) for v in values[0:3]),
        *(q(v, s.mag_ut_per_count, s.mag_zero_count) for v in values[3:6]),
        *(q(v, s.gyro_dps_per_count, s.gyro_zero_count) for v in values[6:9]),
    )


def legacy_temperature_c(raw: int) -> float:
    """Legacy 16-byte packet temperature: T = raw * 330 / 4095 - 50 degC (ORCA)."""
    return raw * 330.0 / 4095.0 - 50.0
