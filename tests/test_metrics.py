"""Outage metrics, outage planning and the baseline filter on synthetic trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navd.analysis import metrics
from navd.analysis.metrics import EnuOrigin, Track, score_window, summarize
from navd.estimation.base import FilterSetup, GnssMeasurement, ImuStep, InitialState, create_filter
from navd.estimation.filters.baseline import BaselineParams
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.study import outages


def circle_reference(t: np.ndarray, radius_m: float = 100.0, speed_mps: float = 10.0) -> Track:
    """A car on a circle, counter-clockwise seen from above, starting east of the centre."""
    w = speed_mps / radius_m
    en = np.stack([radius_m * np.cos(w * t), radius_m * np.sin(w * t)], -1)
    vel = np.stack([-speed_mps * np.sin(w * t), speed_mps * np.cos(w * t)], -1)
    hdg = np.degrees(np.arctan2(vel[:, 0], vel[:, 1])) % 360.0
    return Track(t, en, vel, heading_deg=hdg)


def test_enu_origin_matches_estimation_geo() -> None:
    o = EnuOrigin(40.0966, -105.1474, 1601.0)
    lf = LocalFrame(40.0966, -105.1474, 1601.0)
    lat, lon, alt = np.array([40.0975, 40.0950]), np.array([-105.1460, -105.1500]), np.array([1605.0, 1590.0])
    enu = o.to_enu(lat, lon, alt)
    for i in range(2):
        assert np.allclose(enu[i], lf.to_enu(lat[i], lon[i], alt[i]), atol=1e-6)
    # 0.001 deg of latitude is about 111 m north
    assert enu[0][1] == pytest.approx(0.0009 * 111_030, rel=0.01)


def test_perfect_solution_scores_zero() -> None:
    t = np.arange(0.0, 60.0, 0.02)
    ref_t = np.arange(0.0, 60.01, 0.25)
    ref = circle_reference(ref_t)
    sol = circle_reference(t)
    sol.pos_std_m = np.full(t.size, 0.1)
    sol.vel_std_mps = np.full(t.size, 0.1)
    m = score_window(sol, ref, 10.0, 40.0)
    # linear interpolation of a 100 m circle at 4 Hz cuts a 2.5 m chord: sagitta 2.5^2 / (8 r) = 7.8 mm
    assert m.pos_max_m is not None and 0.007 < m.pos_max_m < 0.0081
    assert m.vel_rmse_kmh is not None and m.vel_rmse_kmh < 0.01
    assert m.distance_m == pytest.approx(300.0, rel=0.01)
    assert m.heading_ref == "reference" and m.heading_rmse_deg is not None and m.heading_rmse_deg < 0.1
    assert m.sigma3_coverage == 1.0
    assert m.n_samples == pytest.approx(30.0 / 0.02, abs=2)


def test_known_offsets_give_known_errors() -> None:
    t = np.arange(0.0, 30.0, 0.1)
    ref = circle_reference(t)
    # position error growing linearly to 30 m east, velocity error 1 m/s north, heading 5 deg off
    sol = Track(
        t,
        ref.en_m + np.stack([t, 0 * t], -1),
        ref.vel_en_mps + np.array([0.0, 1.0]),
        pos_std_m=np.full(t.size, 5.0),
        vel_std_mps=np.full(t.size, 1.0),
        heading_deg=(ref.heading_deg + 5.0) % 360.0,
    )
    m = score_window(sol, ref, 0.0, 29.95)
    assert m.pos_max_m == pytest.approx(29.9, abs=1e-6)
    assert m.pos_end_m == pytest.approx(29.9, abs=1e-6)
    assert m.pos_rmse_m == pytest.approx(math.sqrt(np.mean(t**2)), rel=1e-6)
    assert m.vel_rmse_mps == pytest.approx(1.0, abs=1e-9)
    assert m.vel_rmse_kmh == pytest.approx(3.6, abs=1e-9)
    assert m.vel_max_kmh == pytest.approx(3.6, abs=1e-9)
    assert m.heading_rmse_deg == pytest.approx(5.0, abs=1e-6)
    assert m.drift_pct == pytest.approx(100 * 29.9 / (10.0 * 29.9), rel=0.01)
    # inside 3 sigma (15 m) for t <= 15 s: about half the samples; velocity error = 1 sigma: all inside
    assert m.sigma3_coverage == pytest.approx(151 / 300, abs=0.01)
    assert m.sigma3_coverage_vel == 1.0


def test_heading_falls_back_to_course_and_wraps() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    vel = np.tile([0.0, 10.0], (t.size, 1))  # due north: course 0 deg
    ref = Track(t, np.stack([0 * t, 10 * t], -1), vel)  # no reference heading
    sol = Track(t, ref.en_m, vel, heading_deg=np.full(t.size, 358.0))
    m = score_window(sol, ref, 0.0, 10.0)
    assert m.heading_ref == "course"
    assert m.heading_rmse_deg == pytest.approx(2.0, abs=1e-9)  # 358 vs 0 is 2 deg, not 358


def test_standstill_has_no_drift_rate_and_no_course() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    ref = Track(t, np.zeros((t.size, 2)), np.zeros((t.size, 2)))
    sol = Track(t, np.ones((t.size, 2)), np.zeros((t.size, 2)), heading_deg=np.zeros(t.size))
    m = score_window(sol, ref, 0.0, 10.0)
    assert m.drift_pct is None
    assert m.heading_ref is None and m.heading_rmse_deg is None
    assert m.pos_max_m == pytest.approx(math.sqrt(2))
    assert m.sigma3_coverage is None  # the solution has no sigma


def test_reference_gaps_are_not_interpolated() -> None:
    ref_t = np.concatenate([np.arange(0.0, 10.0, 0.25), np.arange(20.0, 30.0, 0.25)])
    ref = Track(ref_t, np.zeros((ref_t.size, 2)), np.zeros((ref_t.size, 2)))
    t = np.arange(0.0, 30.0, 0.5)
    _, valid = metrics.interpolate(ref, t)
    assert not valid[(t > 10.0) & (t < 20.0)].any()
    assert valid[t < 9.7].all()
    m = score_window(Track(t, np.zeros((t.size, 2)), np.zeros((t.size, 2))), ref, 11.0, 19.0)
    assert m.n_samples == 0 and m.pos_max_m is None


def test_summarize_is_rms_of_per_outage_values() -> None:
    cases = [{"vel_rmse_kmh": 3.0, "pos_max_m": 3.0, "pos_end_m": 1.0}, {"vel_rmse_kmh": 4.0, "pos_max_m": 4.0, "pos_end_m": 2.0}]
    s = summarize(cases)
    assert s["n_outages"] == 2
    assert s["vel_rmse_kmh"] == pytest.approx(math.sqrt(12.5))
    assert s["pos_max_m_rms"] == pytest.approx(math.sqrt(12.5))
    assert s["pos_max_m"] == 4.0
    assert s["pos_end_m_median"] == 1.5
    assert s["drift_pct_median"] is None


# --------------------------------------------------------------------------- outage planning


def test_kfgins_starts_every_60_s_after_convergence() -> None:
    starts = outages.kfgins_starts(100.0, 549.0, 60.0)
    assert starts == [100.0, 160.0, 220.0, 280.0, 340.0, 400.0, 460.0]
    assert outages.kfgins_starts(100.0, 549.0, 10.0)[-1] == 520.0


def test_plan_auto_on_a_drive_like_the_bundled_one() -> None:
    # navigation from 38 s, data to 549 s
    plan = outages.plan(0.0, 549.0, 38.0, lengths_s=(10.0, 60.0))
    kf = [o for o in plan if o.group == "kf-gins"]
    sl = [o for o in plan if o.group == "sliding"]
    assert min(o.start_s for o in kf) == 100.0  # 38 + 60 rounded up to 10 s
    assert {o.length_s for o in kf} == {10.0, 60.0}
    assert all(o.end_s <= 549.0 for o in plan)
    assert [o.start_s for o in sl] == [43.0, 44.0, 48.0, 53.0, 58.0, 59.0]
    assert all(o.length_s == 60.0 for o in sl)


def test_plan_custom_starts_relative_to_recording_start() -> None:
    plan = outages.plan(1000.0, 1549.0, None, lengths_s=(30.0,), starts_rel_s=[120.0, 530.0])
    assert plan == [outages.Outage(1120.0, 1150.0, "custom")]  # 530 + 30 does not fit


def test_parse_starts() -> None:
    assert outages.parse_starts("auto") is None
    assert outages.parse_starts("120, 180.5") == [120.0, 180.5]
    with pytest.raises(ValueError):
        outages.parse_starts("soon")
    with pytest.raises(ValueError):
        outages.parse_starts("-5")


def test_motion_span() -> None:
    t = np.arange(0.0, 10.0, 1.0)
    assert outages.motion_span(t, np.array([0, 0, 2, 3, 0, 5, 0, 0, 0, 0.0])) == (2.0, 5.0)
    assert outages.motion_span(t, np.zeros(10)) is None


# --------------------------------------------------------------------------- baseline filter


def _setup() -> FilterSetup:
    return FilterSetup(rate_hz=50.0, seed=1, noise=ImuNoise(0.001, 0.001, 0.01, 0.001, 300.0, 300.0), origin=LocalFrame(),
                       params=BaselineParams())


def _fix(t: float, pos: list[float], vel: list[float] | None) -> GnssMeasurement:
    return GnssMeasurement(
        t=t, lat_deg=0.0, lon_deg=0.0, alt_m=0.0, pos_enu_m=np.array(pos, float), pos_std_enu_m=np.array([1.0, 1.0, 2.0]),
        vel_enu_mps=None if vel is None else np.array(vel, float), vel_std_mps=0.1, speed_mps=None, course_rad=None,
    )


def _step(t: float, dt: float) -> ImuStep:
    z = np.zeros(3)
    return ImuStep(t, dt, z, z, z, z, z, z)


def test_baseline_extrapolates_last_fix_with_constant_velocity() -> None:
    flt = create_filter("baseline", _setup())
    flt.initialize(InitialState(0.0, 0, 0, 0, 1.0, np.zeros(3), 1.0, np.zeros(3), 0.5, np.zeros(3), np.zeros(3), np.array([0, 0, -9.8])))
    flt.update_gnss(_fix(0.0, [0, 0, 0], [3.0, 4.0, 0.0]))
    for k in range(1, 501):  # 10 s of 50 Hz steps, no fixes
        flt.predict(_step(k * 0.02, 0.02))
    sol = flt.solution()
    assert sol.t == pytest.approx(10.0)
    assert sol.pos_enu_m[:2] == pytest.approx([30.0, 40.0], abs=1e-9)
    assert sol.vel_enu_mps[:2] == pytest.approx([3.0, 4.0])
    assert math.degrees(sol.heading_rad) == pytest.approx(math.degrees(math.atan2(3, 4)))
    # sigma grows as 0.5 a t^2 dominates: 0.5 * 0.5 * 100 = 25 m
    assert 25.0 < sol.pos_std_m < 26.0
    # a new fix snaps it back
    flt.update_gnss(_fix(10.0, [31.0, 39.0, 0.0], [0.0, 5.0, 0.0]))
    s2 = flt.solution()
    assert s2.pos_enu_m[:2] == pytest.approx([31.0, 39.0]) and s2.pos_std_m == pytest.approx(1.0)


def test_baseline_differences_positions_without_receiver_velocity() -> None:
    flt = create_filter("baseline", _setup())
    flt.initialize(InitialState(0.0, 0, 0, 0, 1.0, np.zeros(3), 1.0, np.zeros(3), 0.5, np.zeros(3), np.zeros(3), np.array([0, 0, -9.8])))
    flt.update_gnss(_fix(0.0, [0, 0, 0], None))
    for k in range(1, 51):
        flt.predict(_step(k * 0.02, 0.02))
    flt.update_gnss(_fix(1.0, [2.0, 0.0, 0.0], None))
    assert flt.solution().vel_enu_mps[:2] == pytest.approx([2.0, 0.0])
    c = flt.copy()
    c.predict(_step(2.0, 1.0))
    assert c.solution().pos_enu_m[0] == pytest.approx(4.0)
    assert flt.solution().pos_enu_m[0] == pytest.approx(2.0)  # the copy is independent


def test_reference_stats_of_a_circle_with_a_stop() -> None:
    t = np.arange(0.0, 40.0, 0.25)
    ref = circle_reference(t)  # 10 m/s on a 100 m circle: 0.1 rad/s = 5.73 deg/s
    still = t >= 30.0
    ref.vel_en_mps[still] = 0.0
    ref.en_m[still] = ref.en_m[np.argmax(still) - 1]
    s = metrics.reference_stats(ref, 0.0, 40.0)
    assert s["distance_m"] == pytest.approx(10.0 * 29.75, rel=0.01)
    assert s["turn_deg"] == pytest.approx(math.degrees(0.1 * 29.75), rel=0.01)
    assert s["stopped_s"] == pytest.approx(9.75, abs=0.01)
