"""`navd evaluate`: the outage study on a synthetic circle drive and (regression) on the bundled real drive."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from navd import config as cfg
from navd.cli import main
from navd.estimation.geo import LocalFrame
from navd.model.samples import GnssFix, ImuSample, ReferencePose, t_to_ns
from navd.recording.writer import McapRecorder
from navd.study import evaluate
from navd.study.outages import Outage

T0 = 1000.0  # the navd timeline of the synthetic drive does not start at 0
G = 9.80665
RADIUS_M = 100.0


def _speed(tr: np.ndarray) -> np.ndarray:
    """Standstill 20 s, 10 s ramp to 10 m/s, then constant (tr: seconds since start)."""
    return np.clip((tr - 20.0) / 10.0, 0.0, 1.0) * 10.0


def _arc(tr: np.ndarray) -> np.ndarray:
    """Distance along the circle: integral of _speed."""
    ramp = np.clip(tr - 20.0, 0.0, 10.0)
    return 0.5 * ramp**2 + 10.0 * np.clip(tr - 30.0, 0.0, None)


def write_circle_drive(path: Path, duration_s: float = 150.0, seed: int = 3) -> Path:
    """A car on a 100 m circle (counter-clockwise from above): 100 Hz IMU, 1 Hz GNSS, 4 Hz reference.

    IMU frame = vehicle frame (FRD), identity mounting, zero lever arm; a small gyro
    bias and white noise on the IMU that grows with speed like road vibration (a
    perfectly quiet IMU at constant speed looks like standstill to the engine's
    detector); 0.5 m / 0.05 m/s noise on GNSS; exact reference.
    """
    rng = np.random.default_rng(seed)
    frame = LocalFrame(40.0, -105.0, 1600.0)

    def pose(tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = _arc(tr) / RADIUS_M
        v = _speed(tr)
        en = np.stack([RADIUS_M * np.cos(th), RADIUS_M * np.sin(th)], -1)
        vel = np.stack([-v * np.sin(th), v * np.cos(th)], -1)
        return en, vel

    config = cfg.Config()
    with_meta = {"navd": {"source": "synthetic circle drive (tests/test_evaluate.py)"}}
    rec = McapRecorder(path, config=config, metadata=with_meta, flush_interval_s=None)
    t_imu = np.arange(0.0, duration_s, 0.01)
    v = _speed(t_imu)
    dv = np.where((t_imu > 20.0) & (t_imu < 30.0), 1.0, 0.0)
    gyro_bias = np.array([0.0005, -0.0003, 0.0008])
    for k, tr in enumerate(t_imu):
        acc = [dv[k], -v[k] ** 2 / RADIUS_M, -G] + rng.normal(0, 0.02 + 0.03 * v[k], 3)
        gyro = np.array([0.0, 0.0, -v[k] / RADIUS_M]) + gyro_bias + rng.normal(0, 0.002 + 0.002 * v[k], 3)
        rec.write("/imu", ImuSample(t=T0 + tr, accel_mps2=list(acc), gyro_radps=list(gyro), seq=k), t_to_ns(T0 + tr))
    t_fix = np.arange(0.0, duration_s, 1.0)
    en, vel = pose(t_fix)
    for k, tr in enumerate(t_fix):
        e, n = en[k] + rng.normal(0, 0.5, 2)
        lat, lon, alt = frame.to_lla(np.array([e, n, 0.0]))
        vn, ve = vel[k, 1] + rng.normal(0, 0.05), vel[k, 0] + rng.normal(0, 0.05)
        sp = math.hypot(ve, vn)
        fix = GnssFix(
            t=T0 + tr, quality=1, lat_deg=lat, lon_deg=lon, alt_m=alt, vel_ne_mps=[vn, ve], vel_u_mps=0.0,
            speed_mps=sp, course_deg=math.degrees(math.atan2(ve, vn)) % 360.0, hdop=0.8, num_sats=12,
            h_std_m=0.5, v_std_m=1.0, vel_std_mps=0.1,
        )
        rec.write("/gnss/fix", fix, t_to_ns(T0 + tr))
    t_ref = np.arange(0.0, duration_s, 0.25)
    en, vel = pose(t_ref)
    for k, tr in enumerate(t_ref):
        lat, lon, alt = frame.to_lla(np.array([en[k, 0], en[k, 1], 0.0]))
        rp = ReferencePose(t=T0 + tr, lat_deg=lat, lon_deg=lon, alt_m=alt, vel_enu_mps=[vel[k, 0], vel[k, 1], 0.0], quality=1)
        rec.write("/reference", rp, t_to_ns(T0 + tr))
    return rec.close()


@pytest.fixture(scope="module")
def circle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_circle_drive(tmp_path_factory.mktemp("evaluate") / "circle.mcap")


def _real_engine(config: cfg.Config, name: str) -> object:
    from navd.estimation.engine.engine import Engine

    return Engine(config, name)


def test_load_inputs_reads_the_recording(circle: Path) -> None:
    inp = evaluate.load_inputs(circle)
    assert inp.config_source == "recording"
    assert inp.counts == {"/imu": 15000, "/gnss/fix": 150, "/odometry/wheel": 0, "/reference": 600}
    assert inp.t_start_s == T0
    assert inp.t_end_s == pytest.approx(T0 + 149.75)
    assert np.all(np.diff(inp.times) >= 0)
    # the reference track is the circle in ENU about its first point (100 m east of the centre)
    assert np.allclose(np.hypot(inp.reference.en_m[:, 0] + RADIUS_M, inp.reference.en_m[:, 1]), RADIUS_M, atol=0.01)
    assert evaluate.load_inputs(circle, seed=7).config.engine.seed == 7


def test_plan_on_the_circle(circle: Path) -> None:
    inp = evaluate.load_inputs(circle)
    plan = evaluate.plan_for(inp, [10.0, 30.0], None)
    # navigation can start once faster than [alignment] heading_min_speed_mps (4 m/s): the ramp
    # passes 4 m/s at 24 s, the 4 Hz reference first shows more at 24.25 s
    assert evaluate.navigation_start(inp) == pytest.approx(T0 + 24.25)
    kf = sorted(inp.rel(o.start_s) for o in plan if o.group == "kf-gins" and o.length_s == 10.0)
    assert kf == [90.0]  # 24.25 + 60 s of convergence, rounded up to 10 s
    sliding = sorted(inp.rel(o.start_s) for o in plan if o.group == "sliding")
    assert sliding and all(o.length_s == 30.0 for o in plan if o.group == "sliding")
    assert sliding == pytest.approx([24.25 + x for x in (5.0, 6.0, 10.0, 15.0, 20.0, 21.0)])


def test_study_with_an_engine_scores_outage_and_gnss_windows(circle: Path) -> None:
    inp = evaluate.load_inputs(circle)
    windows = [Outage(T0 + 60.0, T0 + 80.0, "custom"), Outage(T0 + 100.0, T0 + 110.0, "custom")]
    study = evaluate.run_study(inp, ["baseline"], windows, [20.0, 10.0], engine_factory=_real_engine)
    r = study.results["baseline"]
    assert r.error is None and len(r.cases) == 2
    c20 = next(c for c in r.cases if c.outage.length_s == 20.0)
    # constant velocity on a 100 m circle at 10 m/s: the chord error after 20 s is about
    # R (th - sin th) ... far above 10 m, while with GNSS the same window is within a few metres
    assert c20.metrics.pos_max_m is not None and c20.metrics.pos_max_m > 50.0
    assert c20.with_gnss.pos_max_m is not None and c20.with_gnss.pos_max_m < 15.0
    assert c20.metrics.vel_rmse_kmh is not None and c20.metrics.vel_rmse_kmh > 20.0
    assert c20.metrics.n_samples >= 900
    assert c20.track.t_s[0] >= c20.outage.start_s and c20.track.t_s[-1] <= c20.outage.end_s
    text = evaluate.format_tables(study)
    assert "20 s GPS outages" in text and "60-80" in text and "| baseline |" in text
    doc = evaluate.to_json(study)
    json.dumps(doc, allow_nan=False)
    case = doc["cases"][0]
    for key in ("filter", "outage_start_s", "outage_end_s", "vel_rmse_kmh", "vel_max_kmh", "pos_max_m", "pos_end_m",
                "pos_rmse_m", "drift_pct", "sigma3_coverage"):
        assert key in case
    assert case["outage_start_rel_s"] == 60.0


@pytest.mark.parametrize("name", ["baseline", "ekf"])
def test_forked_outage_equals_a_fresh_run_with_only_that_outage(circle: Path, name: str) -> None:
    factory = _real_engine
    inp = evaluate.load_inputs(circle)
    o = Outage(T0 + 60.0, T0 + 75.0, "custom")
    forked = evaluate.run_filter(name, inp, [o, Outage(T0 + 100.0, T0 + 105.0, "custom")], engine_factory=factory)
    # the fresh run: every fix inside the outage removed from the input, one plain run
    fresh_inp = evaluate.Inputs(**{**inp.__dict__})
    keep = [i for i, s in enumerate(inp.samples) if not (inp.is_gnss[i] and o.contains(s.t))]
    fresh_inp.samples = [inp.samples[i] for i in keep]
    fresh_inp.times, fresh_inp.is_gnss = inp.times[keep], inp.is_gnss[keep]
    fresh = evaluate.run_filter(name, fresh_inp, [], engine_factory=factory)
    a = forked.cases[0].track
    assert fresh.main is not None
    b = fresh.main.window(o.start_s, o.end_s)
    assert len(a) == len(b) > 0
    assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.en_m, b.en_m) and np.array_equal(a.pos_std_m, b.pos_std_m)
    assert np.array_equal(a.vel_en_mps, b.vel_en_mps)


def test_results_do_not_depend_on_the_number_of_processes(circle: Path) -> None:
    inp = evaluate.load_inputs(circle)
    windows = [Outage(T0 + 60.0, T0 + 75.0, "custom"), Outage(T0 + 100.0, T0 + 115.0, "custom")]
    one = evaluate.to_json(evaluate.run_study(inp, ["baseline", "ekf"], windows, [15.0], jobs=1))
    two = evaluate.to_json(evaluate.run_study(inp, ["baseline", "ekf"], windows, [15.0], jobs=2))
    strip = ("wall_s",)
    for c in one["cases"] + two["cases"]:
        for k in strip:
            c.pop(k)
    assert one["cases"] == two["cases"] and len(one["cases"]) == 4
    # on a circle, an IMU filter must beat straight-line extrapolation by far
    by = {(c["filter"], c["outage_start_rel_s"]): c for c in one["cases"]}
    for start in (60.0, 100.0):
        assert by[("ekf", start)]["pos_max_m"] < 0.5 * by[("baseline", start)]["pos_max_m"]


def test_cli_evaluate_json_and_report(circle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["evaluate", str(circle), "--filters", "baseline", "--outage-length", "15",
               "--outage-starts", "60,100", "--json", "--report", str(tmp_path / "rep"), "--jobs", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert [c["outage_start_rel_s"] for c in doc["cases"]] == [60.0, 100.0]
    assert json.loads((tmp_path / "rep" / "study.json").read_text())["cases"] == doc["cases"]
    md = (tmp_path / "rep" / "report.md").read_text()
    for png in ("metrics.png", "trajectory_custom_15s.png", "speed_custom_15s.png", "errors_custom_15s.png"):
        assert png in md
        data = (tmp_path / "rep" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_cli_dry_run_prints_the_plan(circle: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(circle), "--outage-length", "10", "--dry-run", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [(o["group"], o["start_rel_s"]) for o in doc["outages"]][-1] == ("kf-gins", 90.0)
    assert main(["evaluate", str(circle), "--outage-length", "10", "--no-sliding", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "navigation start at 24.25 s" in out and "| kf-gins | 10 | 90 | 100 |" in out and "sliding" not in out


def test_cli_config_overrides_the_stored_one(circle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "navd.toml"
    toml.write_text("[engine]\nrate_hz = 25.0\nseed = 9\n")
    args = ["evaluate", str(circle), "--filters", "baseline", "--outage-length", "10", "--outage-starts", "60", "--json"]
    assert main([*args, "--config", str(toml)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config_source"] == "given" and doc["seed"] == 9
    # 25 Hz states instead of 50 Hz: half the samples in the 10 s window
    assert doc["cases"][0]["n_samples"] == pytest.approx(250, abs=2)
    assert main([*args, "--seed", "4"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config_source"] == "recording" and doc["seed"] == 4 and doc["cases"][0]["n_samples"] == pytest.approx(500, abs=2)


def test_cli_usage_errors(circle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(tmp_path / "missing.mcap")]) == 2
    assert main(["evaluate", str(circle), "--filters", "kalman9000"]) == 2
    assert main(["evaluate", str(circle), "--outage-starts", "soon"]) == 2
    assert main(["evaluate", str(circle), "--outage-length", "0"]) == 2
    assert main(["evaluate", str(circle), "--outage-length", "500"]) == 2  # nothing fits in 150 s
    err = capsys.readouterr().err
    assert "kalman9000" in err and "no outage window fits" in err


# --------------------------------------------------------------------------- regression on the bundled real drive
#
# Measured with (2026-12-14, this tree; the first three starts of the default KF-GINS plan):
#   navd evaluate navd/data/drive_0708.mcap --filters baseline,ukf,aekf --outage-length 10 30 \
#        --outage-starts 120,180,240 --seed 1 --json
# summary "custom/<L>s": vel_rmse_kmh (RMS over the 3 outages) / pos_max_m_rms (RMS of the max horizontal error)
#   baseline 10 s 21.55 / 55.90   30 s 30.03 / 216.98   (GNSS-only, no IMU: deterministic, checked to 2 %)
#   ukf      10 s  3.42 /  7.77   30 s 10.92 /  69.25
#   aekf     10 s  3.15 /  8.57   30 s  5.95 /  41.12
# Thresholds: the measured figures plus a 50 % margin (rounded up), so that ordinary filter tuning passes and a
# broken filter, frame or metric fails.  Re-measure with the command above after an intended change.
MEASURED = {
    "baseline": {10.0: (21.55, 55.90), 30.0: (30.03, 216.98)},
    "ukf": {10.0: (3.42, 7.77), 30.0: (10.92, 69.25)},
    "aekf": {10.0: (3.15, 8.57), 30.0: (5.95, 41.12)},
}
MARGIN = 1.5
THRESHOLDS = {  # vel_rmse_kmh, pos_max_m_rms
    f: {length: (math.ceil(v * MARGIN * 10) / 10, math.ceil(p * MARGIN)) for length, (v, p) in by_len.items()}
    for f, by_len in MEASURED.items() if f != "baseline"
}


@pytest.mark.slow
def test_regression_bundled_drive_filters_beat_the_baseline(capsys: pytest.CaptureFixture[str]) -> None:
    from navd.data import bundled_drive_path

    rc = main(["evaluate", str(bundled_drive_path()), "--filters", "baseline,ukf,aekf", "--outage-length", "10", "30",
               "--outage-starts", "120,180,240", "--seed", "1", "--json", "--jobs", "2"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config_source"] == "recording" and doc["seed"] == 1
    assert len(doc["cases"]) == 3 * 2 * 3
    assert all(r["error"] is None for r in doc["filter_runs"].values())
    for length in (10.0, 30.0):
        s = doc["summary"][f"custom/{length:g}s"]
        base_v, base_p = MEASURED["baseline"][length]
        assert s["baseline"]["vel_rmse_kmh"] == pytest.approx(base_v, rel=0.02)
        assert s["baseline"]["pos_max_m_rms"] == pytest.approx(base_p, rel=0.02)
        for f in ("ukf", "aekf"):
            v, p = s[f]["vel_rmse_kmh"], s[f]["pos_max_m_rms"]
            assert v < s["baseline"]["vel_rmse_kmh"] and p < s["baseline"]["pos_max_m_rms"], (f, length, v, p)
            lim_v, lim_p = THRESHOLDS[f][length]
            assert v <= lim_v and p <= lim_p, (f, length, v, p)
