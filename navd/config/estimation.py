"""Estimation sections of the configuration: engine, noise, alignment, ZVU, fusion, the filters, pre-filter."""

from __future__ import annotations

from dataclasses import dataclass

from navd.estimation.filters.registry import filter_names
from navd.model.schema import spec


@dataclass(frozen=True)
class EngineConfig:
    filter: str = spec(doc="estimation filter (names from the filter registry; baseline = GNSS-only dead reckoning "
                       "from the last fix)", choices=filter_names(), default="ins")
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
    vehicle_accel_density_mps2_sqrthz: float = spec(doc="unmodelled vehicle dynamics on the level-road models (road slope changes, vibration): extra white accel noise density", unit="m/s^2/sqrt(Hz)", minimum=0, default=0.05)
    vehicle_accel_bias_std_mps2: float = spec(doc="slowly varying pseudo-bias of the level-road models (road grade: 1 % = 0.1 m/s^2), Gauss-Markov std", unit="m/s^2", minimum=0, default=0.1)
    vehicle_accel_bias_tau_s: float = spec(doc="correlation time of that pseudo-bias", unit="s", minimum=1, default=60.0)
    vehicle_gyro_density_degps_sqrthz: float = spec(doc="unmodelled heading-rate noise (roll/pitch coupling in turns, vibration)", unit="deg/s/sqrt(Hz)", minimum=0, default=0.02)


@dataclass(frozen=True)
class AlignmentConfig:
    """Warm-up, static coarse alignment and heading initialisation (seed-brief sections 1 and 5)."""

    warmup_s: float = spec(doc="time after the first IMU sample reported as warming (MotionNode needs 10-20 min for a settled bias; 0 = none)", unit="s", minimum=0, default=0.0)
    warmup_detect: bool = spec(doc="detect the end of the IMU warm-up from frame statistics of the static signal (seed-brief section 1); until then the mode is warming and navigation does not start", default=False)
    warmup_frame_s: float = spec(doc="frame length of the warm-up statistics (thesis: 1000-sample frames)", unit="s", minimum=1, default=20.0)
    warmup_drift_max_mps2: float = spec(doc="warm-up is over when consecutive static frame means of every accel axis differ by less than this", unit="m/s^2", minimum=0, default=0.002)
    static_window_s: float = spec(doc="length of the static window used for coarse roll/pitch and biases", unit="s", minimum=0.1, maximum=60, default=1.0)
    static_accel_std_max_mps2: float = spec(doc="a window is static when every accel axis std is below this", unit="m/s^2", minimum=0, default=0.1)
    static_gyro_std_max_degps: float = spec(doc="... and every gyro axis std is below this", unit="deg/s", minimum=0, default=1.0)
    heading_source: str = spec(doc="initial heading: gnss = GNSS course once driving forward, magnetometer = at standstill, auto = magnetometer if present else gnss", choices=("auto", "gnss", "magnetometer"), default="gnss")
    heading_min_speed_mps: float = spec(doc="GNSS course is used for heading above this speed", unit="m/s", minimum=0.5, default=4.0)
    heading_course_std_deg: float = spec(doc="floor of the heading std taken from GNSS course", unit="deg", minimum=0.01, default=2.0)
    mag_declination_deg: float = spec(doc="magnetic declination added to the magnetometer heading", unit="deg", default=0.0)
    attitude_gain_rule_mps: float = spec(doc="attitude KF gain set to zero when speed changes more than this within one second (thesis 0.15 m/s)", unit="m/s", minimum=0, default=0.15)
    attitude_q_reduction: float = spec(doc="process noise reduction (Phi = I) of the attitude KF at standstill (thesis 1000-10000)", minimum=1, default=1000.0)
    gnss_aided_attitude: bool = spec(doc="also level the attitude KF while driving: mean specific force over each GNSS interval minus the acceleration from GNSS speed differences (beyond the thesis; keeps pitch on hills)", default=True)
    gnss_aided_attitude_std_mps2: float = spec(doc="std of that gravity measurement (forward axis; lateral and vertical use 1.5x)", unit="m/s^2", minimum=0.01, default=0.2)
    attitude_r_mps2: float = spec(doc="accelerometer measurement std of the attitude KF (gravity direction)", unit="m/s^2", minimum=1e-4, default=0.1)


@dataclass(frozen=True)
class ZvuConfig:
    """Standstill detection and zero-velocity / zero-heading-rate updates."""

    enabled: bool = spec(doc="apply ZVU and ZIHR while stopped", default=True)
    window_s: float = spec(doc="IMU variance window", unit="s", minimum=0.1, maximum=10, default=0.5)
    accel_std_max_mps2: float = spec(doc="standstill: accel std (each axis) below this", unit="m/s^2", minimum=0, default=0.1)
    gyro_std_max_degps: float = spec(doc="standstill: gyro std (each axis) below this", unit="deg/s", minimum=0, default=1.0)
    gnss_speed_max_mps: float = spec(doc="standstill: GNSS speed (when fresh) below this", unit="m/s", minimum=0, default=0.5)
    wheel_speed_max_mps: float = spec(doc="standstill: wheel speed (when fresh) below this; a wheel speed decides alone", unit="m/s", minimum=0, default=0.05)
    velocity_std_mps: float = spec(doc="std of the zero-velocity pseudo-measurement", unit="m/s", minimum=1e-4, default=0.02)
    rate_std_degps: float = spec(doc="std of the zero-heading-rate pseudo-measurement", unit="deg/s", minimum=1e-4, default=0.05)
    update_period_s: float = spec(doc="period of the ZVU/ZIHR updates while stopped", unit="s", minimum=0.02, default=0.2)


@dataclass(frozen=True)
class FusionConfig:
    """Measurement handling: GNSS admission, noise floors/caps, gates, resets, wheel speed."""

    gnss_admit_s: float = spec(doc="GNSS is used only after good fixes for this long", unit="s", minimum=0, default=3.0)
    gnss_min_sats: int = spec(doc="a good fix has at least this many satellites (when reported)", minimum=0, default=4)
    gnss_max_hdop: float = spec(doc="a good fix has HDOP below this (when reported)", minimum=0.5, default=10.0)
    gnss_gate_sigma: float = spec(doc="innovation gate for GNSS position and velocity", unit="sigma", minimum=1, default=5.0)
    pos_std_floor_m: float = spec(doc="floor of the GNSS horizontal position std", unit="m", minimum=0.01, default=0.5)
    pos_std_cap_m: float = spec(doc="cap of the GNSS horizontal position std", unit="m", minimum=0.1, default=50.0)
    vel_std_floor_mps: float = spec(doc="floor of the GNSS velocity std", unit="m/s", minimum=0.005, default=0.1)
    vel_std_cap_mps: float = spec(doc="cap of the GNSS velocity std", unit="m/s", minimum=0.01, default=5.0)
    vel_std_default_mps: float = spec(doc="GNSS velocity std when the receiver gives none", unit="m/s", minimum=0.01, default=0.3)
    uere_m: float = spec(doc="position std = HDOP * UERE when the fix has no h_std_m", unit="m", minimum=0.1, default=2.5)
    no_accuracy_pos_std_m: list[float] = spec(
        doc="horizontal position std (per axis) of a fix that reports neither a std nor HDOP (e.g. RMC/GLL-only "
        "receivers, a CSV without accuracy columns), by fix quality: autonomous (GGA 1, 3, 6-8), DGPS/SBAS (2, 9), "
        "RTK float (5), RTK fixed (4); vertical = 2x; the floor/cap above still apply",
        unit="m", minimum=0.01, length=4, default_factory=lambda: [3.0, 1.0, 0.5, 0.05])
    no_accuracy_vel_std_mps: list[float] = spec(
        doc="velocity std of such a fix, same order (autonomous, DGPS, RTK float, RTK fixed)",
        unit="m/s", minimum=0.005, length=4, default_factory=lambda: [0.3, 0.2, 0.1, 0.05])
    zero_sats_std_scale: float = spec(
        doc="a fix reporting 0 satellites used but a valid position is used (counted as zero_sats) with its "
        "position and velocity std multiplied by this", minimum=1, default=3.0)
    gnss_correlated_share: float = spec(
        doc="share of a fix's reported position variance that is slowly wandering (ionosphere, troposphere, "
        "orbit and clock, multipath: correlated over minutes) rather than white receiver noise. Consecutive "
        "fixes share it, so averaging them cannot remove it although the filter's covariance, which takes "
        "them as independent, says so: the published position std adds this share of the recent fix "
        "variance (a Schmidt-Kalman consider term; the estimate is unchanged) and keeps it through an outage. "
        "Default from standalone-GNSS error budgets, where receiver noise is a few % of the UERE variance "
        "(Kaplan & Hegarty, Understanding GPS, UERE tables; Groves 2013, ch. 9); 0 = fixes white",
        minimum=0, maximum=1, default=0.9)
    gnss_error_tau_s: float = spec(
        doc="correlation time of that error (first-order Gauss-Markov; the recent fix variance is averaged "
        "over it). Minutes for code-based receivers (ionosphere/orbit/clock residuals change over 10-60 min, "
        "multipath over seconds to minutes; Farrell, Aided Navigation, GPS error models)",
        unit="s", minimum=1, default=60.0)
    reset_after_rejected_fixes: int = spec(doc="reset to GNSS after this many consecutive fixes with a rejected GNSS velocity/speed (rejection lock-out)", minimum=1, default=3)
    reset_after_rejected_s: float = spec(doc="reset to GNSS after its measurements were rejected this long", unit="s", minimum=0.5, default=7.0)
    glitch_radius_m: float = spec(doc="reset to GNSS at once when a fix is further than this from the state (0 = off)", unit="m", minimum=0, default=25.0)
    gnss_timeout_s: float = spec(doc="no accepted GNSS for this long: mode outage and gnss.lost", unit="s", minimum=0.2, default=2.5)
    degraded_after_s: float = spec(doc="mode degraded after this long in outage (dead reckoning no longer trusted)", unit="s", minimum=1, default=90.0)
    use_wheel_speed: bool = spec(doc="fuse wheel speed as forward-speed measurement", default=True)
    wheel_std_mps: float = spec(doc="wheel speed measurement std", unit="m/s", minimum=0.001, default=0.1)
    wheel_gate_sigma: float = spec(doc="innovation gate for wheel speed", unit="sigma", minimum=1, default=5.0)
    wheel_period_s: float = spec(doc="wheel speed is fused at most this often", unit="s", minimum=0.0, default=0.1)
    gravity_compensation: bool = spec(doc="level-road filters (lkf..ukf, pf) remove gravity from the forward/lateral specific force with the attitude KF's roll/pitch (false: the thesis' level-road model, the static tilt is absorbed in the bias)", default=True)


@dataclass(frozen=True)
class LkfConfig:
    """The 1-D/planar family (lkf, kpka, ikf, ekf, aekf): longitudinal core + heading and position shells."""

    fuse_distance: bool = spec(doc="lkf/kpka/ikf also fuse the distance summed from GNSS positions", default=True)
    scale_factor_std: float = spec(doc="ekf/aekf: prior std of the accelerometer scale factor", minimum=0, default=0.01)
    scale_factor_tau_s: float = spec(doc="ekf/aekf: correlation time of the scale factor", unit="s", minimum=1, default=3600.0)
    kpka_a: float = spec(doc="KPKA gain correction amplitude A of f = A exp(-B (t - t_D)^2)", minimum=0, maximum=1, default=0.3)
    kpka_b_per_s2: float = spec(doc="KPKA gain correction width B", unit="1/s^2", minimum=0, default=0.5)
    kpka_detect_mps2: float = spec(doc="KPKA: acceleration change (1 s mean vs previous 1 s) that marks t_D", unit="m/s^2", minimum=0, default=0.5)
    ikf_gamma_mps2: float = spec(doc="IKF: accelerometer activity threshold gamma (thesis 0.16-0.18 moderate, 0.04-0.05 low dynamics)", unit="m/s^2", minimum=0, default=0.17)
    ikf_epochs: int = spec(doc="IKF: the activity must exceed gamma at this many previous GNSS epochs", minimum=1, maximum=10, default=3)
    aekf_window: int = spec(doc="AEKF: innovation window length (updates)", minimum=2, default=15)
    aekf_r_scale_max: float = spec(doc="AEKF: R is adapted within [1, this] x the nominal R", minimum=1, default=100.0)
    aekf_q_scale_max: float = spec(doc="AEKF: accel process noise adapted within [1, this] x nominal (1 = no Q adaptation)", minimum=1, default=4.0)


@dataclass(frozen=True)
class UkfConfig:
    """The 9-state UKF of equations 5.5-5.17 (state b_ax, b_ay, a_x, a_y, v_x, v_y, b_wz, w_z, psi; vehicle FRD)."""

    beta_accel_x: float = spec(doc="damping factor beta1 of the forward accel bias per step", minimum=0, maximum=1, default=0.9999)
    beta_accel_y: float = spec(doc="damping factor beta2 of the lateral accel bias per step", minimum=0, maximum=1, default=0.9999)
    beta_gyro: float = spec(doc="damping factor beta3 of the gyro bias per step", minimum=0, maximum=1, default=0.9999)
    alpha: float = spec(doc="sigma-point spread alpha (Merwe)", minimum=1e-4, maximum=1, default=0.5)
    beta: float = spec(doc="sigma-point beta (2 = Gaussian)", minimum=0, default=2.0)
    kappa: float = spec(doc="sigma-point kappa", default=0.0)
    measurement_model: str = spec(doc="thesis: v_N,E = sqrt(vx^2+vy^2) (cos psi, sin psi); rotation: v_NE = R(psi) (vx, vy)", choices=("thesis", "rotation"), default="rotation")
    rotating_frame: bool = spec(doc="add the w x v term of the rotating vehicle frame (the thesis' equations omit it)", default=True)
    lateral_velocity_std_mps: float = spec(doc="non-holonomic pseudo-measurement v_y = 0 at each GNSS update (0 = off)", unit="m/s", minimum=0, default=0.3)


@dataclass(frozen=True)
class PfConfig:
    """Particle filter on the UKF's model."""

    particles: int = spec(doc="number of particles (400 is 2x faster but loses GNSS lock more often on real data)", minimum=10, maximum=100000, default=1000)
    ess_threshold: float = spec(doc="resample (systematic) when ESS < this x particles", minimum=0, maximum=1, default=0.5)
    roughening: float = spec(doc="regularisation after resampling: jitter from the posterior covariance times this x the optimal kernel bandwidth (0 = none)", minimum=0, default=1.0)


@dataclass(frozen=True)
class InsConfig:
    """The 3-D strapdown GNSS/INS filters ins / ins-ukf (docs/ins.md); sensor noise comes from [noise]."""

    vibration_accel_mps2_sqrthz: float = spec(doc="white accel noise added (in quadrature) to [noise] accel_vrw for vibration of a car-mounted IMU", unit="m/s^2/sqrt(Hz)", minimum=0, default=0.03)
    vibration_gyro_degps_sqrthz: float = spec(doc="white gyro noise added to [noise] gyro_arw for vibration", unit="deg/s/sqrt(Hz)", minimum=0, default=0.03)
    accel_bias_std_min_mps2: float = spec(doc="floor of the accel bias Gauss-Markov std (max with [noise] accel_bias_instability_mps2; covers temperature and vibration rectification)", unit="m/s^2", minimum=0, default=0.01)
    gyro_bias_std_min_degph: float = spec(doc="floor of the gyro bias Gauss-Markov std (max with [noise] gyro_bias_instability_degph)", unit="deg/h", minimum=0, default=0.0)
    accel_bias_init_mps2: float = spec(doc="initial (turn-on) accel bias uncertainty", unit="m/s^2", minimum=1e-5, default=0.05)
    gyro_bias_init_degph: float = spec(doc="initial gyro bias uncertainty when no standstill bias is known", unit="deg/h", minimum=1, default=1800.0)
    accel_bias_limit_mps2: float = spec(doc="accel bias estimates are clamped to +- this", unit="m/s^2", minimum=0.01, default=1.0)
    gyro_bias_limit_degps: float = spec(doc="gyro bias estimates are clamped to +- this", unit="deg/s", minimum=0.01, default=8.6)
    accel_scale_ppm: float = spec(doc="accel scale-factor error std (first-order Gauss-Markov)", unit="ppm", minimum=0, default=2000.0)
    gyro_scale_ppm: float = spec(doc="gyro scale-factor error std (first-order Gauss-Markov)", unit="ppm", minimum=0, default=2000.0)
    scale_tau_s: float = spec(doc="correlation time of the scale-factor errors", unit="s", minimum=1, default=3600.0)
    nhc_sigma_mps: float = spec(doc="non-holonomic constraint: std of the zero lateral vehicle velocity pseudo-measurement (0 = NHC off)", unit="m/s", minimum=0, default=0.1)
    nhc_vertical_sigma_mps: float = spec(doc="std of the zero vertical vehicle velocity pseudo-measurement (suspension motion at the IMU)", unit="m/s", minimum=0.001, default=0.5)
    nhc_rate_hz: float = spec(doc="rate of the NHC pseudo-measurements", unit="Hz", minimum=0.1, maximum=100, default=10.0)
    nhc_min_speed_mps: float = spec(doc="NHC only above this speed (off when stopped)", unit="m/s", minimum=0, default=1.0)
    nhc_max_yaw_rate_degps: float = spec(doc="NHC off while turning faster than this", unit="deg/s", minimum=0, default=30.0)
    pseudo_gate_sigma: float = spec(doc="innovation gate of NHC and zero-rate pseudo-measurements (per row)", unit="sigma", minimum=1, default=3.0)
    odo_scale_std: float = spec(doc="initial std of the odometer (wheel speed) scale-factor state", minimum=0, default=0.02)
    odo_lever_arm_m: list[float] = spec(doc="IMU to the wheel/NHC reference point (rear axle centre) in the vehicle frame (forward, right, down)", unit="m", length=3, default_factory=lambda: [0.0, 0.0, 0.0])
    nhc_lever_forward_std_m: float = spec(doc="prior std of the forward part of odo_lever_arm_m, estimated online (the IMU anywhere from behind the rear axle to the dashboard; 0 = not estimated)", unit="m", minimum=0, maximum=10, default=2.0)
    nhc_lever_down_std_m: float = spec(doc="prior std of the down part of odo_lever_arm_m (the IMU's height above the axle the body rolls about), estimated online (0 = not estimated)", unit="m", minimum=0, maximum=10, default=0.5)
    time_offset_std_s: float = spec(doc="prior std of the IMU-to-GNSS time offset beyond the applied one ([imu] time_offset_s, later the online estimate), estimated as a filter state from the first fixes on (0 = not estimated)", unit="s", minimum=0, maximum=1, default=0.3)
    gnss_vel_delay_s: float = spec(doc="lag of the receiver velocity behind its position (compensated with the INS velocity history); the initial value when estimated", unit="s", minimum=0, maximum=1, default=0.0)
    estimate_gnss_vel_delay: bool = spec(doc="estimate the GNSS velocity lag as a filter state (observable while accelerating or turning)", default=True)
    gnss_vel_delay_std_s: float = spec(doc="prior std of the GNSS velocity lag (when estimated)", unit="s", minimum=0.001, maximum=1, default=0.1)
    use_gnss_velocity: bool = spec(doc="fuse GNSS velocity (else position only)", default=True)
    estimate_mounting: bool = spec(doc="estimate the residual IMU-to-vehicle pitch and heading misalignment (coarse from the velocity direction, then as states)", default=True)
    mounting_std_deg: float = spec(doc="std of the residual mounting angles after the coarse estimate", unit="deg", minimum=0.01, default=1.0)
    mounting_coarse_s: float = spec(doc="straight GNSS-aided driving used for the coarse mounting estimate before NHC starts", unit="s", minimum=0.5, default=10.0)
    align_speed_mps: float = spec(doc="without a heading from the engine, the filter aligns itself to the GNSS course above this speed", unit="m/s", minimum=0.5, default=3.0)
    magnetometer_std_deg: float = spec(doc="gated magnetometer heading update std (0 = off; needs a calibrated magnetometer)", unit="deg", minimum=0, default=0.0)
    magnetometer_rate_hz: float = spec(doc="rate of magnetometer heading updates", unit="Hz", minimum=0.01, default=1.0)
    cov_interval_s: float = spec(doc="covariance propagation period (the mechanisation runs at every IMU step)", unit="s", minimum=0.001, maximum=0.2, default=0.02)


@dataclass(frozen=True)
class PrefilterConfig:
    """IMU pre-filters against high-frequency noise (seed-brief section 4; thesis best: cheby2+lkf)."""

    kind: str = spec(doc="none, cheby2 (Chebyshev II low-pass), wavelet (wavelet denoising) or cheby2+lkf (Chebyshev II then a linear KF)", choices=("none", "cheby2", "wavelet", "cheby2+lkf"), default="none")
    pass_hz: float = spec(doc="Chebyshev II pass-band edge (keep the useful bandwidth below it)", unit="Hz", minimum=0.01, default=5.0)
    stop_hz: float = spec(doc="Chebyshev II stop-band edge (must be above pass_hz and below half the IMU rate)", unit="Hz", minimum=0.02, default=10.0)
    ripple_db: float = spec(doc="maximum pass-band loss used to choose the order", unit="dB", minimum=0.01, default=1.0)
    attenuation_db: float = spec(doc="minimum stop-band attenuation", unit="dB", minimum=1, default=40.0)
    order: int = spec(doc="filter order; 0 = the lowest order meeting pass_hz/stop_hz/ripple_db/attenuation_db", minimum=0, maximum=20, default=0)
    wavelet: str = spec(doc="PyWavelets wavelet name (db4, sym8, coif3, haar, ...)", default="db4")
    level: int = spec(doc="wavelet decomposition level", minimum=1, maximum=12, default=4)
    threshold: str = spec(doc="wavelet threshold rule: universal (VisuShrink, sigma sqrt(2 ln n)) or bayes (BayesShrink per level)", choices=("universal", "bayes"), default="universal")
    threshold_mode: str = spec(doc="wavelet thresholding", choices=("soft", "hard"), default="soft")
    wavelet_window: int = spec(doc="causal (live) wavelet: samples in the sliding window that is denoised for each new sample", minimum=16, maximum=4096, default=128)
    lkf_accel_process_mps2_sqrts: float = spec(doc="LKF: random-walk density of the true specific force", unit="m/s^2/sqrt(s)", minimum=1e-9, default=0.5)
    lkf_accel_meas_mps2: float = spec(doc="LKF: std of the (low-passed) accelerometer measurement", unit="m/s^2", minimum=1e-9, default=0.05)
    lkf_gyro_process_degps_sqrts: float = spec(doc="LKF: random-walk density of the true angular rate", unit="deg/s/sqrt(s)", minimum=1e-9, default=5.0)
    lkf_gyro_meas_degps: float = spec(doc="LKF: std of the (low-passed) gyro measurement", unit="deg/s", minimum=1e-9, default=0.5)
    magnetometer: bool = spec(doc="also filter the magnetometer channels", default=False)
