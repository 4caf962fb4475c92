"""Parameters of the INS filters ``ins`` and ``ins-ukf`` (SI units).

The config layer builds them (``navd.config.filter_params``); the defaults here are the model's
for what the configuration does not set (and for the simulation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from navd.estimation.base import FilterParams
from navd.model.constants import DEG_TO_RAD


@dataclass(frozen=True)
class InsParams(FilterParams):
    # --- IMU noise (continuous-time densities, SI)
    accel_vrw_mps_sqrts: float = 0.03  # velocity random walk (sensor + vibration), m/s/sqrt(s)
    gyro_arw_rad_sqrts: float = 0.03 * DEG_TO_RAD  # angle random walk (sensor + vibration), rad/sqrt(s)
    accel_bias_sigma_mps2: float = 0.01  # Gauss-Markov steady-state sigma
    gyro_bias_sigma_radps: float = 75.0 * DEG_TO_RAD / 3600.0
    accel_bias_tau_s: float = 300.0
    gyro_bias_tau_s: float = 300.0
    accel_scale_sigma: float = 2000e-6
    gyro_scale_sigma: float = 2000e-6
    accel_scale_tau_s: float = 3600.0
    gyro_scale_tau_s: float = 3600.0
    # initial (turn-on) uncertainty of the biases; the GM sigma is the in-run part
    accel_bias_init_sigma_mps2: float = 0.05
    gyro_bias_init_sigma_radps: float = 0.5 * DEG_TO_RAD
    accel_bias_limit_mps2: float = 1.0
    gyro_bias_limit_radps: float = 0.15
    scale_limit: float = 0.05
    # --- aiding
    nhc_sigma_mps: float = 0.1  # lateral and vertical vehicle velocity pseudo-measurement
    nhc_sigma_vert_mps: float = 0.5  # vertical part (suspension motion at the IMU is larger)
    nhc_rate_hz: float = 10.0
    nhc_min_speed_mps: float = 1.0
    nhc_max_yaw_rate_radps: float = 30.0 * DEG_TO_RAD
    # the body's pitch against its path (suspension and wheelbase over changes of grade, dips, bumps): the
    # vertical NHC row misfits by speed x this angle, correlated over about the time to drive a few
    # wheelbases. As white noise at the NHC rate f its low-frequency density 2 tau (v sigma)^2 needs the
    # variance 2 tau f (v sigma)^2 per update, added to nhc_sigma_vert_mps^2 (0 disables the term)
    nhc_path_pitch_sigma_rad: float = 0.5 * DEG_TO_RAD
    nhc_path_pitch_tau_s: float = 2.0
    odo_sigma_mps: float = 0.05
    odo_scale_sigma: float = 0.02  # initial odometer scale-factor uncertainty
    odo_scale_rw_per_sqrts: float = 1e-5
    odo_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU -> wheel reference point (FRD)
    odo_rate_hz: float = 10.0
    # prior std of the IMU's height above the NHC / wheel reference point, estimated online (error state
    # ekf.IL, added to odo_lever_arm_m[2]): a roof or dashboard IMU sits well above the axis the body
    # rolls and pitches about, so it moves sideways with the roll rate; NHC holds at the road, not at
    # the IMU (0: not estimated)
    nhc_lever_z_std_m: float = 0.5
    # prior std of the forward offset between the IMU and that point (error state ekf.ILX, added to
    # odo_lever_arm_m[0]): NHC holds at the rear (unsteered) axle, and a point a distance d ahead of it
    # moves sideways with yaw rate x d in a turn (0.45 m/s at 0.3 rad/s and 1.5 m). A car's IMU sits
    # anywhere from behind the rear axle to the dashboard (0: not estimated)
    nhc_lever_x_std_m: float = 2.0
    antenna_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU -> antenna (FRD)
    # prior std of the IMU-to-GNSS time offset left after the engine's (error state ekf.IT): the fixes are
    # compared with the INS at their epoch minus it (positions move by v x offset, velocities by a x offset).
    # Until the engine's own estimate is ready (minutes) a misaligned fix misfits in every turn by
    # speed x yaw rate x offset, which the lever and mounting states would otherwise absorb (0: not estimated)
    time_offset_std_s: float = 0.3
    gnss_pos_sigma_floor_m: float = 0.3
    gnss_vel_sigma_floor_mps: float = 0.1
    # share of a fix's reported position variance that wanders slowly (Gauss-Markov, minutes): common to
    # consecutive fixes, so averaging them cannot remove it; added to the published position variance
    gnss_correlated_share: float = 0.0
    gnss_error_tau_s: float = 60.0  # its correlation time
    gnss_pos_default_sigma_m: float = 3.0
    gnss_vel_default_sigma_mps: float = 0.3
    gnss_vel_delay_s: float = 0.0  # lag of the receiver velocity behind its position (initial value), s
    estimate_gnss_vel_delay: bool = True  # estimate the lag as error state 24 (ekf.ID)
    gnss_vel_delay_std_s: float = 0.1  # prior std of the lag
    use_gnss_velocity: bool = True
    gate_sd: float = 5.0  # innovation gate (standard deviations) for GNSS
    pseudo_gate_sd: float = 3.0  # gate for NHC / odometer
    admission_s: float = 3.0  # seconds of continuous good fixes before GNSS is used
    glitch_reset_s: float = 7.0  # reset to GNSS after this long of rejected fixes
    max_h_std_m: float = 30.0  # fixes reporting more are not admitted
    # --- standstill
    zupt_sigma_mps: float = 0.02
    zaru_sigma_radps: float = 0.002
    zupt_rate_hz: float = 5.0
    still_window_s: float = 0.5
    still_accel_std_mps2: float = 0.2
    still_gyro_std_radps: float = 4.0 * DEG_TO_RAD
    still_max_speed_mps: float = 0.5
    still_yaw_rate_radps: float = 0.5 * DEG_TO_RAD  # |mean yaw rate over 0.2 s| above this ends a standstill
    still_accel_change_mps2: float = 0.3  # change of the 0.2 s mean specific force that ends it
    still_wheel_mps: float = 0.05
    # --- mounting
    estimate_mounting: bool = True
    mount_sigma_rad: float = 1.0 * DEG_TO_RAD
    mount_rw_rad_sqrts: float = 1e-5
    mount_coarse_s: float = 10.0  # seconds of straight GNSS-aided driving for the coarse mounting
    # --- alignment
    align_speed_mps: float = 3.0
    align_heading_sigma_rad: float = 5.0 * DEG_TO_RAD
    align_level_sigma_rad: float = 1.0 * DEG_TO_RAD
    level_window_s: float = 1.0
    # --- magnetometer (optional)
    use_magnetometer: bool = False
    mag_declination_rad: float = 0.0
    mag_sigma_rad: float = 5.0 * DEG_TO_RAD
    mag_gate_sd: float = 3.0
    mag_rate_hz: float = 1.0
    # --- numerics
    cov_interval_s: float = 0.02  # covariance propagation period (mechanisation runs every sample)
    noise_scale: float = 1.0
    adaptive_vibration: bool = True  # process noise from the measured step-to-step IMU changes (per axis)
    vibration_tau_s: float = 1.0  # multiplies the IMU white-noise densities (vibration)
    extra: dict[str, Any] = field(default_factory=dict)
