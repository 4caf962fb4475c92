"""navd's configuration: one TOML file, every key with a default.

Each section is a frozen dataclass below; its fields (with :func:`navd.model.schema.spec`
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

from navd.model.schema import ValidationError, _parse_value, _unwrap_optional, spec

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
        doc="pyserial URL: /dev/motionnode (udev rule), socket://host:32078 (Motion Service, Sensor port), ...",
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
    format: str = spec(
        doc="Motion SDK service format read (protocol sdk): sensor (calibrated g, uT, deg/s), raw (12-bit counts, "
        "nominal scale), configurable (channels a, m, g, timestamp: device clock)",
        choices=("sensor", "raw", "configurable"),
        default="sensor",
    )
    accel_range_g: int = spec(doc="accelerometer range set on the device (node.set_gselect: 2 or 8) and used by the "
                              "range check", unit="g", minimum=2, maximum=8, default=8)
    configure: bool = spec(doc="set rate and range on connect (Lua console / legacy start command)", default=True)
    console_url: str = spec(
        doc="Motion Service Lua console (empty: socket://<host>:32075 when url is a vendor data port)", default="")
    node_key: int = spec(doc="device key to read in a multi-device stream (0: the first one seen)", minimum=0, default=0)
    gap_threshold_s: float = spec(
        doc="arrival later than predicted by more than this = samples lost (stall, unplug); re-anchors the count",
        unit="s", minimum=0.02, default=0.25)
    repair_outliers: bool = spec(
        doc="replace a single implausible channel (range / spike test) with the median of its neighbours; "
        "false: drop the whole sample", default=True)
    spike_test: str = spec(
        doc="per-channel spike test against undetectable byte damage: auto = on for serial lines, off for "
        "socket:// (TCP is checksummed; on real vibration the test alters ~0.5 % of samples)",
        choices=("auto", "on", "off"), default="auto")
    legacy_inferred_channels: bool = spec(
        doc="protocol legacy-serial: also decode gyro and magnetometer from the INFERRED packet layout "
        "(false: accelerometer only, the documented part)", default=False)
    mounting_rpy_deg: list[float] = spec(
        doc="IMU mounting: roll, pitch, yaw (ZYX Euler) of the IMU (body) axes relative to the vehicle frame "
        "(forward-right-down); body -> vehicle is C_vb = (Rz(yaw) Ry(pitch) Rx(roll))^T (Groves' Euler_to_CTM)",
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
    max_line_bytes: int = spec(doc="NMEA lines longer than this are dropped (counted as overlong)", minimum=82, default=256)
    earliest_date: str = spec(
        doc="ISO date; receiver dates before it are moved forward by 1024-week GPS rollovers", default="2000-01-01"
    )
    init_commands: list[str] = spec(
        doc="optional sentences sent to the receiver after each open, checksum added (e.g. \"$PMTK220,200\" = 5 Hz "
        "on MediaTek); empty: the receiver is used as it is",
        default_factory=list,
    )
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
    log_channel: str = spec(
        doc="only frames from this bus/channel number (multi-bus logs: comma src, candump canN, ASC channel); empty: any",
        default="",
    )


@dataclass(frozen=True)
class EngineConfig:
    filter: str = spec(doc="estimation filter", choices=FILTER_NAMES, default="ins")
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


@dataclass(frozen=True)
class CalibrationConfig:
    """Sensor calibration applied to raw IMU samples (written by `navd calibrate`).

    Accelerometer: a_meas = (I + diag(scale) + U) a_true + bias, U upper triangular with
    (xy, xz, yz) = misalignment; corrected a = (I + diag(scale) + U)^-1 (a_meas - bias).
    Magnetometer: m_meas = soft_iron_matrix m_true + hard_iron; corrected m = soft^-1 (m_meas - hard).
    """

    accel_bias_mps2: list[float] = spec(doc="accelerometer bias, body x/y/z", unit="m/s^2", length=3, default_factory=lambda: [0.0, 0.0, 0.0])
    accel_scale: list[float] = spec(doc="accelerometer scale-factor error x/y/z (0 = nominal; -0.0043 = 0.43 % low)", length=3, default_factory=lambda: [0.0, 0.0, 0.0])
    accel_misalignment: list[float] = spec(doc="accelerometer axis misalignment (upper-triangular xy, xz, yz of the sensor matrix)", unit="rad", length=3, default_factory=lambda: [0.0, 0.0, 0.0])
    mag_hard_iron_ut: list[float] = spec(doc="magnetometer hard-iron offset x/y/z", unit="uT", length=3, default_factory=lambda: [0.0, 0.0, 0.0])
    mag_soft_iron: list[float] = spec(doc="magnetometer soft-iron matrix (symmetric 3x3, row-major; identity = none)", length=9, default_factory=lambda: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class EventsConfig:
    """Vehicle event detection from the accelerometer and GNSS (seed-brief section 9)."""

    enabled: bool = spec(doc="detect vehicle events live (published on navd/<id>/events)", default=True)
    window_s: float = spec(doc="analysis window for vibration level and standstill", unit="s", minimum=0.2, maximum=10, default=1.0)
    standstill_speed_mps: float = spec(doc="standstill: GNSS speed below this (IMU quietness decides when there is no fresh fix)", unit="m/s", minimum=0, default=0.3)
    standstill_gyro_degps: float = spec(doc="standstill without GNSS: low-passed gyro std below this", unit="deg/s", minimum=0, default=0.5)
    vibration_band_hz: list[float] = spec(doc="engine vibration band (clipped to 0.45 x IMU rate)", unit="Hz", length=2, default_factory=lambda: [8.0, 45.0])
    engine_on_rms_mps2: float = spec(doc="engine on: band-passed accel RMS above this, at standstill", unit="m/s^2", minimum=0, default=0.03)
    engine_off_rms_mps2: float = spec(doc="engine off: band-passed accel RMS below this (hysteresis)", unit="m/s^2", minimum=0, default=0.015)
    engine_hold_s: float = spec(doc="an engine state must hold this long before it is reported", unit="s", minimum=0, default=2.0)
    gear_dip_mps2: float = spec(doc="gear shift: dip depth of the low-passed forward acceleration", unit="m/s^2", minimum=0.01, default=0.5)
    gear_dip_min_s: float = spec(doc="gear shift: shortest dip", unit="s", minimum=0, default=0.15)
    gear_dip_max_s: float = spec(doc="gear shift: longest dip", unit="s", minimum=0.1, default=1.5)
    accelerating_mps2: float = spec(doc="gear shifts are looked for while the car accelerates faster than this (before and after the dip)", unit="m/s^2", minimum=0, default=0.4)
    disturbance_factor: float = spec(doc="door/passenger: low-passed accel or gyro deviation above this many standstill noise stds ...", minimum=1, default=8.0)
    disturbance_accel_min_mps2: float = spec(doc="... and above this accel deviation (5 Hz low-passed, vehicle frame)", unit="m/s^2", minimum=0, default=0.1)
    disturbance_gyro_min_degps: float = spec(doc="... or above this angular-rate deviation", unit="deg/s", minimum=0, default=1.5)
    disturbance_max_tilt_deg: float = spec(doc="a disturbance that leaves the car tilted by more than this is the car moving, not a passenger", unit="deg", minimum=0, default=2.0)
    standstill_before_s: float = spec(doc="door/passenger events need standstill for this long before them (a car coming to rest rocks)", unit="s", minimum=0, default=3.0)
    door_max_s: float = spec(doc="a disturbance up to this long with a sharp peak is a door; longer ones are passenger movement", unit="s", minimum=0.05, default=0.8)
    disturbance_max_s: float = spec(doc="longer disturbances at standstill are not reported (loading, rocking)", unit="s", minimum=0.5, default=8.0)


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
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    zvu: ZvuConfig = field(default_factory=ZvuConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    lkf: LkfConfig = field(default_factory=LkfConfig)
    ukf: UkfConfig = field(default_factory=UkfConfig)
    pf: PfConfig = field(default_factory=PfConfig)
    ins: InsConfig = field(default_factory=InsConfig)
    prefilter: PrefilterConfig = field(default_factory=PrefilterConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    events: EventsConfig = field(default_factory=EventsConfig)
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
        if not isinstance(kwargs["zenoh"].get("config_file", ""), str):
            raise ConfigError("[zenoh] config_file: expected a path to a Zenoh JSON5 file (string)")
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
        "# config_file: a standard Zenoh JSON5 file merged between navd's defaults and this",
        "# table (default: the file named by $ZENOH_CONFIG); see docs/fleet.md.",
        "[zenoh]",
        '# config_file = "/etc/navd/zenoh.json5"',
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


def filter_params(config: Config, name: str) -> Any:
    """The parameter object handed to filter ``name`` in ``FilterSetup`` (built here, by the config layer).

    Contract for the typed-parameter work: returns a frozen parameter object of that
    filter; today it is still the whole Config.
    """
    return config
