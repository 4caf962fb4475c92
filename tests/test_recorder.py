"""McapRecorder + open_recording on real MCAP files."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from navd import __version__
from navd.config import Config
from navd.model.location import (
    SCHEMA_NAME,
    location_from_fix,
    location_from_state,
    location_schema,
    write_location,
)
from navd.model.samples import Event, GnssFix, ImuSample, NavBiases, NavState, NavStd, t_to_ns
from navd.recording.reader import open_recording
from navd.recording.writer import McapRecorder, part_path


def _imu(i: int) -> ImuSample:
    return ImuSample(t=i * 0.01, accel_mps2=[0.1 * i, 0.0, 9.81], gyro_radps=[0.0, 0.001 * i, 0.0], seq=i)


def _fix(t: float) -> GnssFix:
    return GnssFix(t=t, quality=1, lat_deg=40.1, lon_deg=-105.1, alt_m=1600.0, h_std_m=1.2, v_std_m=2.5,
                   vel_ne_mps=[1.0, 2.0], vel_u_mps=0.1, course_deg=63.4)


def _state(t: float) -> NavState:
    return NavState(t=t, mode="navigating", filter="ekf", lat_deg=40.1, lon_deg=-105.1, alt_m=1600.0,
                    vel_enu_mps=[2.0, 1.0, 0.0], speed_mps=2.24, heading_deg=-30.0, roll_deg=0.1, pitch_deg=0.2,
                    distance_m=12.0, std=NavStd(position_m=0.5, velocity_mps=0.1, heading_deg=1.0),
                    biases=NavBiases(accel_mps2=[0, 0, 0], gyro_radps=[0, 0, 0]))


def test_round_trip_all_channel_kinds(tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    cfg = Config()
    rec = McapRecorder(out, config=cfg, metadata={"navd": {"source": "unit test"}, "session": {"k": {"a": 1}}})
    assert part_path(out).exists() and not out.exists()
    for i in range(300):
        rec.write("/imu", _imu(i), t_to_ns(i * 0.01), i)
        if i % 100 == 0:
            rec.write("/gnss/fix", _fix(i * 0.01), t_to_ns(i * 0.01))
            rec.write_raw("/raw/nmea", b"$GPGGA,1*00\r\n", t_to_ns(i * 0.01))
            write_location(rec, "/gnss/location", location_from_fix(_fix(i * 0.01)), t_to_ns(i * 0.01))
    rec.write("/nav/state", _state(3.0), t_to_ns(3.0))
    rec.write("/nav/events", Event(t=3.0, kind="gnss.lost", detail="x"), t_to_ns(3.0))
    assert rec.close() == out
    assert out.exists() and not part_path(out).exists()

    r = open_recording(out)
    assert not r.recovered and r.recovery is None
    assert r.metadata["navd"]["version"] == __version__
    assert json.loads(r.metadata["navd"]["config"]) == cfg.to_dict()
    assert r.metadata["navd"]["source"] == "unit test"
    assert json.loads(r.metadata["session"]["k"]) == {"a": 1}
    assert r.topics["/imu"] == "navd.ImuSample" and r.topics["/raw/nmea"] == ""
    assert r.topics["/gnss/location"] == SCHEMA_NAME
    imus = list(r.messages("/imu"))
    assert [m.value for m in imus] == [_imu(i) for i in range(300)]
    assert [m.sequence for m in imus] == list(range(300))
    assert imus[5].log_time_ns == t_to_ns(0.05)
    raw = list(r.messages(["/raw/nmea"]))
    assert [m.value for m in raw] == [b"$GPGGA,1*00\r\n"] * 3
    (state,) = [m.value for m in r.messages("/nav/state")]
    assert state == _state(3.0)
    locs = [m.value for m in r.messages("/gnss/location")]
    assert len(locs) == 3 and locs[0]["latitude"] == 40.1
    s = r.summary
    assert s["/imu"].count == 300 and s["/imu"].rate_hz == pytest.approx(100.0)
    assert s["/gnss/fix"].count == 3 and s["/gnss/fix"].gaps == []
    assert r.config() == cfg
    # Time window: start inclusive, end exclusive.
    win = list(r.messages("/imu", start_ns=t_to_ns(1.0), end_ns=t_to_ns(1.1)))
    assert [m.value.seq for m in win] == list(range(100, 110))


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_chunks_are_compressed(tmp_path: Path, compression: str) -> None:
    out = tmp_path / "c.mcap"
    with McapRecorder(out, compression=compression, chunk_size=16 * 1024) as rec:
        for i in range(2000):
            rec.write("/imu", _imu(i), t_to_ns(i * 0.01))
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 1
    assert {c.compression for c in summary.chunk_indexes} == {compression}
    assert sum(c.compressed_size for c in summary.chunk_indexes) < sum(c.uncompressed_size for c in summary.chunk_indexes) / 3


def test_flush_puts_data_on_disk_before_close(tmp_path: Path) -> None:
    out = tmp_path / "f.mcap"
    rec = McapRecorder(out, flush_interval_s=None)
    size0 = part_path(out).stat().st_size
    assert size0 > 0  # header + metadata are flushed at once
    for i in range(100):
        rec.write("/imu", _imu(i), t_to_ns(i * 0.01))
    assert part_path(out).stat().st_size == size0  # still in the open chunk
    assert not rec.maybe_flush()  # flush_interval_s=None: never on time
    rec.flush()
    assert part_path(out).stat().st_size > size0
    assert open_recording(part_path(out)).count("/imu") == 100
    rec.close()


def test_maybe_flush_on_time(tmp_path: Path) -> None:
    out = tmp_path / "t.mcap"
    now = [100.0]
    rec = McapRecorder(out, flush_interval_s=0.05, clock=lambda: now[0])
    rec.write("/imu", _imu(0), 0)
    flushes = rec.flushes
    now[0] += 0.049
    assert not rec.maybe_flush()
    now[0] += 0.001  # the interval has passed on the injected clock
    assert rec.maybe_flush() and rec.flushes == flushes + 1
    assert not rec.maybe_flush()  # and it counts from that flush
    rec.close()


def test_wrong_type_on_contract_topic(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "w.mcap")
    with pytest.raises(TypeError, match="/imu carries ImuSample"):
        rec.write("/imu", _fix(0.0), 0)
    rec.write("/nav/state/ekf", _state(1.0), 1)  # any other topic takes any navd type
    with pytest.raises(ValueError, match="log_time_ns must be >= 0"):
        rec.write("/imu", _imu(0), -5)
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.write("/imu", _imu(0), 0)


def test_location_fix_matches_foxglove_schema() -> None:
    schema = location_schema()
    assert schema["title"] == "foxglove.LocationFix"
    loc = location_from_fix(_fix(12.5))
    assert loc is not None
    jsonschema.validate(loc, schema)
    assert loc["timestamp"] == {"sec": 12, "nsec": 500_000_000}
    assert loc["position_covariance"][0] == pytest.approx(1.44) and loc["position_covariance"][8] == pytest.approx(6.25)
    assert loc["velocity"] == {"x": 2.0, "y": 1.0, "z": 0.1}  # ENU from north/east
    nav = location_from_state(_state(2.0))
    assert nav is not None
    jsonschema.validate(nav, schema)
    assert 0 <= nav["heading"] < 6.2832
    assert location_from_fix(GnssFix(t=1.0, quality=0)) is None
    bad = dict(loc, position_covariance=[1.0])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_stored_schema_is_the_message_schema(tmp_path: Path) -> None:
    from navd.model.schema import json_schema

    out = tmp_path / "s.mcap"
    with McapRecorder(out) as rec:
        rec.write("/imu", _imu(1), 10)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        (schema,) = summary.schemas.values()
        assert schema.encoding == "jsonschema" and schema.name == "navd.ImuSample"
        assert json.loads(schema.data) == json_schema(ImuSample)
        (_, ch, msg) = next(reader.iter_messages())
        jsonschema.validate(json.loads(msg.data), json.loads(schema.data))
        assert ch.message_encoding == "json"


def test_invalid_navd_message_in_a_file_is_caught_on_read(tmp_path: Path) -> None:
    from navd.model.schema import ValidationError, json_schema

    out = tmp_path / "bad.mcap"
    with McapRecorder(out) as rec:
        rec.write("/imu", _imu(1), 1)
        # Another writer put a 2-element accel under navd's schema name.
        rec.write_json("/imu2", "navd.ImuSample", json_schema(ImuSample),
                       {"t": 0.0, "accel_mps2": [1.0, 2.0], "gyro_radps": [0, 0, 0]}, 2)
    r = open_recording(out)
    with pytest.raises(ValidationError, match="accel_mps2: expected 3 values"):
        list(r.messages("/imu2"))
    assert [m.value for m in r.messages("/imu", validate=False)] == [_imu(1)]


def test_config_from_another_version_loads(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    out = tmp_path / "old.mcap"
    stored = Config().to_dict()
    stored["imu"]["removed_key"] = 1
    stored["gone_section"] = {"a": 1}
    del stored["gnss"]["uere_m"]
    stored["imu"]["mounting_rpy_deg"] = [1.0, 2.0, 3.0]
    with McapRecorder(out, metadata={"navd": {"config": json.dumps(stored)}}) as rec:
        rec.write("/imu", _imu(0), 0)
    with caplog.at_level("WARNING"):
        cfg = open_recording(out).config()
    assert cfg.imu.mounting_rpy_deg == [1.0, 2.0, 3.0]
    assert cfg.gnss.uere_m == Config().gnss.uere_m
    assert "[imu] removed_key" in caplog.text and "[gone_section]" in caplog.text
