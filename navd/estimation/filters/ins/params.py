"""Parameters of the INS filter (SI units), built from navd's configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from navd.model.constants import DEG_TO_RAD


@dataclass(frozen=True)
class InsParams:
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
    odo_sigma_mps: float = 0.05
    odo_scale_sigma: float = 0.02  # initial odometer scale-factor uncertainty
    odo_scale_rw_per_sqrts: float = 1e-5
    odo_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU -> wheel reference point (FRD)
    odo_rate_hz: float = 10.0
    antenna_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU -> antenna (FRD)
    gnss_pos_sigma_floor_m: float = 0.3
    gnss_vel_sigma_floor_mps: float = 0.1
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


def params_from_config(cfg: Any) -> InsParams:
    """Map a navd Config ([noise], [gnss], [ins], [zvu], [fusion]) to InsParams (SI).

    White noise: the sensor's Allan terms from [noise] plus the [ins] vibration
    densities, in quadrature.  Bias Gauss-Markov stds: [noise] instabilities with
    the [ins] floors.  Correlation times from [noise].
    """
    n = cfg.noise
    gnss = cfg.gnss
    ins = getattr(cfg, "ins", None)
    vib_a = ins.vibration_accel_mps2_sqrthz if ins is not None else 0.0
    vib_g = ins.vibration_gyro_degps_sqrthz * DEG_TO_RAD if ins is not None else 0.0
    kw: dict[str, Any] = dict(
        accel_vrw_mps_sqrts=math.hypot(n.accel_vrw_mps_sqrth / 60.0, vib_a),
        gyro_arw_rad_sqrts=math.hypot(n.gyro_arw_deg_sqrth * DEG_TO_RAD / 60.0, vib_g),
        accel_bias_sigma_mps2=max(n.accel_bias_instability_mps2, ins.accel_bias_std_min_mps2 if ins is not None else 0.0),
        gyro_bias_sigma_radps=max(n.gyro_bias_instability_degph, ins.gyro_bias_std_min_degph if ins is not None else 0.0)
        * DEG_TO_RAD / 3600.0,
        accel_bias_tau_s=n.accel_bias_tau_s,
        gyro_bias_tau_s=n.gyro_bias_tau_s,
        antenna_lever_arm_m=tuple(float(v) for v in gnss.antenna_lever_arm_m),
    )
    if ins is not None:
        kw.update(
            accel_scale_sigma=ins.accel_scale_ppm * 1e-6,
            gyro_scale_sigma=ins.gyro_scale_ppm * 1e-6,
            accel_scale_tau_s=ins.scale_tau_s,
            gyro_scale_tau_s=ins.scale_tau_s,
            accel_bias_init_sigma_mps2=ins.accel_bias_init_mps2,
            gyro_bias_init_sigma_radps=ins.gyro_bias_init_degph * DEG_TO_RAD / 3600.0,
            gyro_bias_limit_radps=ins.gyro_bias_limit_degps * DEG_TO_RAD,
            accel_bias_limit_mps2=ins.accel_bias_limit_mps2,
            nhc_sigma_mps=ins.nhc_sigma_mps,
            nhc_sigma_vert_mps=ins.nhc_vertical_sigma_mps,
            nhc_rate_hz=ins.nhc_rate_hz,
            nhc_min_speed_mps=ins.nhc_min_speed_mps,
            nhc_max_yaw_rate_radps=ins.nhc_max_yaw_rate_degps * DEG_TO_RAD,
            pseudo_gate_sd=ins.pseudo_gate_sigma,
            odo_scale_sigma=ins.odo_scale_std,
            odo_lever_arm_m=tuple(float(v) for v in ins.odo_lever_arm_m),
            gnss_vel_delay_s=ins.gnss_vel_delay_s,
            estimate_gnss_vel_delay=ins.estimate_gnss_vel_delay,
            gnss_vel_delay_std_s=ins.gnss_vel_delay_std_s,
            use_gnss_velocity=ins.use_gnss_velocity,
            estimate_mounting=ins.estimate_mounting,
            mount_sigma_rad=ins.mounting_std_deg * DEG_TO_RAD,
            mount_coarse_s=ins.mounting_coarse_s,
            align_speed_mps=ins.align_speed_mps,
            use_magnetometer=ins.magnetometer_std_deg > 0.0,
            mag_sigma_rad=max(ins.magnetometer_std_deg, 1e-3) * DEG_TO_RAD,
            mag_rate_hz=ins.magnetometer_rate_hz,
            cov_interval_s=ins.cov_interval_s,
        )
    al = getattr(cfg, "alignment", None)
    if al is not None:
        kw["mag_declination_rad"] = al.mag_declination_deg * DEG_TO_RAD
    fu = getattr(cfg, "fusion", None)
    if fu is not None:
        kw.update(gnss_pos_sigma_floor_m=fu.pos_std_floor_m, gnss_vel_sigma_floor_mps=fu.vel_std_floor_mps,
                  gate_sd=fu.gnss_gate_sigma, admission_s=fu.gnss_admit_s, glitch_reset_s=fu.reset_after_rejected_s,
                  odo_sigma_mps=fu.wheel_std_mps)
    zc = getattr(cfg, "zvu", None)
    if zc is not None:
        kw.update(zupt_sigma_mps=zc.velocity_std_mps, zupt_rate_hz=1.0 / zc.update_period_s,
                  zaru_sigma_radps=zc.rate_std_degps * DEG_TO_RAD)
    return InsParams(**kw)
