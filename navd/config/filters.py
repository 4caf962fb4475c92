"""Each filter's frozen parameter object, built from the Config (the only place config meets the filters).

:func:`filter_params` looks up, in the filter registry, the parameter type filter
``name`` declares and builds it from the config sections it needs (units
converted to SI here).  The filters import nothing from :mod:`navd.config`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from navd.config.core import Config, ConfigError
from navd.estimation.filters.registry import filter_params_type
from navd.model.constants import DEG_TO_RAD

if TYPE_CHECKING:
    from navd.estimation.base import FilterParams
    from navd.estimation.filters.baseline import BaselineParams
    from navd.estimation.filters.ins.params import InsParams
    from navd.estimation.filters.pf import PfParams
    from navd.estimation.filters.planar import PlanarParams
    from navd.estimation.filters.planar_ukf import UkfParams

__all__ = [
    "UnknownFilterError", "baseline_params", "filter_params", "ins_params", "pf_params", "planar_params", "ukf_params",
]


class UnknownFilterError(ConfigError, KeyError):
    """A filter name the registry does not know (a ConfigError; a KeyError like the registry's own)."""

    __str__ = BaseException.__str__  # the message as given (KeyError would quote it)


def planar_params(config: Config) -> PlanarParams:
    """lkf, kpka, ikf, ekf, aekf: ``[lkf]``, the course rule of ``[alignment]``, ``[fusion] gravity_compensation``."""
    from navd.estimation.filters.planar import PlanarParams

    lk, al = config.lkf, config.alignment
    return PlanarParams(
        fuse_distance=lk.fuse_distance, scale_factor_std=lk.scale_factor_std,
        scale_factor_tau_s=lk.scale_factor_tau_s, kpka_a=lk.kpka_a, kpka_b_per_s2=lk.kpka_b_per_s2,
        kpka_detect_mps2=lk.kpka_detect_mps2, ikf_gamma_mps2=lk.ikf_gamma_mps2, ikf_epochs=lk.ikf_epochs,
        aekf_window=lk.aekf_window, aekf_r_scale_max=lk.aekf_r_scale_max, aekf_q_scale_max=lk.aekf_q_scale_max,
        heading_min_speed_mps=al.heading_min_speed_mps,
        heading_course_std_rad=math.radians(al.heading_course_std_deg),
        gravity_compensation=bool(config.fusion.gravity_compensation),
    )


def ukf_params(config: Config) -> UkfParams:
    """ukf: ``[ukf]`` and ``[fusion] gravity_compensation``."""
    from navd.estimation.filters.planar_ukf import UkfParams

    u = config.ukf
    return UkfParams(
        beta_accel_x=u.beta_accel_x, beta_accel_y=u.beta_accel_y, beta_gyro=u.beta_gyro, alpha=u.alpha,
        beta=u.beta, kappa=u.kappa, measurement_model=u.measurement_model, rotating_frame=u.rotating_frame,
        lateral_velocity_std_mps=u.lateral_velocity_std_mps,
        gravity_compensation=bool(config.fusion.gravity_compensation),
    )


def pf_params(config: Config) -> PfParams:
    """pf: ``[pf]`` and the UKF's model parameters."""
    from navd.estimation.filters.pf import PfParams

    p = config.pf
    return PfParams(particles=p.particles, ess_threshold=p.ess_threshold, roughening=p.roughening,
                    model=ukf_params(config))


def baseline_params(config: Config) -> BaselineParams:
    """baseline: nothing configurable."""
    from navd.estimation.filters.baseline import BaselineParams

    return BaselineParams()


def ins_params(config: Config) -> InsParams:
    """ins, ins-ukf: ``[noise]``, ``[gnss]``, ``[ins]``, ``[alignment]``, ``[fusion]``, ``[zvu]`` in SI.

    White noise: the sensor's Allan terms from [noise] plus the [ins] vibration
    densities, in quadrature.  Bias Gauss-Markov stds: [noise] instabilities with
    the [ins] floors.  Correlation times from [noise].
    """
    from navd.estimation.filters.ins.params import InsParams

    n, ins, al, fu, zc = config.noise, config.ins, config.alignment, config.fusion, config.zvu
    vib_a = ins.vibration_accel_mps2_sqrthz
    vib_g = ins.vibration_gyro_degps_sqrthz * DEG_TO_RAD
    return InsParams(
        accel_vrw_mps_sqrts=math.hypot(n.accel_vrw_mps_sqrth / 60.0, vib_a),
        gyro_arw_rad_sqrts=math.hypot(n.gyro_arw_deg_sqrth * DEG_TO_RAD / 60.0, vib_g),
        accel_bias_sigma_mps2=max(n.accel_bias_instability_mps2, ins.accel_bias_std_min_mps2),
        gyro_bias_sigma_radps=max(n.gyro_bias_instability_degph, ins.gyro_bias_std_min_degph) * DEG_TO_RAD / 3600.0,
        accel_bias_tau_s=n.accel_bias_tau_s,
        gyro_bias_tau_s=n.gyro_bias_tau_s,
        antenna_lever_arm_m=_vec3(config.gnss.antenna_lever_arm_m),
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
        odo_lever_arm_m=_vec3(ins.odo_lever_arm_m),
        nhc_lever_x_std_m=ins.nhc_lever_forward_std_m,
        nhc_lever_z_std_m=ins.nhc_lever_down_std_m,
        time_offset_std_s=ins.time_offset_std_s,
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
        mag_declination_rad=al.mag_declination_deg * DEG_TO_RAD,
        gnss_pos_sigma_floor_m=fu.pos_std_floor_m,
        gnss_vel_sigma_floor_mps=fu.vel_std_floor_mps,
        gnss_correlated_share=fu.gnss_correlated_share,
        gnss_error_tau_s=fu.gnss_error_tau_s,
        gate_sd=fu.gnss_gate_sigma,
        admission_s=fu.gnss_admit_s,
        glitch_reset_s=fu.reset_after_rejected_s,
        odo_sigma_mps=fu.wheel_std_mps,
        zupt_sigma_mps=zc.velocity_std_mps,
        zupt_rate_hz=1.0 / zc.update_period_s,
        zaru_sigma_radps=zc.rate_std_degps * DEG_TO_RAD,
        adaptive_vibration=adaptive_vibration_usable(config),
    )


def adaptive_vibration_usable(config: Config) -> bool:
    """Whether the INS may take its white noise from the step-to-step IMU changes (InsParams.adaptive_vibration).

    Those changes measure vibration only when the filter's steps are short against the vehicle's
    own motion: the step rate (the IMU rate, or the engine's prediction rate if lower) must reach
    twice the lower edge of the vibration band (``[events] vibration_band_hz``, 8 Hz: Nyquist above
    it).  Below (a 10 Hz tactical IMU), the change between two steps is the turning, braking and
    pitching of the car itself, which the mechanisation integrates; taken as noise it inflates the
    attitude and velocity covariance many times over the sensor's (Kingston: up to 1 deg/s/sqrt(Hz)
    on the pitch axis, 2 deg tilt std after 40 s without GNSS).
    """
    step_rate_hz = min(config.imu.rate_hz, config.engine.rate_hz)
    return step_rate_hz >= 2.0 * config.events.vibration_band_hz[0]


def _vec3(v: list[float]) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _builders() -> dict[type, Callable[[Config], Any]]:
    """Builder per parameter *type* (the filter names live only in the registry)."""
    from navd.estimation.filters.baseline import BaselineParams
    from navd.estimation.filters.ins.params import InsParams
    from navd.estimation.filters.pf import PfParams
    from navd.estimation.filters.planar import PlanarParams
    from navd.estimation.filters.planar_ukf import UkfParams

    return {PlanarParams: planar_params, UkfParams: ukf_params, PfParams: pf_params,
            BaselineParams: baseline_params, InsParams: ins_params}


def filter_params(config: Config, name: str) -> FilterParams:
    """The frozen parameter object of filter ``name`` (what ``FilterSetup.params`` carries).

    ConfigError naming the known filters when ``name`` is not registered, or when
    its parameter type is not one the configuration can build (a plug-in).
    """
    try:
        ptype = filter_params_type(name)
    except KeyError as e:  # unknown, or its module does not import: the message names the known ones
        raise UnknownFilterError(str(e.args[0])) from None
    build = _builders().get(ptype)
    if build is None:
        raise ConfigError(f"filter {name!r} takes {ptype.__name__}, which the configuration cannot build")
    params: FilterParams = build(config)
    return params
