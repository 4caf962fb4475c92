"""Start anywhere (issue 17 item 5): the engine started mid-drive, in motion, navigates within 15 s;
started inside a GNSS outage it publishes attitude and an honest "no position" until GNSS returns;
``navd replay --start-at`` gives the engine nothing older than the start."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import pytest

from navd.data import bundled_drive_path
from navd.estimation.engine.engine import Engine
from navd.model.samples import GnssFix, NavState, ReferencePose
from navd.recording.reader import open_recording
from navd.recording.writer import McapRecorder
from navd.study.replay import replay

NAVIGATE_WITHIN_S = 15.0


# start moments, s after the first IMU sample: spread over the drive, each with the car moving (> 4 m/s on
# the reference), chosen once from /reference (reading it costs a pass over the whole file)
MOMENTS_S = (70.0, 118.6, 160.3, 222.9, 278.5, 313.2, 354.9, 396.6, 438.3, 480.0)
_R = 6371e3


@lru_cache(maxsize=1)
def _drive() -> tuple[Any, float]:
    rec = open_recording(bundled_drive_path())
    return rec, next(iter(rec.messages("/imu", validate=False))).value.t


def _window(rec: Any, lo: float, hi: float) -> list[Any]:
    return [m.value for m in rec.messages(["/imu", "/gnss/fix", "/reference"], start_ns=int(lo * 1e9),
                                          end_ns=int(hi * 1e9), validate=False, log_time_order=False)]


def _run(rec: Any, lo: float, hi: float, no_gnss_before: float = -math.inf) -> tuple[list[NavState], list[Any]]:
    """The engine on [lo, hi) of the drive; stops at the first navigating state after the GNSS is back."""
    eng = Engine(_config(), "ins")
    out: list[Any] = []
    t_next = lo + 0.5
    refs = []
    for s in _window(rec, lo, hi):
        if isinstance(s, ReferencePose):
            refs.append(s)
            continue
        if s.t > t_next:
            out += eng.advance_to(t_next)
            t_next += 0.5
            if any(isinstance(o, NavState) and o.mode == "navigating" and o.t >= no_gnss_before for o in out[-30:]):
                break
        if isinstance(s, GnssFix) and s.t < no_gnss_before:
            continue
        eng.push(s)
    return [o for o in out if isinstance(o, NavState)], refs


@lru_cache(maxsize=1)
def _config() -> Any:
    return _drive()[0].config()


def _error_m(s: NavState, refs: list[ReferencePose]) -> float:
    """Horizontal error against the reference epoch nearest in time (4 Hz: within 0.125 s)."""
    assert s.lat_deg is not None and s.lon_deg is not None
    r = min(refs, key=lambda r: abs(r.t - s.t))
    speed = math.hypot(*(r.vel_enu_mps or [0.0, 0.0])[:2])
    de = (s.lon_deg - r.lon_deg) * math.radians(1) * _R * math.cos(math.radians(r.lat_deg))
    dn = (s.lat_deg - r.lat_deg) * math.radians(1) * _R
    return max(math.hypot(de, dn) - speed * abs(r.t - s.t), 0.0)


def test_started_in_motion_at_ten_moments_navigates_within_15_s() -> None:
    rec, t0 = _drive()
    for start in (t0 + m for m in MOMENTS_S):
        states, refs = _run(rec, start, start + NAVIGATE_WITHIN_S)
        assert math.hypot(*(refs[0].vel_enu_mps or [0.0, 0.0])[:2]) > 3.0  # started in motion
        nav = [s for s in states if s.mode == "navigating" and s.lat_deg is not None and s.heading_deg is not None]
        assert nav, f"no navigation within {NAVIGATE_WITHIN_S} s of a start at {start - t0:.0f} s"
        assert nav[-1].t - start <= NAVIGATE_WITHIN_S + 0.5
        assert _error_m(nav[-1], refs) < 10.0, start - t0


def test_started_inside_an_outage_publishes_attitude_and_no_position_until_gnss() -> None:
    rec, t0 = _drive()
    start = t0 + MOMENTS_S[3]
    back = start + 30.0  # GNSS withheld for the first 30 s
    states, refs = _run(rec, start, back + NAVIGATE_WITHIN_S, no_gnss_before=back)
    before = [s for s in states if s.t < back]
    assert before and all(s.lat_deg is None and s.lon_deg is None for s in before)  # never a made-up position
    assert all(s.std.position_m >= 1e3 and s.mode in ("warming", "aligning") for s in before)
    assert any(s.roll_deg is not None and s.pitch_deg is not None for s in before)  # attitude published
    after = [s for s in states if s.t >= back and s.mode == "navigating" and s.lat_deg is not None]
    assert after and _error_m(after[-1], refs) < 10.0


@pytest.fixture(scope="module")
def short_slice(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec, t0 = _drive()
    out = tmp_path_factory.mktemp("start") / "slice.mcap"
    with McapRecorder(out, config=rec.config(), flush_interval_s=None) as w:
        for i, m in enumerate(rec.messages(["/imu", "/gnss/fix"], start_ns=int((t0 + 100) * 1e9),
                                           end_ns=int((t0 + 125) * 1e9))):
            w.write(m.topic, m.value, m.log_time_ns, i + 1)
    return out


def test_replay_start_at_skips_everything_before(short_slice: Path) -> None:
    t_first = next(iter(open_recording(short_slice).messages("/imu", validate=False))).value.t
    late = replay(short_slice, start_at_s=15.0)
    assert late.skipped_before_start > 1000  # 15 s of 100 Hz IMU, 1 Hz GNSS and the advances
    assert late.states and late.states[0].t >= t_first + 14.9
    assert late.summary()["skipped_before_start"] == late.skipped_before_start


def test_calibrate_drive_writes_what_was_learned(short_slice: Path, tmp_path: Path) -> None:
    from navd import config as navd_config
    from navd.cli import main
    from navd.daemon.calibration_store import CalibrationStore

    toml = tmp_path / "learned.toml"
    assert main(["calibrate", "drive", str(short_slice), "--to-config", str(toml),
                 "--save-state", str(tmp_path / "state")]) == 0
    navd_config.load(str(toml))  # what was written is a valid configuration
    text = toml.read_text()
    # 25 s of driving: the GNSS velocity lag is learned, the time offset is not ready (so not written)
    assert "[ins]" in text and "gnss_vel_delay_s" in text and "time_offset_s" not in text
    saved = CalibrationStore(tmp_path / "state").load()  # the same content as the daemon's state file
    assert saved is not None and saved.gnss_vel_delay_s is not None and saved.time_offset_s is None
    assert saved.source.startswith("navd calibrate drive")


def test_replay_cli_starts_from_a_saved_calibration_file(short_slice: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from navd.cli import main
    from navd.daemon.calibration_store import CalibrationStore

    state = tmp_path / "state"
    assert main(["calibrate", "drive", str(short_slice), "--to-config", str(tmp_path / "c.toml"),
                 "--save-state", str(state)]) == 0
    saved = CalibrationStore(state).load()
    assert saved is not None
    capsys.readouterr()

    def replay_json(*extra: str) -> dict[str, Any]:
        assert main(["replay", str(short_slice), "--samples", "--json", *extra]) == 0
        doc: dict[str, Any] = json.loads(capsys.readouterr().out)
        return doc

    assert replay_json()["calibration_prior"] is None  # the slice was recorded without one
    used = replay_json("--prior", str(state / "calibration.json"))["calibration_prior"]
    assert used == saved.to_dict()
    assert replay_json("--no-recorded-prior")["calibration_prior"] is None

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["replay", str(short_slice), "--prior", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--prior" in err[0] and "not a navd calibration" in err[0]
    assert main(["replay", str(short_slice), "--check", "--prior", str(state / "calibration.json")]) == 2
    assert "--check" in capsys.readouterr().err


def test_a_cold_start_holds_the_lever_arm_until_the_coarse_mounting() -> None:
    """GNSS lost before the INS's coarse mounting (a start 22 s before an outage): NHC runs on the
    configured mounting, its lever-arm states stay at their start values (the mounting residual would
    otherwise go into them: the forward lever ran to +2.5 m, the heading went), and get their prior std
    back once GNSS returns and the coarse mounting is in."""
    rec, t0 = _drive()
    start, lost, back = t0 + 396.6, t0 + 418.5, t0 + 440.0
    eng = Engine(_config(), "ins")
    out: list[Any] = []
    t_next = start + 0.5
    for s in _window(rec, start, back + 30.0):
        if isinstance(s, ReferencePose):
            continue
        if s.t > t_next:
            out += eng.advance_to(t_next)
            t_next += 0.5
        if isinstance(s, GnssFix) and lost <= s.t < back:
            continue
        eng.push(s)
    states = [o for o in out if isinstance(o, NavState) and o.extra and "nhc_lever_x_m" in o.extra]
    outage = [s for s in states if lost + 3.0 <= s.t < back]
    assert outage and all(s.extra and s.extra["mounting_aligned"] == 0.0 for s in outage)
    assert any(s.extra and abs(s.extra["mount_pitch_deg"]) > 0.1 for s in outage)  # NHC ran (mounting states moved)
    assert all(s.extra and s.extra["nhc_lever_x_m"] == 0.0 and s.extra["nhc_lever_z_m"] == 0.0 for s in outage)
    aligned = [s for s in states if s.t >= back and s.extra and s.extra["mounting_aligned"] == 1.0]
    assert aligned and aligned[0].extra is not None and aligned[-1].extra is not None
    assert aligned[0].extra["nhc_lever_x_std_m"] > 1.0  # the forward prior (2 m) back ...
    assert aligned[-1].extra["nhc_lever_x_m"] != 0.0  # ... and learning again
