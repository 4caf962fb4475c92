"""The filter interface every navd estimation filter implements, and the registry.

Contract (read this before writing a filter)
============================================

Frames and units
----------------
* ``vehicle`` frame: forward-right-down (FRD).  The engine rotates every IMU
  sample from the IMU's body frame into the vehicle frame with the configured
  mounting rotation (``[imu] mounting_rpy_deg``) *before* a filter sees it, so
  filters only ever see vehicle-frame specific force and angular rate.
* Navigation frame: local ENU (east, north, up) tangent plane anchored at
  ``FilterSetup.origin`` (the first admitted GNSS fix; see
  :class:`navd.estimation.geo.LocalFrame`).  Positions are metres in that frame.
* Heading: clockwise from north, radians (psi); yaw rate about the vehicle
  *down* axis is the heading rate on a level road.
* SI inside (m, m/s, m/s^2, rad, rad/s, s).

Life cycle (driven by :mod:`navd.estimation.engine.engine`, always in sensor-time order)
------------------------------------------------------------------------
1. ``flt = create_filter(name, setup)`` where ``setup`` is a :class:`FilterSetup`
   (rate, seed, SI noise, origin, the filter's own frozen parameter object as
   ``setup.params``, lever arm).  The config layer builds ``params``
   (``navd.config.filter_params(config, name)``); a filter reads only it and
   never sees the Config.
2. ``flt.initialize(init)`` once, with an :class:`InitialState` from the
   alignment (roll/pitch from gravity, heading if known, biases learnt at
   standstill, position/velocity from the first admitted GNSS fix).
3. Repeatedly, in time order:

   * ``flt.predict(step)`` with an :class:`ImuStep` covering ``(t - dt, t]``.
     Steps are on the filter-rate grid (default 50 Hz); when a GNSS fix falls
     inside a grid interval the engine splits that interval, so the step ends
     exactly at the fix time and the remainder follows as a short step.
   * ``flt.update_gnss(meas)`` with a :class:`GnssMeasurement` at ``meas.t ==``
     the time of the last step.  Returns a list of :class:`UpdateResult` (one
     per fused group, e.g. ``"gnss.pos"`` and ``"gnss.vel"``).
   * ``flt.update_speed(meas)`` (wheel / odometer forward speed),
     ``flt.update_zero_velocity(t, std_mps)``, ``flt.update_zero_rate(t,
     std_radps)`` (zero heading rate while stopped; learns the gyro bias).
   * ``flt.set_stationary(t, flag)``: the engine's standstill decision (hold
     position and heading while stopped; the engine then sends ZVU/ZIHR
     updates and does not fuse GNSS position, so position drift is 0).
   * ``flt.reset_heading(t, heading_rad, std_rad)`` (heading from GNSS course
     or the magnetometer, at alignment), ``flt.reset_to_gnss(meas)`` (after
     sustained rejection or a glitch jump: position and velocity are set to the
     fix and their covariance re-initialised; biases kept).

4. ``flt.solution()`` -> :class:`NavSolution` at the time of the last step.

Every update returns an :class:`UpdateResult` with ``accepted`` and the
``test_ratio`` = max_i innov_i^2 / (gate^2 * S_ii) (PX4 convention: > 1 means
rejected).  A filter must never emit NaN: when its covariance stops being
positive definite it repairs itself (symmetrise, jitter, or re-initialise) and
reports that through :meth:`NavFilter.pop_events` as ``("filter.reset",
detail)`` tuples, which the engine turns into Events.

Determinism: a filter may use randomness only from ``np.random.default_rng(
setup.seed)`` created in its constructor; the same calls give bit-identical
results.  ``copy()`` returns an independent deep copy (the output predictor and
what-if replays may propagate a copy without touching the original).

Purity: modules in ``navd.estimation`` import numpy (and the standard library's
math/dataclasses/typing) only; no I/O, clock, asyncio, serial, zenoh or mcap.

Registration
------------
:mod:`navd.estimation.filters.registry` is the one list of filter names
(``FILTER_MODULES``: name -> module that registers it on first use).  A filter
module calls ``register_filter(name, factory, params_type)`` at import time;
``params_type`` is its :class:`FilterParams` subclass.
"""

from __future__ import annotations

import copy as _copy
import math
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from navd.estimation.filters.registry import (
    FILTER_MODULES,
    create_filter,
    filter_names,
    filter_params_type,
    register_filter,
)
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.constants import STANDARD_GRAVITY_MPS2
from navd.model.fast_init import fast_frozen_init

__all__ = [
    "FILTER_MODULES",
    "FilterParams",
    "FilterSetup",
    "GnssMeasurement",
    "ImuStep",
    "InitialState",
    "NavFilter",
    "NavSolution",
    "SpeedMeasurement",
    "UpdateResult",
    "create_filter",
    "filter_names",
    "filter_params_type",
    "gate_test",
    "register_filter",
]


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ImuStep:
    """IMU integrated over one filter step ``(t - dt, t]``, vehicle frame (FRD).

    ``f_mps2``/``w_radps`` are the mean specific force / angular rate over the
    step (= ``dv / dt``, ``dtheta / dt``); ``dv_mps``/``dtheta_rad`` the
    increments; ``*_prev`` the previous step's increments (for coning and
    sculling corrections in 3-D strapdown filters; zeros for the first step).
    ``mag_ut`` is the last magnetometer sample in the step (vehicle frame) or None.
    """

    t: float
    dt: float
    f_mps2: np.ndarray
    w_radps: np.ndarray
    dv_mps: np.ndarray
    dtheta_rad: np.ndarray
    dv_prev_mps: np.ndarray
    dtheta_prev_rad: np.ndarray
    mag_ut: np.ndarray | None = None


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class GnssMeasurement:
    """A GNSS fix prepared by the engine (noise already floored/capped, std 0/NaN rejected).

    ``pos_enu_m`` is the antenna position in the filter's local ENU frame;
    the geodetic fields are kept for filters working in lat/lon.  Velocity
    components that the receiver did not give are NaN (``vel_enu_mps[2]`` is
    NaN when there is no vertical velocity); ``vel_enu_mps`` is None when the
    fix has no velocity at all.  ``gate_sigma`` is the innovation gate in sigma.
    """

    t: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    pos_enu_m: np.ndarray
    pos_std_enu_m: np.ndarray
    vel_enu_mps: np.ndarray | None
    vel_std_mps: float
    speed_mps: float | None
    course_rad: float | None
    gate_sigma: float = 5.0


@dataclass(frozen=True, slots=True)
class SpeedMeasurement:
    """Forward speed along the vehicle x axis (wheel speed / odometer), m/s."""

    t: float
    speed_mps: float
    std_mps: float
    gate_sigma: float = 5.0


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """Outcome of one measurement update.

    ``test_ratio``: max_i innov_i^2 / (gate^2 S_ii) (> 1 rejected); ``nis``:
    innovation' S^-1 innovation (chi-square with ``dof`` degrees of freedom
    when the filter is consistent).
    """

    kind: str
    accepted: bool
    test_ratio: float
    nis: float = 0.0
    dof: int = 0
    innovation: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class InitialState:
    """What the alignment and the first admitted fix know; std in the same units."""

    t: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    heading_std_rad: float
    pos_enu_m: np.ndarray
    pos_std_m: float
    vel_enu_mps: np.ndarray
    vel_std_mps: float
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    static_f_mps2: np.ndarray  # mean vehicle-frame specific force at standstill (gravity + bias)
    gyro_bias_std_radps: float | None = None  # a saved gyro_bias_radps: its std (the filter adds its bias
    # instability); None: the filter's own start std
    gyro_bias_meas_std_radps: float | None = None  # gyro_bias_radps measured at a standstill: the error of
    # that mean (window noise, the Earth rate it holds); the filter starts no tighter than this


@dataclass(slots=True)
class NavSolution:
    """A filter's navigation solution at time ``t``.

    ``lat/lon/alt`` may be None: the engine then converts ``pos_enu_m`` with
    the setup's origin.  Biases are in the vehicle frame (the engine rotates
    them back to the body frame for NavState).  ``distance_m`` None: the
    engine integrates horizontal speed.  ``extra``: filter-specific scalars.
    """

    t: float
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    pos_std_m: float
    vel_std_mps: float
    heading_std_rad: float
    accel_bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_bias_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    distance_m: float | None = None
    extra: dict[str, float] = field(default_factory=dict)
    # pitch of the frame the IMU steps arrive in (the engine's mounted frame), when it differs from the
    # published vehicle pitch (a filter that estimates a residual mounting pitch): the output predictor
    # removes gravity from that frame's forward specific force with it (None: pitch_rad)
    body_pitch_rad: float | None = None


class FilterParams:
    """Base of every filter's frozen parameter dataclass (SI units; built by the config layer)."""

    __slots__ = ()


P = TypeVar("P", bound=FilterParams)


@dataclass(frozen=True)
class FilterSetup:
    """Everything a filter factory gets.

    ``params`` is the filter's own frozen parameter object (a :class:`FilterParams`
    subclass, ``navd.config.filter_params`` builds it); a filter reads it with
    :meth:`params_as`, which fails when it is missing or of another filter.
    ``noise`` is already in SI (:mod:`navd.estimation.noise`).
    """

    rate_hz: float
    seed: int
    noise: ImuNoise
    origin: LocalFrame
    params: FilterParams | None = None
    lever_arm_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity_mps2: float = STANDARD_GRAVITY_MPS2

    def params_as(self, cls: type[P]) -> P:
        """``params`` as ``cls``; TypeError when it is missing or another filter's."""
        if not isinstance(self.params, cls):
            got = type(self.params).__name__
            raise TypeError(f"this filter needs FilterSetup.params of type {cls.__name__}, got {got}")
        return self.params


class NavFilter:
    """Base class of all filters (see the module docstring for the contract)."""

    name: str = "abstract"

    def __init__(self, setup: FilterSetup) -> None:
        self.setup = setup
        self.stationary = False
        self._events: list[tuple[str, str]] = []

    # --- life cycle ---------------------------------------------------------
    def initialize(self, init: InitialState) -> None:
        raise NotImplementedError

    def predict(self, step: ImuStep) -> None:
        raise NotImplementedError

    # --- measurements -------------------------------------------------------
    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        raise NotImplementedError

    def update_speed(self, meas: SpeedMeasurement) -> UpdateResult:
        return UpdateResult("wheel.speed", False, 0.0)

    def update_zero_velocity(self, t: float, std_mps: float) -> UpdateResult:
        return UpdateResult("zvu.velocity", False, 0.0)

    def update_zero_rate(self, t: float, std_radps: float) -> UpdateResult:
        return UpdateResult("zvu.rate", False, 0.0)

    def set_stationary(self, t: float, stationary: bool) -> None:
        """The engine's standstill decision (ZVU mode).  While stationary a filter holds
        position and heading (no integration of residual velocity / gyro noise)."""
        self.stationary = stationary

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        raise NotImplementedError

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        raise NotImplementedError

    def shift_time_offset(self, delta_s: float) -> None:
        """The engine applies ``delta_s`` more IMU-to-GNSS time offset to the fixes from now on (a filter
        that estimates the rest of the offset keeps its total); no-op for the others."""

    def time_offset_residual_s(self) -> float:
        """The filter's own estimate of the time offset beyond the engine's (s): its states are on the IMU
        timeline plus the applied offset plus this (0 for filters that do not estimate it)."""
        return 0.0

    # --- outputs ------------------------------------------------------------
    def solution(self) -> NavSolution:
        raise NotImplementedError

    def copy(self) -> NavFilter:
        return _copy.deepcopy(self)

    def pop_events(self) -> list[tuple[str, str]]:
        ev, self._events = self._events, []
        return ev

    def _event(self, kind: str, detail: str) -> None:
        self._events.append((kind, detail))


def gate_test(kind: str, innov: np.ndarray, S: np.ndarray, gate_sigma: float) -> UpdateResult:
    """Innovation test ratio and NIS for one measurement group (accepted if ratio <= 1)."""
    d = np.diag(S)
    if not np.all(np.isfinite(innov)) or not np.all(np.isfinite(S)) or np.any(d <= 0):
        return UpdateResult(kind, False, math.inf, math.inf, len(innov), tuple(float(v) for v in innov))
    ratio = float(np.max(innov**2 / (gate_sigma**2 * d)))
    try:
        nis = float(innov @ np.linalg.solve(S, innov))
    except np.linalg.LinAlgError:
        nis = math.inf
    return UpdateResult(kind, ratio <= 1.0, ratio, nis, len(innov), tuple(float(v) for v in innov))
