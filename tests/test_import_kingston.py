"""`navd import kingston`: the bundled Kingston 2008 van drive (MIT) -> MCAP, and a short study.

Short study (numbers measured with the code of this commit, the recording's stored configuration;
nothing fitted on the reference): 30 s outages starting 600, 720 and 900 s into the recording
(the van stands still for the first ~510 s), ``ins`` and ``baseline``, with the OBD-II speed and
without it (IMU + GNSS only).  Max horizontal error per outage, m:

==================  =======================  =========================
run                 ins                      baseline
==================  =======================  =========================
with OBD speed      3.02, 3.94, 2.84         102.75, 53.30, 58.95
IMU only            4.39, 11.47, 6.83        104.66, 53.84, 58.95
==================  =======================  =========================

With GNSS the ``ins`` horizontal RMSE over those windows is 1.78, 0.67, 1.25 m (OBD run); the
720 s window holds the drive's worst GPS-only fix (68 m off at 725 s).  (Until the 10 Hz adaptive
vibration gate, the start gyro bias std and the wheel epoch std of branch kingston: OBD 3.94, 3.58,
4.40 and IMU only 85.11, 49.43, 11.47 m.)
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from navd.cli import main
from navd.importers.kingston import KINGSTON_MOUNTING_RPY_DEG, import_kingston
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ReferencePose, WheelSpeed
from navd.recording.reader import Recording, open_recording
from navd.study.evaluate import Inputs, load_inputs, run_filter
from navd.study.outages import Outage

DATA = Path(__file__).resolve().parent.parent / "navd" / "data" / "kingston-2008-van"
OUTAGE_STARTS_S = (600.0, 720.0, 900.0)
OUTAGE_S = 30.0


@pytest.fixture(scope="module")
def mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kingston") / "kingston.mcap"
    assert main(["import", "kingston", str(DATA), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def rec(mcap: Path) -> Recording:
    return open_recording(mcap)


def test_counts_time_range_and_config(rec: Recording) -> None:
    counts = {t: s.count for t, s in rec.summary.items()}
    assert counts == {topics.IMU: 35305, topics.GNSS_FIX: 3532, topics.GNSS_LOCATION: 3532, topics.WHEEL: 3532,
                      topics.REFERENCE: 3530}
    assert rec.summary[topics.IMU].start_s == pytest.approx(152143.09)
    assert rec.summary[topics.IMU].end_s == pytest.approx(155673.49)
    assert rec.summary[topics.GNSS_FIX].start_s == 152142.0 and rec.summary[topics.GNSS_FIX].end_s == 155673.0
    assert rec.summary[topics.REFERENCE].start_s == 152143.0 and rec.summary[topics.REFERENCE].end_s == 155672.0
    assert rec.summary[topics.IMU].rate_hz == pytest.approx(10.0, rel=1e-3)
    cfg = rec.config()
    assert cfg.imu.mounting_rpy_deg == KINGSTON_MOUNTING_RPY_DEG and cfg.engine.rate_hz == 10.0
    opts = rec.metadata["navd"]["import_options"]
    assert '"format": "kingston"' in opts and "geoid_sep_m" in opts


def test_mounting_levels_the_imu(rec: Recording) -> None:
    """Right-forward-up as recorded; the stored mounting turns the standstill into FRD gravity."""
    from navd.estimation.alignment import mounting_matrix

    f = np.array([m.value.accel_mps2 for m, _ in zip(rec.messages([topics.IMU]), range(300), strict=False)])
    assert f.mean(axis=0)[2] == pytest.approx(9.805, abs=0.01)  # z up
    frd = mounting_matrix(rec.config().imu.mounting_rpy_deg) @ f.mean(axis=0)
    assert frd[2] == pytest.approx(-9.805, abs=0.01) and abs(frd[0]) < 0.1 and abs(frd[1]) < 0.1


def test_one_height_datum(rec: Recording) -> None:
    """GPS heights (MSL in the files) are put on the ellipsoid of the SPAN reference."""
    fixes = [m.value for m in rec.messages([topics.GNSS_FIX])]
    refs = {r.t: r for r in (m.value for m in rec.messages([topics.REFERENCE]))}
    assert all(isinstance(f, GnssFix) and f.quality == 1 and f.h_std_m and f.v_std_m for f in fixes)
    sep = fixes[0].geoid_sep_m
    assert sep is not None and -34.5 < sep < -33.5
    assert all(f.alt_m == pytest.approx(f.alt_msl_m + sep) for f in fixes)  # type: ignore[operator]
    dz = [f.alt_m - refs[f.t].alt_m for f in fixes if f.t in refs]  # type: ignore[operator]
    assert len(dz) > 3000 and abs(float(np.median(dz))) < 1.0  # one datum: no 34 m offset left
    ref0 = next(iter(refs.values()))
    assert isinstance(ref0, ReferencePose) and 39.0 < ref0.alt_m < 41.0  # INS_Alt: ellipsoidal
    assert fixes[0].t_utc == pytest.approx(315964800 + 1485 * 604800 + 152142 - 14)


def test_obd_speed_is_a_speed_only_wheel_message(rec: Recording) -> None:
    ws = [m.value for m in rec.messages([topics.WHEEL])]
    assert all(isinstance(w, WheelSpeed) and w.wheel_mps == [] and w.speed_mps is not None for w in ws)
    assert max(w.speed_mps for w in ws) == pytest.approx(14.72, abs=0.01)  # type: ignore[type-var]


def test_no_obd_and_bad_input(tmp_path: Path) -> None:
    res = import_kingston(DATA, tmp_path / "k.mcap", obd=False, max_duration_s=60.0)
    assert topics.WHEEL not in res.counts and res.counts[topics.IMU] == 590
    with pytest.raises(UsageError, match="not a directory"):
        import_kingston(tmp_path / "nope", tmp_path / "x.mcap")


def _imu_only(inp: Inputs) -> Inputs:
    keep = [s for s in inp.samples if not isinstance(s, WheelSpeed)]
    return dataclasses.replace(inp, samples=keep, times=np.array([s.t for s in keep]),
                               is_gnss=np.array([isinstance(s, GnssFix) for s in keep]))


@pytest.fixture(scope="module")
def mcap_16min(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 16 minutes: the study's outages end at 930 s and the engine is causal, so the figures
    equal those on the whole drive at a quarter of the cost."""
    out = tmp_path_factory.mktemp("kingston16") / "kingston16.mcap"
    assert main(["import", "kingston", str(DATA), "--max-duration-s", "960", "--out", str(out)]) == 0
    return out


def test_short_outage_study(mcap_16min: Path) -> None:
    inp = load_inputs(mcap_16min)
    wins = [Outage(inp.t_start_s + r, inp.t_start_s + r + OUTAGE_S, "custom") for r in OUTAGE_STARTS_S]
    got: dict[tuple[str, str], list[float]] = {}
    for run, ii in (("obd", inp), ("imu", _imu_only(inp))):
        for f in ("ins", "baseline"):
            r = run_filter(f, ii, wins)
            assert r.error is None and len(r.cases) == len(wins)
            got[(run, f)] = [c.metrics.pos_max_m for c in r.cases]
            if (run, f) == ("obd", "ins"):
                with_gnss = [c.with_gnss.pos_rmse_m for c in r.cases]
                assert max(with_gnss) < 3.0, with_gnss  # measured 1.78, 0.67, 1.25
    rms = {k: math.sqrt(sum(x * x for x in v) / len(v)) for k, v in got.items()}
    assert rms[("obd", "ins")] < 5.0, got  # measured 3.30 (3.99 before)
    assert rms[("imu", "ins")] < 15.0, got  # measured 8.11 (57.3 before the 10 Hz vibration gate)
    for run in ("obd", "imu"):
        assert all(a < b for a, b in zip(got[(run, "ins")], got[(run, "baseline")], strict=True)), got
    assert rms[("obd", "ins")] < rms[("imu", "ins")]  # the OBD speed helps


def test_no_jump_at_the_coasting_fixes(mcap_16min: Path) -> None:
    """763-769 s: the receiver coasts (reports 35-67 m, is 8-33 m off, with a frozen velocity).  The
    supervisor used to reset the INS to those fixes (velocity lock-out): the published error jumped by
    24 m at 770 s and the main-run RMSE was 2.9 m.  Measured now: largest step 0.26 m, RMSE 1.5 m
    (raw GPS fixes over the same 16 min: 3.79 m)."""
    from navd.analysis.metrics import interpolate

    inp = load_inputs(mcap_16min)
    r = run_filter("ins", inp, [])
    assert r.error is None and r.main is not None
    m = r.main.window(inp.t_start_s + 755.0, inp.t_start_s + 780.0)
    ref, valid = interpolate(inp.reference, m.t_s)
    d = m.en_m[valid] - ref.en_m[valid]
    steps = np.hypot(*np.diff(d, axis=0).T)
    assert steps.max() < 2.0, steps.max()  # measured 0.26 m (24.3 m before)
    assert np.hypot(*d.T).max() < 5.0  # measured 1.6 m (27 m before)
    full = r.main.window(inp.t_start_s, inp.t_end_s)
    ref, valid = interpolate(inp.reference, full.t_s)
    rmse = float(np.sqrt(np.mean(np.sum((full.en_m[valid] - ref.en_m[valid]) ** 2, axis=1))))
    assert rmse < 2.5, rmse  # measured 1.5 m
