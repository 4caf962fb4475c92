"""Vehicle events on constructed signals with known events, the streaming API, `navd events`."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from navd.analysis.events import EventDetector, detect
from navd.cli import main
from navd.config import Config
from navd.data import bundled_drive_path
from navd.model.samples import Event, GnssFix, ImuSample, t_to_ns
from navd.recording.writer import McapRecorder

G = 9.80665
T0 = 1000.0  # navd timeline offset of the constructed drive


def _scenario(seed: int = 0, rate: float = 100.0, gnss: bool = True) -> tuple[list[ImuSample], list[GnssFix]]:
    """100 s at 100 Hz in the vehicle frame (FRD):

    engine idling (28 Hz line) until 10 s, off until 40 s (start-up shake), a door slam at
    20 s, a passenger moving 30-32.5 s (leaves the car tilted), then from 60 s a 2 m/s^2
    acceleration with two 0.4 s gear-shift dips at 66 s and 72 s, cruising from 80 s.
    """
    rng = np.random.default_rng(seed)
    n = int(100 * rate)
    t = np.arange(n) / rate
    a = np.zeros((n, 3))
    a[:, 2] = -G
    g = np.zeros((n, 3))
    eng = np.where((t >= 10) & (t < 40), 0.0, 1.0)
    a += 0.15 * np.sin(2 * np.pi * 28 * t)[:, None] * np.array([1.0, 0.6, 1.2]) * eng[:, None]
    crank = (t >= 40) & (t < 40.6)
    a[crank] += 0.6 * np.sin(2 * np.pi * 12 * t[crank])[:, None]
    td = t - 20.0
    m = (td >= 0) & (td < 1.0)
    a[m, 1] += 0.6 * np.exp(-td[m] / 0.12) * np.sin(2 * np.pi * 2.5 * td[m])
    g[m, 0] += 0.05 * np.exp(-td[m] / 0.12) * np.sin(2 * np.pi * 2.5 * td[m])
    tp = t - 30.0
    m = (tp >= 0) & (tp < 2.5)
    env = np.sin(np.pi * tp[m] / 2.5)
    a[m, 1] += 0.2 * env * np.sin(2 * np.pi * 1.2 * tp[m])
    g[m, 0] += 0.02 * env * np.sin(2 * np.pi * 1.2 * tp[m])
    a[t >= 32.5, 1] += 0.05
    acc = np.where((t >= 60) & (t < 80), 2.0, 0.0)
    for tc in (66.0, 72.0):
        acc[np.abs(t - tc) < 0.2] = 0.2
    a[:, 0] += acc
    v = np.cumsum(acc) / rate
    a += rng.normal(0, 0.01, (n, 3))
    g += rng.normal(0, 0.002, (n, 3))
    imu = [ImuSample(t=T0 + float(t[i]), accel_mps2=a[i].tolist(), gyro_radps=g[i].tolist(), seq=i) for i in range(n)]
    fixes = [
        GnssFix(t=T0 + float(k), quality=1, lat_deg=40.0, lon_deg=-105.0, alt_m=1600.0, speed_mps=float(v[int(k * rate)]))
        for k in range(100)
    ] if gnss else []
    return imu, fixes


EXPECTED = [
    ("vehicle.engine_off", 10.0, 0.5),
    ("vehicle.door", 20.0, 0.3),
    ("vehicle.passenger", 30.0, 1.0),
    ("vehicle.engine_on", 40.0, 0.5),
    ("vehicle.gear_shift", 66.0, 0.15),
    ("vehicle.gear_shift", 72.0, 0.15),
]


def _check(events: list[Event], expected: list[tuple[str, float, float]]) -> None:
    got = [(e.kind, e.t - T0) for e in events]
    assert len(events) == len(expected), got
    for e, (kind, t, tol) in zip(events, expected, strict=True):
        assert e.kind == kind, got
        assert abs(e.t - T0 - t) <= tol, got
        assert e.confidence is not None and 0.5 <= e.confidence <= 1.0, (e.kind, e.confidence)


@pytest.mark.parametrize("seed", [0, 1])
def test_constructed_drive_all_events(seed: int) -> None:
    imu, fixes = _scenario(seed)
    events, det = detect([*imu, *fixes], Config())
    _check(events, EXPECTED)
    assert [k for k, _, _ in det.engine_intervals] == ["on", "off", "on"]
    gear = [e for e in events if e.kind == "vehicle.gear_shift"]
    assert all(1.5 < e.data["dip_mps2"] < 2.1 and 0.3 < e.data["width_s"] < 0.5 for e in gear)  # type: ignore[index]
    assert events[2].data["tilt_change_deg"] > 0.2  # type: ignore[index]  # the passenger left it tilted


def test_streaming_push_returns_events_in_time_order() -> None:
    imu, fixes = _scenario(0)
    det = EventDetector(Config())
    stream = sorted([*imu, *fixes], key=lambda s: s.t)
    out: list[Event] = []
    first_seen: dict[float, float] = {}
    for s in stream:
        new = det.push(s)
        for e in new:
            first_seen[e.t] = s.t
        out += new
    out += det.finish()
    _check(out, EXPECTED)
    assert [e.t for e in out] == sorted(e.t for e in out)
    # live latency: 5 s look-ahead + a 1 s window (+ the engine hold for engine events)
    assert all(first_seen[e.t] - e.t < 9.0 for e in out if e.t in first_seen)
    assert len(first_seen) >= 5
    assert det.counters["imu"] == len(imu) and det.counters["events"] == len(out)


def test_quiet_standstill_and_cruise_give_no_events() -> None:
    rng = np.random.default_rng(9)
    det = EventDetector(Config())
    out: list[Event] = []
    for i in range(6000):  # 60 s: engine idling, nobody moves, then a steady cruise
        t = i / 100.0
        a = [0.1 * np.sin(2 * np.pi * 28 * t) + rng.normal(0, 0.01), rng.normal(0, 0.01), -G + rng.normal(0, 0.01)]
        out += det.push(ImuSample(t=t, accel_mps2=a, gyro_radps=list(rng.normal(0, 0.002, 3))))
        if i % 100 == 0:
            out += det.push(GnssFix(t=t, quality=1, lat_deg=0.0, lon_deg=0.0, alt_m=0.0, speed_mps=0.0 if t < 30 else 15.0))
    out += det.finish()
    assert out == []
    assert det.engine_state == "on"


def test_without_gnss_and_with_a_gap() -> None:
    imu, _ = _scenario(0, gnss=False)
    # without GNSS, standstill is judged from the low-passed gyro: the passenger's rocking
    # (1.1 deg/s) must stay below that threshold to be seen at standstill
    cfg = Config()
    cfg = replace(cfg, events=replace(cfg.events, standstill_gyro_degps=2.0))
    events, det = detect(imu[:5000], cfg)  # standstill part only: engine off/on, door, passenger
    kinds = [e.kind for e in events]
    assert kinds == ["vehicle.engine_off", "vehicle.door", "vehicle.passenger", "vehicle.engine_on"]
    late = [replace(s, t=s.t + 30.0) for s in imu[5000:]]
    det2 = EventDetector(Config())
    for s in imu[:5000] + late:
        det2.push(s)
    det2.finish()
    assert det2.counters["gaps"] == 1
    assert det2.push(imu[0]) == [] and det2.counters["out_of_order"] == 1


def test_events_cli_on_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    imu, fixes = _scenario(1)
    path = tmp_path / "drive.mcap"
    rec = McapRecorder(path, config=Config())
    for s in sorted([*imu, *fixes], key=lambda s: s.t):
        rec.write("/imu" if isinstance(s, ImuSample) else "/gnss/fix", s, t_to_ns(s.t))
    rec.close()
    assert main(["events", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    kinds = [e["kind"] for e in doc["events"]]
    assert kinds == [k for k, _, _ in EXPECTED]
    assert all(0 <= e["confidence"] <= 1 and "t" in e for e in doc["events"])
    assert [x["state"] for x in doc["engine"]] == ["on", "off", "on"]
    assert main(["events", str(path), "--min-confidence", "0.99"]) == 0
    assert "events" in capsys.readouterr().out
    assert main(["events", str(tmp_path / "nope.mcap")]) == 2


def test_bundled_drive_start() -> None:
    """The real drive's first 60 s: engine idling (no engine events), a drive-off with a shift."""
    from navd.recording.reader import open_recording

    rec = open_recording(bundled_drive_path())
    t_first = next(iter(rec.messages(topics=["/imu"]))).value.t
    end_ns = t_to_ns(t_first + 60.0)  # imported data: log time = sample time
    msgs = [m.value for m in rec.messages(topics=["/imu", "/gnss/fix"], end_ns=end_ns) if m.value.t < t_first + 60.0]
    assert len(msgs) > 5500
    events, det = detect(msgs, rec.config())
    kinds = {e.kind for e in events}
    assert not any(k.startswith("vehicle.engine") for k in kinds)
    assert det.engine_intervals and det.engine_intervals[0][0] == "on"
    assert "vehicle.gear_shift" in kinds
    shift = [e for e in events if e.kind == "vehicle.gear_shift"]
    assert all(e.t - t_first > 34.0 for e in shift)  # only after the car moves off at ~34 s
