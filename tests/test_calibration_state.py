"""Persisted calibration (issue 17): the state file, its directory, the prior's innovation test, a
daemon that saves at stop and starts from it, and the exact replay of a run that started from one.

Real parts throughout: the engine on a slice of the bundled drive, the real store on tmp_path, the
daemon with the NMEA emulator on a pty."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_daemon import SteadyImu, until

from drivers import nmea
from emulators import nmea as nmea_emulator
from navd.config import from_dict
from navd.daemon.calibration_store import FILE_NAME, CalibrationStore, state_dir
from navd.daemon.service import Daemon
from navd.data import bundled_drive_path
from navd.estimation.calibration.prior import (
    GATE_SIGMA,
    METADATA_NAME,
    Calibration,
    PriorCheck,
    apply_prior,
    prior_from_metadata,
)
from navd.estimation.engine.engine import Engine
from navd.model.samples import Event, NavState
from navd.recording.reader import open_recording
from navd.study.replay import replay

FULL = Calibration(
    mounting_rpy_deg=(179.68, -6.55, 185.49), base_mounting_rpy_deg=(180.0, 0.0, 180.0),
    time_offset_s=-0.2125, time_offset_std_s=0.047, gnss_vel_delay_s=0.011, gnss_vel_delay_std_s=0.058,
    odo_scale=1.002, gyro_bias_radps=(0.00126, -0.00168, -0.00435), accel_bias_mps2=(0.0095, -0.0042, -0.109),
    gyro_bias_std_radps=1.1e-4, nhc_lever_forward_m=0.12, nhc_lever_forward_std_m=0.04, nhc_lever_down_m=0.65,
    nhc_lever_down_std_m=0.03, filter="ins", source="navd run, stopped 2026-12-22T07:00:00Z")


# ---------------------------------------------------------------------- the file

def test_calibration_round_trips_through_json() -> None:
    for cal in (FULL, Calibration(), Calibration(gnss_vel_delay_s=0.0, gnss_vel_delay_std_s=0.03)):
        d = json.loads(json.dumps(cal.to_dict()))
        assert d["version"] == 1
        assert Calibration.from_dict(d) == cal
    # ints are numbers too (a hand-edited file), and unknown keys of the same version are ignored
    d = {**FULL.to_dict(), "time_offset_s": 0, "comment": "edited"}
    assert Calibration.from_dict(d).time_offset_s == 0.0


@pytest.mark.parametrize("text, why", [
    ("{not json", "Expecting"),
    ("[1, 2, 3]", "version"),
    ('{"gnss_vel_delay_s": 0.1}', "version None"),  # foreign: no version
    (json.dumps({**FULL.to_dict(), "version": 2}), "version 2"),  # a newer navd wrote it
    (json.dumps({**FULL.to_dict(), "mounting_rpy_deg": [1.0, 2.0]}), "mounting_rpy_deg"),
    (json.dumps({**FULL.to_dict(), "time_offset_s": "fast"}), "time_offset_s"),
    ('{"version": 1, "gnss_vel_delay_s": NaN}', "gnss_vel_delay_s"),
    ('{"version": 1, "odo_scale": true}', "odo_scale"),
])
def test_store_logs_and_ignores_a_file_it_cannot_use(tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                    text: str, why: str) -> None:
    store = CalibrationStore(tmp_path)
    store.path.write_text(text)
    with caplog.at_level(logging.WARNING, logger="navd.daemon.calibration_store"):
        assert store.load() is None
    (rec,) = caplog.records
    assert str(store.path) in rec.getMessage() and why in rec.getMessage()
    assert store.path.read_text() == text  # left alone for whoever wants to look at it


def test_store_without_a_file_or_with_an_unreadable_one(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="navd.daemon.calibration_store"):
        assert CalibrationStore(tmp_path / "never").load() is None  # the first start: nothing to say
        assert not caplog.records
        (tmp_path / "dir" / FILE_NAME).mkdir(parents=True)  # reading it raises IsADirectoryError
        assert CalibrationStore(tmp_path / "dir").load() is None
    assert len(caplog.records) == 1 and "unreadable" in caplog.records[0].getMessage()


def test_save_replaces_the_file_atomically(tmp_path: Path) -> None:
    store = CalibrationStore(tmp_path / "a" / "b")  # the directory is created
    old = Calibration(gnss_vel_delay_s=0.1, gnss_vel_delay_std_s=0.05)
    assert store.save(old) == store.path
    with store.path.open() as held:  # a reader of the old file keeps a whole old file
        assert store.save(FULL) == store.path
        assert Calibration.from_dict(json.load(held)) == old
    assert store.load() == FULL
    assert sorted(p.name for p in store.path.parent.iterdir()) == [FILE_NAME]  # no temporary left
    # a write that fails half way leaves the saved file as it was
    tmp = store.path.with_name(FILE_NAME + ".tmp")
    tmp.mkdir()
    with pytest.raises(OSError):
        store.save(old)
    assert store.load() == FULL


def test_state_dir_resolution(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = {"STATE_DIRECTORY": "/var/lib/navd:/var/lib/navd/recordings", "XDG_STATE_HOME": "/xdg",
           "HOME": "/home/car"}
    assert state_dir("/etc/navd/state", env) == Path("/etc/navd/state")  # configured wins
    monkeypatch.setenv("HOME", str(tmp_path))
    assert state_dir("~/cal", env) == tmp_path / "cal"
    assert state_dir("", env) == Path("/var/lib/navd")  # systemd StateDirectory=: its first entry
    del env["STATE_DIRECTORY"]
    assert state_dir("", env) == Path("/xdg/navd")
    del env["XDG_STATE_HOME"]
    assert state_dir("", env) == Path("/home/car/.local/state/navd")
    assert state_dir("", {"STATE_DIRECTORY": "", "XDG_STATE_HOME": "", "HOME": "/h"}) == Path("/h/.local/state/navd")


def test_tests_never_use_the_users_state_dir() -> None:
    """tests/conftest.py: each test (and each `navd run` it starts) has a private, empty state dir."""
    d = state_dir()
    assert "xdg_state" in str(d) and not str(d).startswith(str(Path.home() / ".local"))
    assert CalibrationStore(d).load() is None and not d.exists()


# ---------------------------------------------------------------------- the prior and its test

def test_prior_check_rejects_once_what_disagrees_and_keeps_what_agrees() -> None:
    prior = Calibration(time_offset_s=-0.2, time_offset_std_s=0.01, gnss_vel_delay_s=0.1, gnss_vel_delay_std_s=0.01)
    pc = PriorCheck(prior, 0.03)
    assert pc.check({"time_offset": (-0.21, 0.02), "gnss_vel_delay": (0.12, 0.03)}) == []  # within the gate
    assert pc.check({"mount_yaw": (0.5, 0.0), "time_offset": (math.nan, 0.02)}) == []  # no prior / no estimate
    out = pc.check({"time_offset": (0.1, 0.02), "gnss_vel_delay": (0.12, 0.03)})
    ((item, detail, data),) = out
    assert item == "time_offset" and "disagrees" in detail and data["sigma"] > GATE_SIGMA
    assert data["saved"] == -0.2 and data["learned"] == 0.1
    assert pc.check({"time_offset": (0.1, 0.02)}) == []  # said once
    assert set(pc.rejected) == {"time_offset"}


def test_apply_prior_uses_only_what_still_fits_the_configuration() -> None:
    cfg = _config()
    out, notes = apply_prior(cfg, FULL)
    assert out.imu.mounting_rpy_deg == list(FULL.mounting_rpy_deg)
    assert out.imu.time_offset_s == FULL.time_offset_s and out.ins.gnss_vel_delay_s == FULL.gnss_vel_delay_s
    assert len(notes) == 5
    # the learned IMU -> rear-axle lever arm: the start value of the INS's, with its std inflated and floored
    assert out.ins.odo_lever_arm_m == [0.12, float(cfg.ins.odo_lever_arm_m[1]), 0.65]
    assert out.ins.nhc_lever_forward_std_m == pytest.approx(0.12) and out.ins.nhc_lever_down_std_m == pytest.approx(0.09)
    unestimated = dataclasses.replace(cfg, ins=dataclasses.replace(cfg.ins, nhc_lever_forward_std_m=0.0))
    out, _ = apply_prior(unestimated, FULL)  # not estimated now: the configured forward lever stays
    assert out.ins.odo_lever_arm_m[0] == float(cfg.ins.odo_lever_arm_m[0]) and out.ins.odo_lever_arm_m[2] == 0.65
    moved = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, mounting_rpy_deg=[0.0, 0.0, 90.0]))
    out, notes = apply_prior(moved, FULL)  # the IMU was re-mounted since: its saved mounting is someone else's
    assert out.imu.mounting_rpy_deg == [0.0, 0.0, 90.0] and any("changed" in n for n in notes)


@lru_cache(maxsize=1)
def _drive() -> tuple[Any, float]:
    rec = open_recording(bundled_drive_path())
    return rec, next(iter(rec.messages("/imu", validate=False))).value.t


@lru_cache(maxsize=1)
def _config() -> Any:
    return _drive()[0].config()


@lru_cache(maxsize=4)
def _samples(lo_s: float, hi_s: float) -> tuple[Any, ...]:
    rec, t0 = _drive()
    return tuple(m.value for m in rec.messages(["/imu", "/gnss/fix"], start_ns=int((t0 + lo_s) * 1e9),
                                               end_ns=int((t0 + hi_s) * 1e9), validate=False))


def _feed(eng: Any, samples: tuple[Any, ...]) -> list[Any]:
    out: list[Any] = []
    t_next = samples[0].t + 0.1
    for s in samples:
        if s.t > t_next:
            out += eng.advance_to(t_next)
            t_next += 0.1
        eng.push(s)
    return out


def _calibration_events(out: list[Any]) -> list[Event]:
    return [o for o in out if isinstance(o, Event) and o.kind.startswith("calibration.")]


def test_engine_rejects_a_prior_that_disagrees_with_the_drive() -> None:
    drive = _samples(100.0, 125.0)  # driving: the GNSS velocity lag is observable
    # ... but the INS time offset state (prior +- 0.3 s, no offset saved) takes most of a wrong lag at
    # first, as the velocity row sees their sum: rejected 44 s after the start
    eng = Engine(_config(), "ins", prior=Calibration(gnss_vel_delay_s=0.5, gnss_vel_delay_std_s=0.001))
    evs = _calibration_events(_feed(eng, _samples(100.0, 160.0)))
    assert [e.kind for e in evs] == ["calibration.prior", "calibration.prior_rejected"]
    assert evs[1].data is not None and evs[1].data["item"] == "gnss_vel_delay" and evs[1].data["saved"] == 0.5
    learned = eng.calibration()
    assert learned is not None and learned.gnss_vel_delay_s is not None and learned.gnss_vel_delay_s < 0.45

    # a mounting the drive contradicts: the mounting search starts again
    yawed = Calibration(mounting_rpy_deg=(0.0, 0.0, 90.0), base_mounting_rpy_deg=tuple(_config().imu.mounting_rpy_deg))
    eng = Engine(_config(), "ins", prior=yawed)
    evs = _calibration_events(_feed(eng, drive))
    assert [e.kind for e in evs] == ["calibration.prior", "calibration.prior_rejected"]
    assert evs[1].data == {"item": "mounting"}


def test_engine_keeps_a_prior_that_agrees_with_the_drive() -> None:
    drive = _samples(100.0, 125.0)
    first = Engine(_config(), "ins")
    assert _calibration_events(_feed(first, drive)) == []  # no prior: nothing to say
    learned = first.calibration()
    assert learned is not None and learned.gnss_vel_delay_s is not None and learned.time_offset_s is None
    again = Engine(_config(), "ins", prior=dataclasses.replace(learned, time_offset_s=-0.2, time_offset_std_s=0.05))
    evs = _calibration_events(_feed(again, drive))
    assert [e.kind for e in evs] == ["calibration.prior"] and "GNSS velocity lag" in evs[0].detail
    cal = again.calibration()
    # 25 s do not make the time offset ready: what was saved is carried to the next save
    assert cal is not None and cal.time_offset_s == -0.2 and cal.time_offset_std_s == 0.05
    assert again.cfg.imu.time_offset_s == -0.2  # and it was applied from the first sample
    assert learned.nhc_lever_forward_m is None  # 25 s: the mounting (and so the lever arm) not learned yet


def test_the_learned_lever_arm_is_saved_and_starts_the_next_run() -> None:
    """The IMU -> rear-axle lever arm the INS learns (configured + its states) goes into the calibration
    and is the next start's [ins] odo_lever_arm_m, its std inflated but far below the first start's.
    What is saved is the drive's mean of the converged estimates, not the last one (the estimate wanders)."""
    first = Engine(_config(), "ins")
    states = [o for o in _feed(first, _samples(60.0, 240.0)) if isinstance(o, NavState) and o.extra
              and o.extra.get("mounting_aligned", 0.0) >= 1.0]
    cal = first.calibration()
    assert cal is not None and cal.nhc_lever_forward_m is not None and cal.nhc_lever_down_m is not None
    forward = [s.extra["nhc_lever_x_m"] for s in states if s.extra and 0.0 < s.extra["nhc_lever_x_std_m"] < 0.2]
    assert len(forward) > 100
    mean = sum(forward) / len(forward)  # configured: 0
    print(f"saved {cal.nhc_lever_forward_m:.4f} m, mean of the states {mean:.4f} m, last {forward[-1]:.4f} m")
    # the estimate moves over 60-240 s; the saved value is its mean (over the fixes), not the last one
    assert abs(forward[-1] - mean) > 0.005
    assert abs(cal.nhc_lever_forward_m - mean) < 0.25 * abs(forward[-1] - mean)
    cfg = _config().ins
    assert cal.nhc_lever_forward_std_m is not None and 0.0 < cal.nhc_lever_forward_std_m < cfg.nhc_lever_forward_std_m / 4
    assert cal.nhc_lever_down_std_m is not None and 0.0 < cal.nhc_lever_down_std_m < cfg.nhc_lever_down_std_m / 4
    again = Engine(_config(), "ins", prior=cal)
    assert again.cfg.ins.odo_lever_arm_m[0] == cal.nhc_lever_forward_m
    assert again.cfg.ins.odo_lever_arm_m[2] == cal.nhc_lever_down_m
    assert again.cfg.ins.nhc_lever_forward_std_m < cfg.nhc_lever_forward_std_m


def test_saved_biases_start_the_ins_in_the_mounting_of_the_moment() -> None:
    """Started in motion (no standstill to measure the gyro bias), the INS starts from the saved biases,
    saved in the IMU's axes and rotated into the mounting the engine uses now."""
    drive = _samples(118.6, 135.0)
    saved = Calibration(gyro_bias_radps=(0.0002, -0.0008, 0.0028), accel_bias_mps2=(0.02, 0.02, -0.11),
                        gyro_bias_std_radps=math.radians(20.0 / 3600.0))

    def at_alignment(prior: Calibration | None) -> tuple[Engine, Any]:
        eng = Engine(_config(), "ins", prior=prior)
        out: list[Any] = []
        for k in range(0, len(drive), 10):  # 0.1 s of IMU at a time: stop at the alignment
            for s in drive[k:k + 10]:
                eng.push(s)
            out += eng.advance_to(drive[min(k + 10, len(drive) - 1)].t)
            if any(isinstance(o, Event) and o.kind == "alignment.done" for o in out):
                return eng, eng.supervisor.last_sol
        raise AssertionError("never aligned")

    eng, sol = at_alignment(saved)
    C_vb = np.asarray(eng.C_vb, float)
    assert np.allclose(sol.gyro_bias_radps, C_vb @ np.array(saved.gyro_bias_radps), atol=1e-4)
    assert np.allclose(sol.accel_bias_mps2, C_vb @ np.array(saved.accel_bias_mps2), atol=2e-3)
    # its std: the saved one inflated 3x and the configured bias instability, in quadrature
    assert sol.extra["gyro_bias_std_degph"] == pytest.approx(math.hypot(60.0, _config().noise.gyro_bias_instability_degph),
                                                             rel=0.05)
    back = eng.calibration()  # and saved again in the IMU's axes
    assert back is not None and np.allclose(back.gyro_bias_radps, saved.gyro_bias_radps, atol=1e-4)
    _, cold = at_alignment(None)
    assert abs(cold.gyro_bias_radps[2]) < 1e-4 and cold.extra["gyro_bias_std_degph"] > 1000.0


# ---------------------------------------------------------------------- the daemon and replay

def test_daemon_saves_at_stop_and_the_next_start_uses_it(tmp_path: Path) -> None:
    """Run 1 learns from 3 minutes of the drive and saves at stop; run 2 (live NMEA emulator) starts
    from that file, records it as metadata, and its recording replays exactly only with it."""
    store = CalibrationStore(tmp_path / "state")
    base = _config().to_dict()
    quiet = {"publisher": {"enabled": False}, "events": {"enabled": False}}
    cfg1 = from_dict({**base, **quiet, "recording": {**base["recording"], "enabled": False}})
    d1 = Daemon(cfg1, [], calibration_store=store)
    assert getattr(d1.engine, "prior", "?") is None and d1.metadata[METADATA_NAME] == {"json": "null"}
    _feed(d1.engine, _samples(0.0, 180.0))  # the drivers' part, at the drive's own times

    async def briefly(d: Daemon, cond: Any) -> None:
        stop = asyncio.Event()

        async def scenario() -> None:
            try:
                await until(cond, "the daemon running")
            finally:
                stop.set()

        task = asyncio.get_running_loop().create_task(scenario())
        await d.run(stop, handle_signals=False)
        await task

    asyncio.run(briefly(d1, lambda: d1.ready))
    saved = store.load()
    assert saved is not None and saved.source.startswith("navd run, stopped ")
    assert saved.mounting_rpy_deg is not None and saved.base_mounting_rpy_deg == (180.0, 0.0, 180.0)
    assert saved.time_offset_s is not None and abs(saved.time_offset_s + 0.22) < 0.05  # the drive's offset
    assert saved.gnss_vel_delay_s is not None and saved.gyro_bias_radps is not None

    emu = nmea_emulator.Emulator(source=None, link=tmp_path / "gnss", speed=5.0)
    url = emu.start()
    cfg2 = from_dict({**base, **quiet, "recording": {**base["recording"], "dir": str(tmp_path / "rec")}})
    d2 = Daemon(cfg2, [SteadyImu(), nmea.NmeaDriver(url, options=nmea.options_from_config(cfg2.gnss))],
                calibration_store=store)
    assert getattr(d2.engine, "prior", None) == saved
    assert d2.engine.cfg.imu.time_offset_s == saved.time_offset_s  # type: ignore[attr-defined]
    try:
        asyncio.run(briefly(d2, lambda: d2.hub.published.get("/nav/state", 0) >= 100
                            and d2.hub.published.get("/gnss/fix", 0) >= 5))
    finally:
        emu.stop()
    assert "calibration.prior" in [e.kind for e in d2.events]
    (f,) = d2.recording_files
    assert prior_from_metadata(open_recording(f).metadata) == saved
    res = replay(f, check=True)
    assert res.prior == saved and res.check is not None and res.check["identical"], res.check
    assert res.check["compared"] >= 100
    # the check can fail: without the recorded prior the states are other states
    res = replay(f, check=True, recorded_prior=False)
    assert res.prior is None and res.check is not None and not res.check["identical"]
    # run 2 (a standing IMU: nothing re-learned but the time offset) saved again at its stop, and did not
    # throw away what run 1 had learned
    after = store.load()
    assert after is not None and after.source.startswith("navd run, stopped ")
    assert after.mounting_rpy_deg == saved.mounting_rpy_deg and after.base_mounting_rpy_deg == (180.0, 0.0, 180.0)
    assert after.gnss_vel_delay_s == saved.gnss_vel_delay_s and after.gyro_bias_radps == saved.gyro_bias_radps
