"""Standstill detection for zero-velocity (ZVU) and zero-heading-rate (ZIHR) updates.

Stationary when the IMU variance window is quiet (every accel and gyro axis std
below its threshold) AND a fresh GNSS speed (if any) is below its threshold; a
fresh wheel speed decides alone (a car's wheel speed of 0 is the best standstill
signal there is).  "Fresh" = younger than ``fresh_s``.
"""

from __future__ import annotations

import math

from navd.estimation.alignment import WindowStats


class StandstillDetector:
    def __init__(self, rate_hz: float, window_s: float, accel_std_max: float, gyro_std_max_radps: float,
                 gnss_speed_max: float, wheel_speed_max: float, fresh_s: float = 1.5) -> None:
        n = max(2, int(round(window_s * rate_hz)))
        self.fw = WindowStats(n)  # f_x, f_y, f_z, w_x, w_y, w_z
        self.accel_std_max = accel_std_max
        self.gyro_std_max = gyro_std_max_radps
        self.gnss_speed_max = gnss_speed_max
        self.wheel_speed_max = wheel_speed_max
        self.fresh_s = fresh_s
        self.gnss: tuple[float, float] | None = None  # (t, speed)
        self.wheel: tuple[float, float] | None = None
        self.imu_quiet = False
        self.accel_std = math.nan
        self.gyro_std = math.nan

    def push_imu(self, f: tuple[float, ...], w: tuple[float, ...]) -> None:
        self.fw.push(f + w)
        if self.fw.full:
            # max of the stds = sqrt of the max variance (sqrt is monotonic); unrolled: per step
            fw = self.fw
            m = len(fw.buf)
            s0, s1, s2, s3, s4, s5 = fw.s
            q0, q1, q2, q3, q4, q5 = fw.s2
            self.accel_std = math.sqrt(max(q0 / m - (s0 / m) ** 2, q1 / m - (s1 / m) ** 2, q2 / m - (s2 / m) ** 2,
                                           0.0))
            self.gyro_std = math.sqrt(max(q3 / m - (s3 / m) ** 2, q4 / m - (s4 / m) ** 2, q5 / m - (s5 / m) ** 2,
                                          0.0))
            # hysteresis: once quiet, stay quiet until 1.5 x the thresholds (no flicker at the edge)
            k = 1.5 if self.imu_quiet else 1.0
            self.imu_quiet = self.accel_std < k * self.accel_std_max and self.gyro_std < k * self.gyro_std_max
        else:
            self.imu_quiet = False

    def push_gnss_speed(self, t: float, speed: float) -> None:
        self.gnss = (t, speed)

    def push_wheel_speed(self, t: float, speed: float) -> None:
        self.wheel = (t, speed)

    def stationary(self, t: float) -> bool:
        if self.wheel is not None and t - self.wheel[0] <= self.fresh_s:
            return abs(self.wheel[1]) < self.wheel_speed_max
        if not self.imu_quiet:
            return False
        return not (self.gnss is not None and t - self.gnss[0] <= self.fresh_s and self.gnss[1] > self.gnss_speed_max)
