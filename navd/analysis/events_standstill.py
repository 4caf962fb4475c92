"""Door and passenger events: short disturbances of the car at standstill (navd.analysis.events).

The 5 Hz low-passed accel/gyro at standstill is compared with the quiet standstill level it
learns (mean and noise std); a disturbance above ``[events] disturbance_factor`` noise stds
(never below the absolute minimum a door or a person causes) that is sharp and short
(<= ``door_max_s``) is a door, a longer rocking one passenger movement.  One job: the state of
the disturbance being followed; the detector owns the windows and the event queue.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from navd.config import EventsConfig
from navd.model.samples import Event

FloatArray = NDArray[np.float64]


@dataclass
class Disturbance:
    """A standstill disturbance being followed (times [s], peak in noise stds)."""

    t_start: float
    t_peak: float
    t_last: float  # last time above the release level
    peak: float  # in noise stds
    tilt_before: FloatArray
    n: int = 0
    sum_sq: float = 0.0


class StandstillDisturbances:
    """Follows disturbances window by window; ``update`` returns the door/passenger events it closed."""

    def __init__(self, cfg: EventsConfig, rate_hz: Callable[[], float], speed_at: Callable[[float], float | None],
                 near_engine_change: Callable[[float, float], bool]) -> None:
        self.cfg = cfg
        self.rate_hz = rate_hz  # the detector's current IMU rate estimate [Hz]
        self.speed_at = speed_at  # GNSS speed [m/s] at a time, None when unknown
        self.near_engine_change = near_engine_change
        self._dist: Disturbance | None = None
        self._still_since: float | None = None
        self._baseline: FloatArray | None = None  # (6,) quiet standstill accel+gyro level
        self._sigma: FloatArray | None = None  # (2,) accel, gyro noise std

    @property
    def current(self) -> Disturbance | None:
        return self._dist

    def reset(self) -> None:
        """A gap in the stream: forget the disturbance and the standstill being followed."""
        self._dist = None
        self._still_since = None

    def close_open(self, final: bool) -> list[Event]:
        """End of the stream: the disturbance still being followed, if any, as an event."""
        d, self._dist = self._dist, None
        return self._close_disturbance(d, final=final) if d is not None else []

    def update(self, t: FloatArray, a5: FloatArray, g5: FloatArray, sel: NDArray[np.bool_], still: bool,
               t0: float) -> list[Event]:
        """One analysed window (samples ``sel`` of ``t``, 5 Hz low-passed accel/gyro): the events it closed."""
        cfg = self.cfg
        out: list[Event] = []
        idx = np.flatnonzero(sel)
        if not still:
            self._dist = None  # the car moved: not a standstill disturbance
            self._still_since = None
            return out
        if self._still_since is None:
            self._still_since = t0
        if self._baseline is None or self._sigma is None:
            self._learn(a5[idx], g5[idx], first=True)
            return out
        sa, sg = self._sigma
        k = cfg.disturbance_factor
        # thresholds: k noise stds, but never below the absolute minimum a door or person causes
        thr_a = max(k * sa, cfg.disturbance_accel_min_mps2)
        thr_g = max(k * sg, math.radians(cfg.disturbance_gyro_min_degps))
        release = 0.5
        steady_n = max(4, int(0.5 * self.rate_hz()))
        armed = t0 - self._still_since >= cfg.standstill_before_s
        for i in idx:
            base_a, base_g = self._baseline[:3], self._baseline[3:]
            s = max(float(np.linalg.norm(a5[i] - base_a)) / thr_a, float(np.linalg.norm(g5[i] - base_g)) / thr_g)
            d = self._dist
            if d is None:
                if s > 1.0 and armed:
                    self._dist = Disturbance(float(t[i]), float(t[i]), float(t[i]), s, base_a.copy())
                continue
            if s > d.peak:
                d.peak, d.t_peak = s, float(t[i])
            if s > release:
                d.t_last = float(t[i])
            back = s <= release and t[i] - d.t_last > 0.3
            # or settled at a new level (the car sits differently after someone got in)
            j0 = i - steady_n + 1
            steady = False
            if j0 >= 0 and t[i] - d.t_start > 0.5:
                w_a, w_g = a5[j0 : i + 1], g5[j0 : i + 1]
                steady = (float(np.linalg.norm(w_a.std(axis=0))) < 1.5 * sa
                          and float(np.linalg.norm(w_g.std(axis=0))) < 1.5 * sg)
            if back or steady:
                t_end = d.t_last if back else float(t[j0])
                d.t_last = min(d.t_last, t_end) if steady and not back else d.t_last
                after = a5[i - steady_n + 1 : i + 1] if j0 >= 0 else a5[i : i + 1]
                out += self._close_disturbance(d, final=False, after=after)
                self._dist = None
                if steady and not back:  # re-learn the level the car settled at
                    self._baseline = np.concatenate([a5[j0 : i + 1].mean(axis=0), g5[j0 : i + 1].mean(axis=0)])
        if self._dist is None:
            w_a, w_g = a5[idx], g5[idx]
            sc = np.maximum(np.linalg.norm(w_a - self._baseline[:3], axis=1) / thr_a,
                            np.linalg.norm(w_g - self._baseline[3:], axis=1) / thr_g)
            if float(sc.max()) < release:
                self._learn(w_a, w_g, first=False)
        return out

    def _learn(self, aw: FloatArray, gw: FloatArray, first: bool) -> None:
        lvl = np.concatenate([aw.mean(axis=0), gw.mean(axis=0)])
        # noise of the 5 Hz low-passed signal: floors keep a perfectly quiet (simulated) sensor sane
        sd = np.array([max(float(np.linalg.norm(aw.std(axis=0))), 2e-3), max(float(np.linalg.norm(gw.std(axis=0))), 2e-4)])
        if first or self._baseline is None or self._sigma is None:
            self._baseline, self._sigma = lvl, sd
        else:
            self._baseline = 0.7 * self._baseline + 0.3 * lvl
            self._sigma = 0.9 * self._sigma + 0.1 * sd

    def _close_disturbance(self, d: Disturbance, final: bool, after: FloatArray | None = None) -> list[Event]:
        cfg = self.cfg
        dur = max(d.t_last - d.t_start, 1.0 / max(self.rate_hz(), 1.0))
        if dur > cfg.disturbance_max_s or self.near_engine_change(d.t_start, d.t_last):
            return []
        rise = d.t_peak - d.t_start
        strength = 1.0 - math.exp(-(d.peak - 1.0) * 1.5)
        tilt = 0.0
        if after is not None and after.shape[0] > 3:
            a0, a1 = d.tilt_before, after.mean(axis=0)
            c = float(a0 @ a1 / max(np.linalg.norm(a0) * np.linalg.norm(a1), 1e-12))
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, c))))
        if tilt > cfg.disturbance_max_tilt_deg:
            return []
        sp = self.speed_at(d.t_last + 1.0)
        if sp is not None and sp >= cfg.standstill_speed_mps:
            return []  # it was the car starting to move
        data = {"duration_s": float(dur), "peak_over_threshold": float(d.peak), "rise_s": float(rise),
                "tilt_change_deg": float(tilt)}
        if dur <= cfg.door_max_s and rise <= 0.25:
            conf = strength * (1.0 if rise <= 0.1 else 0.75)
            return [Event(t=d.t_start, kind="vehicle.door", detail="door open/close (short sharp jolt at standstill)",
                          confidence=float(np.clip(conf, 0.05, 1.0)), data=data)]
        conf = strength * (0.6 + 0.4 * min(1.0, dur / 1.5))
        return [Event(t=d.t_start, kind="vehicle.passenger", detail="passenger movement (rocking at standstill)",
                      confidence=float(np.clip(conf, 0.05, 1.0)), data=data)]
