"""Warm-up, levelling and the attitude KF: everything the engine knows before (and beside) the filter.

* Warm-up: frame statistics of the static signal; done when the mean specific
  force of consecutive frames stops drifting (the MotionNode needs 10-20 min).
* Levelling: roll/pitch and the gyro bias from a quiet ``static_window_s``
  (or from the mean while moving if no standstill comes).
* The attitude KF runs at ~10 Hz on accumulated increments, with a gravity
  update per GNSS interval (along-track and centripetal terms removed).
* The initial heading: magnetometer at standstill or the GNSS course.
* The IMU's axis-aligned mounting when ``[imu] mounting_rpy_deg`` gives none
  (:mod:`navd.estimation.calibration.mount_search`): down at levelling, forward
  from the GNSS intervals; the filter starts only once both are known.  On a
  change the aligner rotates its own state; the engine re-rotates its buffers.

The per-step work runs on python floats (this is called at the filter rate).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from navd.estimation.alignment import AttitudeKF, WindowStats, level_from_gravity, mag_heading
from navd.estimation.base import GnssMeasurement
from navd.estimation.calibration.mount_search import MountSearch
from navd.estimation.engine.outbox import Outbox
from navd.estimation.geo import wrap_pi
from navd.estimation.noise import ImuNoise
from navd.model.constants import RAD_TO_DEG, STANDARD_GRAVITY_MPS2

Vec = tuple[float, float, float]


class Aligner:
    def __init__(self, al: Any, rate_hz: float, noise: ImuNoise, outbox: Outbox,
                 mount: MountSearch | None = None) -> None:
        self.al = al
        self.mount = mount if mount is not None else MountSearch([0.0, 0.0, 0.0])
        self.dt = 1.0 / rate_hz
        self.out = outbox
        n_static = max(2, int(round(al.static_window_s * rate_hz)))
        self.static = WindowStats(n_static)
        self.leveled = False
        self.warm_done = not al.warmup_detect
        self._wframe = [0.0, 0.0, 0.0, 0.0]  # sum f_x, f_y, f_z, n of the current static frame
        self._wprev: list[float] | None = None
        self.roll = 0.0
        self.pitch = 0.0
        self.gyro_bias = np.zeros(3)
        # std of the standstill window's mean rate from the sensor's white noise (0: no standstill mean)
        self.gyro_bias_noise_std = 0.0
        self._gyro_density = float(noise.gyro_density)
        self._gbz = 0.0
        self.static_f = np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2])
        self.att = AttitudeKF(noise.gyro_density, al.attitude_r_mps2, al.attitude_q_reduction,
                              al.attitude_gain_rule_mps)
        self._gacc = [0.0] * 5  # sum f_x dt, f_y dt, f_z dt, w_z dt, dt since the last GNSS epoch
        self._gprev: GnssMeasurement | None = None
        self._att_acc = [0.0] * 7
        self._att_n = 0
        self._att_every = max(1, int(round(rate_hz / 10.0)))
        self.speed_hist: deque[tuple[float, float]] = deque()
        self.speed = 0.0  # m/s: the filter's, else the latest GNSS speed
        self.yaw_rate = 0.0  # rad/s, bias-corrected
        self.heading: tuple[float, float] | None = None  # (rad, std) before the filter starts

    # ------------------------------------------------------------------ per step
    def level_step(self, t: float, ft: Vec, wt: Vec, t_first_imu: float | None) -> None:
        """Yaw rate, and the static coarse alignment until levelled."""
        self.yaw_rate = wt[2] - self._gbz
        if not self.leveled:
            self.static.push(ft + wt)
            self._try_level(t, t_first_imu)

    def warmup_step(self, t: float, f: Vec, static: bool) -> None:
        """Frame statistics of the static signal (see the module docstring)."""
        if self.warm_done:
            return
        w = self._wframe
        if not static:  # frames must be static: start over
            self._wframe, self._wprev = [0.0, 0.0, 0.0, 0.0], None
            return
        w[0] += f[0]
        w[1] += f[1]
        w[2] += f[2]
        w[3] += 1.0
        if w[3] * self.dt < self.al.warmup_frame_s:
            return
        mean = [w[0] / w[3], w[1] / w[3], w[2] / w[3]]
        self._wframe = [0.0, 0.0, 0.0, 0.0]
        prev, self._wprev = self._wprev, mean
        if prev is None:
            return
        drift = max(abs(a - b) for a, b in zip(mean, prev, strict=True))
        if drift < self.al.warmup_drift_max_mps2:
            self.warm_done = True
            self.out.event(t, "warmup.done", f"accelerometer frame means settled (drift {drift * 1000:.2f} mm/s^2 "
                           f"per {self.al.warmup_frame_s:.0f} s frame)", {"drift_mps2": drift})

    def attitude_step(self, t: float, dt: float, ft: Vec, wt: Vec, stationary: bool) -> None:
        """Accumulate the GNSS-interval sums; run the attitude KF every ``_att_every`` steps."""
        ga = self._gacc
        ga[0] += ft[0] * dt
        ga[1] += ft[1] * dt
        ga[2] += ft[2] * dt
        ga[3] += wt[2] * dt
        ga[4] += dt
        if not self.leveled:
            return
        # the attitude KF runs at ~10 Hz on the accumulated increments (a car's attitude is slow)
        acc = self._att_acc
        acc[0] += ft[0] * dt
        acc[1] += ft[1] * dt
        acc[2] += ft[2] * dt
        acc[3] += wt[0] * dt
        acc[4] += wt[1] * dt
        acc[5] += wt[2] * dt
        acc[6] += dt
        self._att_n += 1
        if self._att_n >= self._att_every:
            T = acc[6]
            self.att.predict((acc[3] / T, acc[4] / T, acc[5] / T), T, stationary)
            ch = self._speed_change_1s(t, stationary)
            self.att.update((acc[0] / T, acc[1] / T, acc[2] / T), self.speed, self.yaw_rate, ch, stationary)
            self.roll, self.pitch = self.att.roll_pitch()
            self._att_acc = [0.0] * 7
            self._att_n = 0

    def observe_speed(self, t: float, speed: float) -> None:
        """The speed of the last second (filter solution, else GNSS) for the attitude KF's gain rule."""
        self.speed = speed
        self.speed_hist.append((t, speed))
        while self.speed_hist and self.speed_hist[0][0] < t - 1.0 - 1e-9:
            self.speed_hist.popleft()

    def _speed_change_1s(self, t: float, stationary: bool) -> float | None:
        if stationary:
            return 0.0
        if not self.speed_hist or t - self.speed_hist[0][0] < 0.5:
            return None
        return self.speed_hist[-1][1] - self.speed_hist[0][1]

    def _try_level(self, t: float, t_first_imu: float | None) -> None:
        if not self.static.full:
            return
        al = self.al
        std = self.static.std()
        quiet = bool(np.all(std[:3] < al.static_accel_std_max_mps2)) and bool(
            np.all(std[3:] < math.radians(al.static_gyro_std_max_degps)))
        started_long_ago = t_first_imu is not None and t - t_first_imu > 10.0 * al.static_window_s
        if not quiet and not started_long_ago:
            return
        m = self.static.mean()
        if not self.mount.down_known:
            v0 = self.mount.version
            D = self.mount.set_down(m[:3])
            if D is not None:
                m = np.concatenate((D @ m[:3], D @ m[3:]))
                self._gacc = [0.0] * 5  # this interval was summed in the old frame
                self._gprev = None
            self._mount_event(t, v0)
        self.static_f = m[:3]
        self.roll, self.pitch = level_from_gravity(m[:3])
        self.gyro_bias = m[3:] if quiet else np.zeros(3)
        # the gyro's white noise (ARW) averaged over the window; vibration, periodic, averages out faster
        self.gyro_bias_noise_std = self._gyro_density / math.sqrt(len(self.static.buf) * self.dt) if quiet else 0.0
        self._gbz = float(self.gyro_bias[2])
        self.att.init(self.roll, self.pitch, self.gyro_bias, math.radians(1.0 if quiet else 5.0))
        self.leveled = True
        self.out.event(t, "alignment.level",
                       f"roll {self.roll * RAD_TO_DEG:.2f} deg, pitch {self.pitch * RAD_TO_DEG:.2f} deg"
                       + ("" if quiet else " (no standstill found: levelled while moving)"),
                       {"roll_deg": self.roll * RAD_TO_DEG, "pitch_deg": self.pitch * RAD_TO_DEG, "static": quiet})

    # ------------------------------------------------------------------ mounting
    def _mount_event(self, t: float, version_before: int) -> None:
        ms = self.mount
        if ms.version == version_before:
            return
        if ms.known:
            kind = "mounting.found" if ms.searches == 0 else "mounting.re-searched"
            fine = (f"; the fit's residual yaw {ms.fine_yaw_deg:+.0f} deg (rough: the INS mounting states refine it)"
                    if ms.fine_yaw_deg is not None else "")
            self.out.event(t, kind, f"mounting found: {ms.describe()}{fine}", ms.diagnostics())
        elif ms.down_known:
            self.out.event(t, "mounting.down", f"IMU down axis from gravity: {ms.diagnostics()['imu_down_axis']}",
                           ms.diagnostics())

    def _rotate_frame(self, D: np.ndarray) -> None:
        """The vehicle frame changed by D (new <- old): carry the level, biases and sums over."""
        down = np.array((-math.sin(self.pitch), math.sin(self.roll) * math.cos(self.pitch),
                         math.cos(self.roll) * math.cos(self.pitch)))
        d = D @ down
        self.roll = math.atan2(float(d[1]), float(d[2]))
        self.pitch = math.atan2(-float(d[0]), math.hypot(float(d[1]), float(d[2])))
        self.gyro_bias = D @ self.gyro_bias
        self._gbz = float(self.gyro_bias[2])
        self.static_f = D @ self.static_f
        rs, _ = self.att.roll_pitch_std()
        self.att.init(self.roll, self.pitch, self.gyro_bias, max(rs, math.radians(2.0)))
        self._att_acc = [0.0] * 7
        self._att_n = 0
        self._gprev = None
        self.heading = None

    # ------------------------------------------------------------------ per GNSS epoch
    def gnss_attitude(self, meas: GnssMeasurement, stationary: bool) -> None:
        """Gravity update of the attitude KF over one GNSS interval: mean specific force minus
        the along-track acceleration (GNSS speed difference) and the centripetal term.  The same
        interval feeds the mounting search (and its check)."""
        prev, self._gprev = self._gprev, meas
        ga, self._gacc = self._gacc, [0.0] * 5
        if not self.leveled or prev is None or stationary:
            return
        T = ga[4]
        if not 0.5 <= meas.t - prev.t <= 2.0 or T <= 0.0 or abs(T - (meas.t - prev.t)) > 0.05:
            return
        if meas.speed_mps is None or prev.speed_mps is None:
            return
        ms = self.mount
        v0 = ms.version
        vu = None
        if meas.vel_enu_mps is not None and prev.vel_enu_mps is not None:
            u = 0.5 * (float(meas.vel_enu_mps[2]) + float(prev.vel_enu_mps[2]))
            vu = u if math.isfinite(u) else None
        D = ms.observe_interval(T, (ga[0] / T, ga[1] / T, ga[2] / T), ga[3] / T - float(self.gyro_bias[2]),
                                float(prev.speed_mps), float(meas.speed_mps), vu)
        if D is not None:
            self._rotate_frame(D)
        if ms.version != v0:
            self._mount_event(meas.t, v0)
            return
        if not self.al.gnss_aided_attitude or min(meas.speed_mps, prev.speed_mps) < 2.0:
            return
        v_mean = 0.5 * (meas.speed_mps + prev.speed_mps)
        a_along = (meas.speed_mps - prev.speed_mps) / T
        w_z = ga[3] / T - float(self.gyro_bias[2])
        f_grav = np.array([ga[0] / T - a_along, ga[1] / T - v_mean * w_z, ga[2] / T])
        s = self.al.gnss_aided_attitude_std_mps2
        self.att.update_gravity(f_grav, (s, 1.5 * s, 1.5 * s))
        self.roll, self.pitch = self.att.roll_pitch()

    def initial_heading(self, meas: GnssMeasurement, mag: Any, stationary: bool) -> tuple[float, float] | None:
        """(heading rad, std rad) once known: magnetometer at standstill, else the GNSS course.
        The GNSS course waits for the mounting (a wrong forward axis would start the filter 90 or
        180 deg off); at standstill the magnetometer may start it on the guessed forward axis (the
        engine restarts the filter if the first accelerations then choose another)."""
        if not self.mount.down_known:
            return None
        if self.heading is None:
            al = self.al
            src = al.heading_source
            spd = meas.speed_mps if meas.speed_mps is not None else 0.0
            if not self.mount.known and not (stationary and mag is not None and src in ("magnetometer", "auto")):
                return None
            if src in ("magnetometer", "auto") and mag is not None and stationary:
                self.heading = (wrap_pi(mag_heading(mag, self.roll, self.pitch,
                                                    math.radians(al.mag_declination_deg))),
                                math.radians(3.0))
            elif src in ("gnss", "auto") and spd > al.heading_min_speed_mps and meas.course_rad is not None:
                std = max(meas.vel_std_mps / spd, math.radians(al.heading_course_std_deg))
                self.heading = (meas.course_rad, std)
        return self.heading

    def diagnostics(self) -> dict[str, Any]:
        rs, ps = self.att.roll_pitch_std()
        return {"updates": self.att.updates, "skipped_gain_rule": self.att.skipped,
                "roll_std_deg": rs * RAD_TO_DEG, "pitch_std_deg": ps * RAD_TO_DEG, "mounting": self.mount.diagnostics()}
