"""The ``baseline`` filter: constant-velocity extrapolation of the last GNSS fix, no IMU.

This is the bar every real filter must clear in `navd evaluate`: what a
navigation solution would be that only has the GPS receiver.  At each fix the
position and velocity are set to the fix (velocity from the receiver, else
differenced from the previous fix); between fixes and through an outage the
position moves on with that velocity, unchanged.  IMU steps only advance time;
zero-velocity, zero-rate and wheel-speed updates are ignored (they come from
other sensors).

Uncertainty: the acceleration since the last fix is unknown with std
``ACCEL_STD_MPS2``, so after t seconds without a fix the per-axis stds are
sigma_v(t) = sqrt(sigma_v0^2 + (a t)^2) and
sigma_p(t) = sqrt(sigma_p0^2 + (sigma_v0 t)^2 + (a t^2 / 2)^2).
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
    UpdateResult,
    register_filter,
)
from navd.estimation.geo import wrap_pi

ACCEL_STD_MPS2 = 0.5  # unknown horizontal acceleration of a car over an outage (1 sigma)
COURSE_MIN_SPEED_MPS = 1.0  # below this, keep the last heading (course over ground is noise)
DIFF_MAX_GAP_S = 2.5  # difference consecutive fixes for velocity only if closer than this


@dataclass(frozen=True)
class BaselineParams(FilterParams):
    """The baseline has no configurable parameters (its constants above are the model)."""


class BaselineFilter(NavFilter):
    """GNSS-only constant-velocity extrapolation (see the module docstring)."""

    name = "baseline"

    def __init__(self, setup: FilterSetup) -> None:
        super().__init__(setup)
        setup.params_as(BaselineParams)
        self._t = 0.0
        self._t_fix = 0.0
        self._pos = np.zeros(3)
        self._vel = np.zeros(3)
        self._pos_std0 = 10.0
        self._vel_std0 = 1.0
        self._heading = 0.0
        self._heading_std = math.pi
        self._last_fix: tuple[float, np.ndarray] | None = None

    def initialize(self, init: InitialState) -> None:
        self._t = self._t_fix = init.t
        self._pos = np.asarray(init.pos_enu_m, dtype=float).copy()
        self._vel = np.asarray(init.vel_enu_mps, dtype=float).copy()
        self._pos_std0 = float(init.pos_std_m)
        self._vel_std0 = float(init.vel_std_mps)
        self._heading = float(init.heading_rad)
        self._heading_std = float(init.heading_std_rad)
        self._last_fix = (init.t, self._pos.copy())

    def predict(self, step: ImuStep) -> None:
        dt = step.t - self._t
        if dt > 0:
            self._pos = self._pos + self._vel * dt
        self._t = step.t

    def _apply_fix(self, meas: GnssMeasurement) -> None:
        pos = np.asarray(meas.pos_enu_m, dtype=float)
        vel: np.ndarray | None = None
        vel_std = float(meas.vel_std_mps)
        if meas.vel_enu_mps is not None and np.all(np.isfinite(meas.vel_enu_mps[:2])):
            vel = np.asarray(meas.vel_enu_mps, dtype=float).copy()
            if not math.isfinite(vel[2]):
                vel[2] = 0.0
        elif self._last_fix is not None and 0.0 < meas.t - self._last_fix[0] <= DIFF_MAX_GAP_S:
            dt = meas.t - self._last_fix[0]
            vel = (pos - self._last_fix[1]) / dt
            vel_std = math.sqrt(2.0) * float(np.max(meas.pos_std_enu_m[:2])) / dt
        if vel is not None:
            self._vel = vel
            self._vel_std0 = vel_std if math.isfinite(vel_std) and vel_std > 0 else 1.0
        self._pos = pos.copy()
        self._pos_std0 = float(np.sqrt(np.mean(np.square(meas.pos_std_enu_m[:2]))))
        self._t = self._t_fix = meas.t
        self._last_fix = (meas.t, pos.copy())
        speed = math.hypot(self._vel[0], self._vel[1])
        if speed >= COURSE_MIN_SPEED_MPS:
            self._heading = wrap_pi(math.atan2(self._vel[0], self._vel[1]))
            self._heading_std = min(math.pi, self._vel_std0 / speed)

    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        self._apply_fix(meas)
        return [UpdateResult("gnss.pos", True, 0.0, 0.0, 2)]

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        self._heading = wrap_pi(heading_rad)
        self._heading_std = std_rad

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        self._apply_fix(meas)

    def _stds(self) -> tuple[float, float]:
        t = max(0.0, self._t - self._t_fix)
        a = ACCEL_STD_MPS2
        vel_std = math.sqrt(self._vel_std0**2 + (a * t) ** 2)
        pos_std = math.sqrt(self._pos_std0**2 + (self._vel_std0 * t) ** 2 + (0.5 * a * t * t) ** 2)
        return pos_std, vel_std

    def solution(self) -> NavSolution:
        pos_std, vel_std = self._stds()
        return NavSolution(
            t=self._t,
            pos_enu_m=self._pos.copy(),
            vel_enu_mps=self._vel.copy(),
            roll_rad=0.0,
            pitch_rad=0.0,
            heading_rad=self._heading,
            pos_std_m=pos_std,
            vel_std_mps=vel_std,
            heading_std_rad=self._heading_std,
            extra={"since_fix_s": max(0.0, self._t - self._t_fix)},
        )


register_filter("baseline", BaselineFilter, BaselineParams)
