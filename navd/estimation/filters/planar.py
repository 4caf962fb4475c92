"""The thesis' level-road filters: lkf, kpka, ikf, ekf, aekf (seed-brief section 6.1-6.5).

Each is a *longitudinal core* (:mod:`navd.estimation.filters.planar_cores`: speed and
distance along the track from the forward accelerometer and GNSS speed) inside
the two shells every level-road filter shares
(:mod:`navd.estimation.filters.planar_shells`: heading + vertical gyro bias, and
local ENU position), so that all of them give a full NavState.  The cores
differ exactly where the thesis' methods differ (see the cores module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from navd.estimation.base import (
    FilterParams,
    FilterSetup,
    GnssMeasurement,
    ImuStep,
    InitialState,
    NavFilter,
    NavSolution,
    SpeedMeasurement,
    UpdateResult,
    register_filter,
)
from navd.estimation.filters.planar_cores import (
    AccelChangeDetector,
    AekfCore,
    EkfCore,
    IkfDistanceRule,
    KpkaCore,
    LkfCore,
    kpka_gain,
)
from navd.estimation.filters.planar_shells import HeadingShell, PositionShell
from navd.estimation.geo import wrap_pi

__all__ = [
    "AccelChangeDetector",
    "AekfCore",
    "EkfCore",
    "HeadingShell",
    "IkfDistanceRule",
    "KpkaCore",
    "LkfCore",
    "PlanarFilter",
    "PlanarParams",
    "PositionShell",
    "kpka_gain",
]


@dataclass(frozen=True)
class PlanarParams(FilterParams):
    """Parameters of the level-road family (lkf, kpka, ikf, ekf, aekf); SI units.

    ``[lkf]`` of the config, plus the heading-from-course rule of ``[alignment]`` and
    ``[fusion] gravity_compensation``.
    """

    fuse_distance: bool  # lkf/kpka/ikf also fuse the distance summed from GNSS positions
    scale_factor_std: float  # ekf/aekf: prior std of the accel scale factor
    scale_factor_tau_s: float  # ekf/aekf: its correlation time, s
    kpka_a: float  # KPKA gain correction amplitude A of f = A exp(-B (t - t_D)^2)
    kpka_b_per_s2: float  # KPKA width B, 1/s^2
    kpka_detect_mps2: float  # KPKA: acceleration change that marks t_D, m/s^2
    ikf_gamma_mps2: float  # IKF activity threshold gamma, m/s^2
    ikf_epochs: int  # IKF: epochs the activity must exceed gamma
    aekf_window: int  # AEKF innovation window (updates)
    aekf_r_scale_max: float  # AEKF: R adapted within [1, this] x nominal
    aekf_q_scale_max: float  # AEKF: accel process noise within [1, this] x nominal
    heading_min_speed_mps: float  # GNSS course updates the heading above this speed, m/s
    heading_course_std_rad: float  # floor of the course std (a quarter of it is used), rad
    gravity_compensation: bool  # remove gravity along x with the attitude KF's pitch


class PlanarFilter(NavFilter):
    """Level-road filter = longitudinal core + heading shell + position shell."""

    name = "planar"

    def __init__(self, setup: FilterSetup, core: LkfCore | EkfCore) -> None:
        super().__init__(setup)
        self.p = setup.params_as(PlanarParams)
        self.core = core
        self.heading = HeadingShell(setup.noise)
        self.pos = PositionShell()
        self.t = 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.w_z = 0.0
        self.f_x = 0.0
        self.odo = 0.0
        self.gnss_dist: float | None = None
        self.dist_offset = 0.0
        self.last_gnss_en: np.ndarray | None = None
        self.ikf: IkfDistanceRule | None = None
        self.static_f = np.zeros(3)
        self.gyro_bias_xy = np.zeros(2)
        self.gravity_comp = self.p.gravity_compensation

    # -- life cycle
    def initialize(self, init: InitialState) -> None:
        self.t = init.t
        self.roll, self.pitch = init.roll_rad, init.pitch_rad
        v = float(np.hypot(init.vel_enu_mps[0], init.vel_enu_mps[1]))
        # level-road model: the static forward specific force (tilt + bias) is the initial bias
        self.static_f = np.array(init.static_f_mps2, float)
        if self.gravity_comp:  # the static forward force minus gravity along x is the sensor bias
            self.static_f[0] -= self.setup.gravity_mps2 * math.sin(init.pitch_rad)
        self.core.init(v, init.vel_std_mps, float(self.static_f[0]))
        self.static_f[0] = 0.0 if self.gravity_comp else self.static_f[0]
        self.heading.init(init.heading_rad, init.heading_std_rad, float(init.gyro_bias_radps[2]))
        self.gyro_bias_xy = np.array(init.gyro_bias_radps[:2], float)
        self.pos.init(init.pos_enu_m, init.pos_std_m)
        self.last_gnss_en = np.array(init.pos_enu_m[:2], float)
        self.gnss_dist = 0.0

    def predict(self, step: ImuStep) -> None:
        dt = step.dt
        self.t = step.t
        self.w_z = float(step.w_radps[2])
        self.f_x = float(step.f_mps2[0])
        if self.gravity_comp:
            self.f_x -= self.setup.gravity_mps2 * math.sin(self.pitch)
        v0 = self.core.speed
        if self.stationary:
            self.core.predict(step.t, dt, self.core.bias)  # hold: no acceleration integrated
        else:
            self.core.predict(step.t, dt, self.f_x)
        if self.ikf is not None:
            self.ikf.accumulate(self.f_x - self.core.bias)
        self.heading.predict(self.w_z, dt, self.stationary)
        v = 0.5 * (v0 + self.core.speed)
        self.pos.predict(v, self.core.speed_var, self.heading.x[0], self.heading.P[0][0], dt,
                         self.stationary)
        if not self.stationary:
            self.odo += abs(v) * dt

    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        out: list[UpdateResult] = []
        psi = float(self.heading.x[0])
        out.append(self.pos.update(meas, self.setup.lever_arm_m, psi))
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            spd = float(np.hypot(meas.vel_enu_mps[0], meas.vel_enu_mps[1]))
            r = meas.vel_std_mps**2
            out.append(self.core.update_speed(spd, r, "gnss.speed", meas.gate_sigma))
            if spd > self.p.heading_min_speed_mps:
                course = math.atan2(meas.vel_enu_mps[0], meas.vel_enu_mps[1])
                std = max(meas.vel_std_mps / spd, 0.25 * self.p.heading_course_std_rad)
                out.append(self.heading.update_course(course, std, meas.gate_sigma))
        if self.p.fuse_distance and isinstance(self.core, LkfCore) and self.last_gnss_en is not None:
            en = meas.pos_enu_m[:2]
            if self.ikf is not None:
                dist = self.ikf.epoch(en)
            else:
                assert self.gnss_dist is not None
                self.gnss_dist += float(np.hypot(*(en - self.last_gnss_en)))
                dist = self.gnss_dist
            self.last_gnss_en = np.array(en, float)
            r = 2.0 * float(meas.pos_std_enu_m[0]) ** 2
            res = self.core.update_distance(dist + self.dist_offset, r, meas.gate_sigma)
            if not res.accepted:
                # summed GNSS distance drifted (jitter adds up): re-anchor it at the filter's distance
                self.dist_offset = self.core.distance - dist
            out.append(res)
        return out

    def update_speed(self, meas: SpeedMeasurement) -> UpdateResult:
        return self.core.update_speed(meas.speed_mps, meas.std_mps**2, "wheel.speed", meas.gate_sigma)

    def update_zero_velocity(self, t: float, std_mps: float) -> UpdateResult:
        return self.core.update_speed(0.0, std_mps**2, "zvu.velocity", 1e3)

    def update_zero_rate(self, t: float, std_radps: float) -> UpdateResult:
        return self.heading.update_zero_rate(self.w_z, std_radps)

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        self.heading.x[0] = wrap_pi(heading_rad)
        P = self.heading.P
        P[0][1] = P[1][0] = 0.0
        P[0][0] = std_rad**2

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        self.pos.reset(meas)
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            spd = float(np.hypot(meas.vel_enu_mps[0], meas.vel_enu_mps[1]))
            self.core.reset_speed(spd, meas.vel_std_mps)
        self.last_gnss_en = np.array(meas.pos_enu_m[:2], float)
        self._event("filter.reset", "position and speed reset to GNSS")

    def set_attitude(self, roll_rad: float, pitch_rad: float) -> None:
        """Roll/pitch from the engine's attitude KF (level-road filters do not estimate them)."""
        self.roll, self.pitch = roll_rad, pitch_rad

    def solution(self) -> NavSolution:
        psi = self.heading.x[0]
        v = self.core.speed
        s, c = math.sin(psi), math.cos(psi)
        v_var = self.core.speed_var
        psi_var = self.heading.P[0][0]
        return NavSolution(
            t=self.t,
            pos_enu_m=np.array([self.pos.x[0], self.pos.x[1], self.pos.alt]),
            vel_enu_mps=np.array([v * s, v * c, 0.0]),
            roll_rad=self.roll,
            pitch_rad=self.pitch,
            heading_rad=psi,
            pos_std_m=self.pos.std,
            vel_std_mps=math.sqrt(v_var + 0.5 * v * v * psi_var),
            heading_std_rad=math.sqrt(psi_var),
            accel_bias_mps2=np.array([self.core.bias - self.static_f[0], 0.0, 0.0]),
            gyro_bias_radps=np.array([self.gyro_bias_xy[0], self.gyro_bias_xy[1], self.heading.x[1]]),
            distance_m=self.odo,
            extra={"speed_mps": v, "speed_std_mps": math.sqrt(v_var), "core_distance_m": self.core.distance,
                   **self.core.extra()},
        )


def _make(name: str, setup: FilterSetup) -> PlanarFilter:
    p = setup.params_as(PlanarParams)
    core: LkfCore | EkfCore
    if name == "kpka":
        core = KpkaCore(setup.noise, p, setup.rate_hz)
    elif name in ("lkf", "ikf"):
        core = LkfCore(setup.noise, p)
    elif name == "ekf":
        core = EkfCore(setup.noise, p)
    else:
        core = AekfCore(setup.noise, p)
    flt = PlanarFilter(setup, core)
    flt.name = name
    if name == "ikf":
        flt.ikf = IkfDistanceRule(p.ikf_gamma_mps2, p.ikf_epochs)
    return flt


for _n in ("lkf", "kpka", "ikf", "ekf", "aekf"):
    register_filter(_n, lambda setup, _n=_n: _make(_n, setup), PlanarParams)  # type: ignore[misc]
