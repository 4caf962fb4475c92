"""The engine: ordering, epochs, determinism, admission, gating, resets, modes, diagnostics."""

from __future__ import annotations

import dataclasses
import json
import math
import random

import numpy as np
import pytest

from navd.config import Config, from_dict
from navd.estimation.engine.engine import Engine
from navd.estimation.noise import ImuNoise
from navd.estimation.sim.drive import simulate_drive
from navd.model.samples import Event, GnssFix, ImuSample, NavState, WheelSpeed, encode

SHORT = ((10.0, 0.0, 0.0), (6.0, 1.5, 0.0), (20.0, 0.0, 0.0), (10.0, 0.0, 8.0), (15.0, 0.0, 0.0),
         (6.0, -1.5, 0.0), (6.0, 0.0, 0.0))


def _drive(seed: int = 1, **kw: object):  # type: ignore[no-untyped-def]
    return simulate_drive(seed, ImuNoise.from_config(Config().noise), profile=kw.pop("profile", SHORT), **kw)  # type: ignore[arg-type]


def _run_live(eng: Engine, samples: list[object]) -> list[NavState | Event]:
    out: list[NavState | Event] = []
    for s in samples:
        eng.push(s)  # type: ignore[arg-type]
        if isinstance(s, ImuSample):
            out += eng.advance_to(s.t)
    return out + eng.finish()


def _states(out: list[NavState | Event]) -> list[NavState]:
    return [o for o in out if isinstance(o, NavState)]


def _events(out: list[NavState | Event], kind: str | None = None) -> list[Event]:
    return [o for o in out if isinstance(o, Event) and (kind is None or o.kind == kind)]


def test_same_inputs_and_calls_give_bit_identical_outputs() -> None:
    samples = _drive(2).samples()[:6500]  # first 64 s: start, drive, turn
    cfg = from_dict({"pf": {"particles": 300}})
    for name in ("ekf", "ukf", "pf"):
        a = [encode(o) for o in _run_live(Engine(cfg, name), samples)]
        b = [encode(o) for o in _run_live(Engine(cfg, name), samples)]
        assert len(a) > 1000 and a == b


def test_arrival_order_within_the_horizon_does_not_change_the_fused_solution() -> None:
    samples = _drive(3).samples()
    rnd = random.Random(5)
    # GNSS arrives 0-0.25 s late, IMU in bursts: shuffle inside the 0.3 s horizon
    keyed = [(s.t + (rnd.uniform(0.0, 0.25) if isinstance(s, GnssFix) else rnd.uniform(0.0, 0.04)), i, s)
             for i, s in enumerate(samples)]
    keyed.sort(key=lambda x: (x[0], x[1]))
    eng_a, eng_b = Engine(Config(), "ekf"), Engine(Config(), "ekf")
    out_a = _run_live(eng_a, samples)
    out_b: list[NavState | Event] = []
    for t_arr, _, s in keyed:
        eng_b.push(s)  # type: ignore[arg-type]
        out_b += eng_b.advance_to(t_arr)
    out_b += eng_b.finish()
    sa, sb = _states(out_a), _states(out_b)
    assert [s.t_fused for s in sa] == [s.t_fused for s in sb]
    assert eng_b.counters["late_dropped"] <= 1 and eng_a.counters["gnss_accepted"] == eng_b.counters["gnss_accepted"]
    ea = [(e.t, e.kind) for e in _events(out_a)]
    assert ea == [(e.t, e.kind) for e in _events(out_b)]
    nav = [(a, b) for a, b in zip(sa, sb, strict=True) if a.lat_deg is not None]
    # only the output predictor's look-ahead (which IMU samples had arrived) may differ
    same = [(a, b) for a, b in nav if a.t == b.t]
    assert len(same) > 200
    d_same = max(abs(a.lat_deg - b.lat_deg) + abs(a.lon_deg - b.lon_deg) for a, b in same)  # type: ignore[operator]
    d_all = max(abs(a.lat_deg - b.lat_deg) + abs(a.lon_deg - b.lon_deg) for a, b in nav)  # type: ignore[operator]
    assert d_same < 2e-7 and d_all < 2e-5  # ~2 cm, ~2 m


def test_state_time_is_the_newest_imu_and_t_fused_the_horizon() -> None:
    drive = _drive(4)
    eng = Engine(Config(), "ekf")
    out = _run_live(eng, drive.samples())
    st = [s for s in _states(out) if s.mode == "navigating"]
    assert st
    lag = np.array([s.t - s.t_fused for s in st[:-40]])  # type: ignore[operator]
    assert np.allclose(lag, Config().engine.horizon_s, atol=0.011)
    # the output predictor carries the fused state forward: compare with the truth at t
    err_pred, err_fused = [], []
    for s in st:
        i, j = int(round(s.t * 100)), int(round(s.t_fused * 100))  # type: ignore[operator]
        e, n, _ = drive.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_m)  # type: ignore[arg-type]
        err_pred.append(math.hypot(e - drive.truth_pos_en[i, 0], n - drive.truth_pos_en[i, 1]))
        err_fused.append(math.hypot(e - drive.truth_pos_en[j, 0], n - drive.truth_pos_en[j, 1]))
    assert np.sqrt(np.mean(np.square(err_pred))) < 0.5 * np.sqrt(np.mean(np.square(err_fused)))
    # the filter-rate output: one state per 20 ms of IMU
    assert abs(len(_states(out)) - 50 * drive.t_imu[-1]) < 3


def test_predictor_removes_gravity_at_the_imu_frames_pitch() -> None:
    """A filter that estimates a residual mounting pitch publishes the vehicle's pitch, but the buffered
    forward specific force is along the IMU steps' axis, whose pitch differs by that residual: at
    constant speed on a level road a 7 deg nose-up IMU reads g sin(7 deg) forward, which must not turn
    into 0.36 m/s of acceleration over the 0.3 s horizon."""
    from navd.estimation.base import NavSolution
    from navd.estimation.engine.predictor import OutputPredictor
    from navd.estimation.geo import LocalFrame
    from navd.estimation.imu_steps import ImuHistory
    from navd.model.constants import STANDARD_GRAVITY_MPS2

    imu_pitch = math.radians(7.0)
    hist = ImuHistory()
    for k in range(41):
        hist.push(10.0 + 0.01 * k, STANDARD_GRAVITY_MPS2 * math.sin(imu_pitch), 0.0)
    origin = LocalFrame(40.0, -105.0, 1600.0)
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    speeds = {}
    for body_pitch in (None, imu_pitch):
        sol = NavSolution(t=10.0, pos_enu_m=np.zeros(3), vel_enu_mps=np.array((0.0, 10.0, 0.0)), roll_rad=0.0,
                          pitch_rad=0.0, heading_rad=0.0, pos_std_m=1.0, vel_std_mps=0.1, heading_std_rad=0.01,
                          body_pitch_rad=body_pitch)
        st = OutputPredictor(eye, "ins").state(sol, 10.0, 10.3, hist, False, origin, "navigating")
        speeds[body_pitch] = st.speed_mps
    assert speeds[imu_pitch] == pytest.approx(10.0, abs=1e-9)
    # without the IMU frame's pitch the vehicle's level pitch leaves the whole g sin(7 deg) x 0.3 s
    assert speeds[None] - 10.0 == pytest.approx(0.3 * STANDARD_GRAVITY_MPS2 * math.sin(imu_pitch), rel=1e-6)


def test_gnss_fix_splits_the_imu_interval_at_its_epoch() -> None:
    drive = _drive(5)
    samples = []
    for s in drive.samples():
        if isinstance(s, GnssFix):
            s = dataclasses.replace(s, t=s.t + 0.013)  # between two 50 Hz grid points
        samples.append(s)
    eng = Engine(Config(), "ukf")
    eng.update_log = []
    _run_live(eng, samples)
    c = eng.counters
    n_fused = c["gnss"] - 1  # the last fix falls after the last IMU sample
    assert c["steps"] - c["states"] == n_fused  # exactly one extra (split) step per fix
    gnss_t = sorted({round(t, 6) for t, r in eng.update_log if r.kind == "gnss.pos"})
    assert gnss_t and all(abs((t - 0.013) - round(t - 0.013)) < 1e-9 for t in gnss_t)


def test_late_and_bad_samples_are_counted_not_fused() -> None:
    eng = Engine(Config(), "ekf")
    drive = _drive(6)
    samples = drive.samples()
    _run_live(eng, samples[:3000])
    before = eng.counters["late_dropped"]
    eng.push(ImuSample(t=1.0, accel_mps2=[0.0, 0.0, -9.8], gyro_radps=[0.0, 0.0, 0.0]))
    assert eng.counters["late_dropped"] == before + 1
    eng.push(ImuSample(t=eng.t_fused + 0.5, accel_mps2=[math.nan, 0.0, -9.8], gyro_radps=[0.0, 0.0, 0.0]))
    assert eng.counters["bad_sample"] == 1
    t = eng.t_fused + 0.1
    bad = [
        GnssFix(t=t, quality=1, lat_deg=56.95, lon_deg=24.1, alt_m=10.0, h_std_m=0.0),
        GnssFix(t=t + 0.01, quality=1, lat_deg=56.95, lon_deg=24.1, alt_m=10.0, h_std_m=math.nan),
        GnssFix(t=t + 0.02, quality=1, lat_deg=56.95, lon_deg=24.1, alt_m=10.0, h_std_m=1.0, vel_std_mps=0.0),
        GnssFix(t=t + 0.03, quality=0),
    ]
    for f in bad:
        eng.push(f)
    _run_live(eng, samples[3000:])
    assert eng.bad_reasons.get("bad_std") == 3 and eng.bad_reasons.get("no_fix") == 1


def test_gnss_admitted_after_good_fixes_for_admit_s() -> None:
    cfg = from_dict({"fusion": {"gnss_admit_s": 6.0}})
    drive = _drive(7)
    out = _run_live(Engine(cfg, "ekf"), drive.samples())
    done = _events(out, "alignment.done")
    assert len(done) == 1
    first_fix = drive.gnss[0]["t"]
    assert done[0].t >= first_fix + 6.0
    # a bad fix in between restarts the admission clock
    samples = [s if not (isinstance(s, GnssFix) and s.t == 4.0) else dataclasses.replace(s, h_std_m=0.0)
               for s in drive.samples()]
    done2 = _events(_run_live(Engine(cfg, "ekf"), samples), "alignment.done")
    assert done2[0].t >= 5.0 + 6.0


def test_outage_mode_lost_and_regained() -> None:
    drive = _drive(8, gnss_outages=((30.0, 45.0),))
    out = _run_live(Engine(Config(), "ukf"), drive.samples())
    lost, back = _events(out, "gnss.lost"), _events(out, "gnss.regained")
    assert len(lost) == 1 and 31.0 < lost[0].t < 33.0
    assert len(back) == 1 and back[0].t == pytest.approx(45.0, abs=0.01)
    modes = {s.mode for s in _states(out) if 35.0 < s.t_fused < 44.0}  # type: ignore[operator]
    assert modes == {"outage"}


def test_glitch_jump_resets_to_gnss() -> None:
    drive = _drive(9)
    samples = []
    for s in drive.samples():
        if isinstance(s, GnssFix) and s.t >= 40.0:
            s = dataclasses.replace(s, lat_deg=s.lat_deg + 100.0 / 111_000.0)  # 100 m north from now on
        samples.append(s)
    out = _run_live(Engine(Config(), "ekf"), samples)
    resets = _events(out, "filter.reset")
    assert resets and 40.0 <= resets[0].t <= 48.0
    assert _events(out, "measurement.rejected")
    last = _states(out)[-1]
    e, n, _ = drive.frame.to_enu(last.lat_deg, last.lon_deg, last.alt_m)  # type: ignore[arg-type]
    assert abs(n - (drive.truth_pos_en[-1, 1] + 100.0)) < 10.0  # follows the (jumped) GNSS


def test_zvu_events_and_modes_at_a_stop() -> None:
    prof = SHORT + ((15.0, 0.0, 0.0), (5.0, 1.0, 0.0), (10.0, 0.0, 0.0))
    drive = _drive(10, profile=prof)
    out = _run_live(Engine(Config(), "aekf"), drive.samples())
    starts, ends = _events(out, "zvu.start"), _events(out, "zvu.end")
    stop_t = 73.0 + 6.0 * 0.0  # the car stops during the -1.5 m/s^2 segment, 67-73 s
    assert any(67.0 < e.t < 75.0 for e in starts)
    assert any(87.0 < e.t < 89.0 for e in ends)
    st = [s for s in _states(out) if 76.0 < s.t_fused < 86.0]  # type: ignore[operator]
    assert st and all(s.mode == "zvu" for s in st) and stop_t
    assert max(s.speed_mps for s in st) < 0.05


def test_mounting_rotation_is_applied() -> None:
    mount = (180.0, -6.79, 185.35)
    drive = _drive(11, mounting_rpy_deg=mount)
    cfg = from_dict({"imu": {"mounting_rpy_deg": list(mount)}})
    out = _run_live(Engine(cfg, "ekf"), drive.samples())
    st = [s for s in _states(out) if s.mode == "navigating"]
    roll = np.array([s.roll_deg for s in st])
    pitch = np.array([s.pitch_deg for s in st])
    assert abs(roll.mean()) < 0.5 and abs(pitch.mean()) < 0.5 and np.abs(pitch).max() < 2.0
    errs = []
    for s in st:
        i = int(round(s.t * 100))
        e, n, _ = drive.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_m)  # type: ignore[arg-type]
        errs.append(math.hypot(e - drive.truth_pos_en[i, 0], n - drive.truth_pos_en[i, 1]))
    assert np.sqrt(np.mean(np.square(errs))) < 3.0
    # with a wrong (identity) hint the same data is far from level
    out2 = _run_live(Engine(from_dict({"imu": {"mounting_rpy_deg": [0.0, 0.0, 0.0]}}), "ekf"), drive.samples()[:2000])
    lev = _events(out2, "alignment.level")
    assert lev and abs(lev[0].data["roll_deg"]) > 90.0  # type: ignore[index]
    # with no hint the mounting search finds the down axis first: level up to the box's 6.8 deg tilt
    out3 = _run_live(Engine(Config(), "ekf"), drive.samples()[:2000])
    lev = _events(out3, "alignment.level")
    assert lev and abs(lev[0].data["roll_deg"]) < 10.0 and abs(lev[0].data["pitch_deg"]) < 10.0  # type: ignore[index]
    assert _events(out3, "mounting.down")


def test_wheel_speed_is_fused_and_decides_standstill() -> None:
    drive = _drive(12)
    samples = drive.samples()
    for i in range(0, len(drive.t_imu), 10):  # 10 Hz wheel speed
        samples.append(WheelSpeed(t=float(drive.t_imu[i]) + 0.001, wheel_mps=[float(drive.truth_speed[i])] * 4))
    samples.sort(key=lambda s: s.t)  # type: ignore[attr-defined]
    eng = Engine(Config(), "ekf")
    out = _run_live(eng, samples)
    assert eng.counters["wheel_accepted"] > 100 and eng.counters["wheel_rejected"] < 5
    assert _events(out, "zvu.start")  # final stop seen through the wheel speed


def test_diagnostics_are_json_and_carry_ratios() -> None:
    eng = Engine(Config(), "ukf")
    _run_live(eng, _drive(13).samples())
    d = eng.diagnostics()
    json.dumps(d)
    assert d["mode"] in ("navigating", "zvu", "outage", "degraded")
    assert set(d["test_ratios"]) >= {"gnss.pos", "gnss.vel"}
    assert d["counters"]["gnss_accepted"] > 40 and d["gnss_admitted"]


def test_unknown_filter_is_a_clear_error() -> None:
    with pytest.raises(KeyError, match="unknown filter"):
        Engine(Config(), "kalman9000")


@pytest.mark.parametrize("name", ["lkf", "kpka", "ikf", "pf"])
def test_every_filter_navigates_the_simulated_drive(name: str) -> None:
    drive = _drive(14)
    cfg = from_dict({"pf": {"particles": 300}})  # fewer particles: keeps the suite fast
    out = _run_live(Engine(cfg, name), drive.samples())
    st = [s for s in _states(out) if s.mode == "navigating"]
    assert len(st) > 1000
    errs = []
    for s in st:
        assert all(math.isfinite(v) for v in (s.lat_deg, s.lon_deg, s.speed_mps, s.heading_deg))  # type: ignore[arg-type]
        i = int(round(s.t * 100))
        e, n, _ = drive.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_m)  # type: ignore[arg-type]
        errs.append(math.hypot(e - drive.truth_pos_en[i, 0], n - drive.truth_pos_en[i, 1]))
    assert np.sqrt(np.mean(np.square(errs))) < 3.0


@pytest.mark.parametrize("ukf", [{"measurement_model": "thesis"}, {"rotating_frame": False, "lateral_velocity_std_mps": 0.0},
                                 {"beta_accel_x": 0.999, "beta_accel_y": 0.999, "beta_gyro": 0.999}])
def test_ukf_thesis_variants_navigate(ukf: dict[str, object]) -> None:
    drive = _drive(15)
    out = _run_live(Engine(from_dict({"ukf": ukf}), "ukf"), drive.samples())
    st = [s for s in _states(out) if s.mode == "navigating"]
    errs = []
    for s in st:
        i = int(round(s.t * 100))
        e, n, _ = drive.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_m)  # type: ignore[arg-type]
        errs.append(math.hypot(e - drive.truth_pos_en[i, 0], n - drive.truth_pos_en[i, 1]))
    assert len(st) > 1000 and np.sqrt(np.mean(np.square(errs))) < 4.0
