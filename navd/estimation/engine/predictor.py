"""The output predictor: a fused state on the delayed horizon -> the NavState published now.

PX4's scheme: the filter runs ``[engine] horizon_s`` behind the newest IMU
sample (so a fix can be applied at its own epoch); the predictor carries the
fused state forward over (t_fused, t_out] through the buffered IMU samples
(planar: forward specific force and yaw rate, bias-corrected), so a state's age
is processing latency.  At standstill it holds the fused state.  Biases are
published in the body frame (rotated once per change).
"""

from __future__ import annotations

import math
from typing import Any

from navd.estimation.base import NavSolution
from navd.estimation.geo import LocalFrame
from navd.estimation.imu_steps import ImuHistory
from navd.model.constants import RAD_TO_DEG, STANDARD_GRAVITY_MPS2
from navd.model.samples import NavBiases, NavState, NavStd

SPEED_MIN_MPS = 0.1  # below it the course is the heading and the speed is not integrated


class OutputPredictor:
    def __init__(self, mounting: tuple[tuple[float, ...], ...], filter_name: str) -> None:
        self._C = mounting  # vehicle <- body
        self.filter_name = filter_name
        self._bias_key: tuple[list[float], list[float]] | None = None
        self._bias_body: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())

    def set_mounting(self, mounting: tuple[tuple[float, ...], ...]) -> None:
        self._C = mounting
        self._bias_key = None

    def state(self, sol: NavSolution, t_f: float, t_out: float, hist: ImuHistory, stationary: bool,
              origin: LocalFrame | None, mode: str, t_shift: float = 0.0,
              extra: dict[str, float] | None = None) -> NavState:
        """The NavState at ``t_out`` from the solution fused at ``t_f`` (IMU timeline), stamped
        ``t_shift`` later (the GNSS timeline); ``extra`` is merged into the filter's extras."""
        e, n, u = sol.pos_enu_m.tolist()
        ve, vn, vu = sol.vel_enu_mps.tolist()
        a3, g3 = sol.accel_bias_mps2.tolist(), sol.gyro_bias_radps.tolist()
        psi = sol.heading_rad
        dtp = t_out - t_f
        if dtp > 0 and not stationary:
            i_f, i_w = hist.integrals(t_f, t_out)
            dpsi = i_w - g3[2] * dtp
            # f_x is along the IMU steps' forward axis: gravity leaks into it by that axis' pitch, which
            # differs from the vehicle's by a residual mounting pitch the filter estimates (6.7 deg
            # on drive_0708 without a configured mounting: 1.1 m/s^2, 0.33 m/s over 0.3 s)
            pitch_f = sol.pitch_rad if sol.body_pitch_rad is None else sol.body_pitch_rad
            ab = a3[0] + STANDARD_GRAVITY_MPS2 * math.sin(pitch_f)
            dv = i_f - ab * dtp
            v = math.hypot(ve, vn)
            course = math.atan2(ve, vn) if v > SPEED_MIN_MPS else psi
            vm = v + 0.5 * dv
            cm = course + 0.5 * dpsi
            e += vm * dtp * math.sin(cm)
            n += vm * dtp * math.cos(cm)
            u += vu * dtp
            v2 = max(v + dv, 0.0) if v > SPEED_MIN_MPS else v
            c2 = course + dpsi
            ve, vn = v2 * math.sin(c2), v2 * math.cos(c2)
            psi = psi + dpsi
        if sol.lat_deg is not None and sol.lon_deg is not None and dtp <= 0:
            lat, lon, alt = sol.lat_deg, sol.lon_deg, sol.alt_m
        else:
            assert origin is not None
            lat, lon, alt = origin.to_lla((e, n, u))
        spd = math.hypot(ve, vn)
        distance = sol.distance_m if sol.distance_m is not None else 0.0
        ba, bg = self._biases_body(a3, g3)
        if extra:
            extra = {**sol.extra, **extra} if sol.extra else extra
        else:
            extra = sol.extra
        return NavState(
            t=t_out + t_shift, mode=mode, filter=self.filter_name, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_enu_mps=[ve, vn, vu], speed_mps=spd, heading_deg=(psi * RAD_TO_DEG) % 360.0,
            roll_deg=sol.roll_rad * RAD_TO_DEG, pitch_deg=sol.pitch_rad * RAD_TO_DEG, distance_m=max(distance, 0.0),
            std=NavStd(position_m=sol.pos_std_m, velocity_mps=sol.vel_std_mps,
                       heading_deg=sol.heading_std_rad * RAD_TO_DEG),
            biases=NavBiases(accel_mps2=list(ba), gyro_radps=list(bg)),
            t_fused=t_f + t_shift, extra=extra or None,
        )

    def _biases_body(self, a3: list[float], g3: list[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        key = (a3, g3)
        if key != self._bias_key:  # biases change only at updates: rotate once per change
            C = self._C  # vehicle -> body is C^T
            self._bias_key = key
            self._bias_body = (
                tuple(C[0][i] * a3[0] + C[1][i] * a3[1] + C[2][i] * a3[2] for i in range(3)),
                tuple(C[0][i] * g3[0] + C[1][i] * g3[1] + C[2][i] * g3[2] for i in range(3)))
        return self._bias_body

    def aligning_state(self, t_f: float, t_out: float, mode: str, meas: Any, admitted: bool,
                       roll_pitch_rad: tuple[float, float] | None, t_shift: float = 0.0) -> NavState:
        """Before the filter runs: the admitted GNSS fix (if any), level if known, no heading."""
        lat = lon = alt = None
        vel = [0.0, 0.0, 0.0]
        pos_std = 1e6
        if meas is not None and admitted:
            lat, lon, alt = meas.lat_deg, meas.lon_deg, meas.alt_m
            pos_std = float(meas.pos_std_enu_m[0])
            if meas.vel_enu_mps is not None:
                vel = [float(meas.vel_enu_mps[0]), float(meas.vel_enu_mps[1]), 0.0]
        return NavState(
            t=t_out + t_shift, mode=mode, filter=self.filter_name, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_enu_mps=vel, speed_mps=math.hypot(vel[0], vel[1]),
            heading_deg=None, roll_deg=roll_pitch_rad[0] * RAD_TO_DEG if roll_pitch_rad else None,
            pitch_deg=roll_pitch_rad[1] * RAD_TO_DEG if roll_pitch_rad else None, distance_m=0.0,
            std=NavStd(position_m=pos_std, velocity_mps=10.0, heading_deg=180.0), t_fused=t_f + t_shift,
        )
