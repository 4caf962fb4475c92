"""Allan-variance noise terms -> SI filter noise: the ONE place where units are converted.

Inputs are what ``navd allan`` (IEEE Std 647/952) reports:

* velocity random walk N_a  [m/s/sqrt(h)]   -> white accel noise density
  sigma_a [m/s^2/sqrt(Hz)] = N_a / 60            (sqrt(3600 s) = 60)
* angle random walk  N_g    [deg/sqrt(h)]   -> white gyro noise density
  sigma_g [rad/s/sqrt(Hz)] = N_g * pi/180 / 60
* bias instability B_a [m/s^2], B_g [deg/h] -> first-order Gauss-Markov bias
  with std B (B_g in rad/s = B_g * pi/180 / 3600) and correlation time tau [s].

Besides the sensor, the level-road (planar) models need "vehicle" noise for
what they do not model: road grade appears as a slowly varying accelerometer
pseudo-bias (1 % grade = 0.098 m/s^2) and vibration / roll-pitch coupling as
extra white noise.  These are configured in SI already
(``[noise] vehicle_*``), and added here.

Discrete use over a step dt: the MEAN of white noise of density sigma over dt
has variance sigma^2 / dt; its integral (a velocity increment) has variance
sigma^2 dt.  A GM bias decays by beta = exp(-dt / tau) and gets variance
B^2 (1 - beta^2) per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class AllanTerms(Protocol):
    """What :meth:`ImuNoise.from_config` reads (the ``[noise]`` config section has these fields)."""

    accel_vrw_mps_sqrth: float
    gyro_arw_deg_sqrth: float
    accel_bias_instability_mps2: float
    gyro_bias_instability_degph: float
    accel_bias_tau_s: float
    gyro_bias_tau_s: float
    vehicle_accel_density_mps2_sqrthz: float
    vehicle_accel_bias_std_mps2: float
    vehicle_accel_bias_tau_s: float
    vehicle_gyro_density_degps_sqrthz: float


@dataclass(frozen=True, slots=True)
class ImuNoise:
    """IMU noise in SI (densities per sqrt(Hz); bias std and correlation time)."""

    accel_density: float  # m/s^2/sqrt(Hz), sensor only
    gyro_density: float  # rad/s/sqrt(Hz), sensor only
    accel_bias_std: float  # m/s^2
    gyro_bias_std: float  # rad/s
    accel_bias_tau_s: float
    gyro_bias_tau_s: float
    vehicle_accel_density: float = 0.0  # m/s^2/sqrt(Hz)
    vehicle_accel_bias_std: float = 0.0  # m/s^2
    vehicle_accel_bias_tau_s: float = 60.0
    vehicle_gyro_density: float = 0.0  # rad/s/sqrt(Hz)

    @classmethod
    def from_allan(
        cls,
        accel_vrw_mps_sqrth: float,
        gyro_arw_deg_sqrth: float,
        accel_bias_instability_mps2: float,
        gyro_bias_instability_degph: float,
        accel_bias_tau_s: float,
        gyro_bias_tau_s: float,
        vehicle_accel_density_mps2_sqrthz: float = 0.0,
        vehicle_accel_bias_std_mps2: float = 0.0,
        vehicle_accel_bias_tau_s: float = 60.0,
        vehicle_gyro_density_degps_sqrthz: float = 0.0,
    ) -> ImuNoise:
        return cls(
            accel_density=accel_vrw_mps_sqrth / 60.0,
            gyro_density=math.radians(gyro_arw_deg_sqrth) / 60.0,
            accel_bias_std=accel_bias_instability_mps2,
            gyro_bias_std=math.radians(gyro_bias_instability_degph) / 3600.0,
            accel_bias_tau_s=accel_bias_tau_s,
            gyro_bias_tau_s=gyro_bias_tau_s,
            vehicle_accel_density=vehicle_accel_density_mps2_sqrthz,
            vehicle_accel_bias_std=vehicle_accel_bias_std_mps2,
            vehicle_accel_bias_tau_s=vehicle_accel_bias_tau_s,
            vehicle_gyro_density=math.radians(vehicle_gyro_density_degps_sqrthz),
        )

    @classmethod
    def from_config(cls, noise: AllanTerms) -> ImuNoise:
        """From a ``[noise]`` config section (navd.config.NoiseConfig)."""
        return cls.from_allan(
            noise.accel_vrw_mps_sqrth,
            noise.gyro_arw_deg_sqrth,
            noise.accel_bias_instability_mps2,
            noise.gyro_bias_instability_degph,
            noise.accel_bias_tau_s,
            noise.gyro_bias_tau_s,
            noise.vehicle_accel_density_mps2_sqrthz,
            noise.vehicle_accel_bias_std_mps2,
            noise.vehicle_accel_bias_tau_s,
            noise.vehicle_gyro_density_degps_sqrthz,
        )

    # --- the combined terms the planar / UKF models use ----------------------
    def accel_var_mean(self, dt: float) -> float:
        """Variance of the step-mean forward acceleration (sensor + vehicle), (m/s^2)^2."""
        return (self.accel_density**2 + self.vehicle_accel_density**2) / dt

    def gyro_var_mean(self, dt: float) -> float:
        """Variance of the step-mean heading rate (sensor + vehicle), (rad/s)^2."""
        return (self.gyro_density**2 + self.vehicle_gyro_density**2) / dt

    def accel_bias_var(self) -> float:
        """Stationary variance of the combined accel (pseudo-)bias, (m/s^2)^2."""
        return self.accel_bias_std**2 + self.vehicle_accel_bias_std**2

    def accel_bias_q(self, dt: float) -> float:
        """Per-step variance added to the accel (pseudo-)bias (two GM processes summed)."""
        q = self.accel_bias_std**2 * (1.0 - math.exp(-2.0 * dt / self.accel_bias_tau_s))
        q += self.vehicle_accel_bias_std**2 * (1.0 - math.exp(-2.0 * dt / self.vehicle_accel_bias_tau_s))
        return q

    def gyro_bias_q(self, dt: float) -> float:
        """Per-step variance added to the gyro bias (GM), (rad/s)^2."""
        return self.gyro_bias_std**2 * (1.0 - math.exp(-2.0 * dt / self.gyro_bias_tau_s))
