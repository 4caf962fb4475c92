"""Every message type: encode, decode, validate against its own JSON Schema, bad values rejected."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navd.model.samples import (
    MESSAGE_TYPES,
    TOPIC_TYPES,
    Diagnostics,
    Event,
    GnssFix,
    ImuSample,
    NavBiases,
    NavState,
    NavStd,
    ReferencePose,
    WheelSpeed,
    decode,
    encode,
    from_dict,
    json_schema,
    ns_to_t,
    t_to_ns,
    to_dict,
    validate,
)
from navd.model.schema import ValidationError, schema_bytes, schema_name

STD = NavStd(position_m=1.5, velocity_mps=0.2, heading_deg=2.0)
EXAMPLES: dict[type, Any] = {
    ImuSample: ImuSample(t=70461.644, accel_mps2=[1.1, -0.3, 9.8], gyro_radps=[0.01, -0.02, 0.3],
                         mag_ut=[20.0, -3.0, 41.0], t_device=261.916, seq=7),
    GnssFix: GnssFix(t=12.0, quality=1, lat_deg=40.1, lon_deg=-105.1, alt_m=1600.0, t_utc=1752003240.999,
                     vel_ne_mps=[1.0, 2.0], vel_u_mps=-0.1, speed_mps=2.2, course_deg=63.0, hdop=0.9, num_sats=12,
                     h_std_m=1.0, v_std_m=2.5, vel_std_mps=0.1),
    WheelSpeed: WheelSpeed(t=3.0, wheel_mps=[10.0, 10.1, 9.9, 10.0], speed_mps=10.0, wheels=["fl", "fr", "rl", "rr"]),
    NavStd: STD,
    NavBiases: NavBiases(accel_mps2=[0.01, 0.0, -0.02], gyro_radps=[1e-4, 0.0, 2e-4]),
    NavState: NavState(t=5.0, mode="outage", filter="ekf", lat_deg=40.1, lon_deg=-105.1, alt_m=1600.0,
                       vel_enu_mps=[1.0, 2.0, 0.0], speed_mps=2.24, heading_deg=26.6, roll_deg=0.5, pitch_deg=-1.0,
                       distance_m=100.0, std=STD, biases=NavBiases(accel_mps2=[0, 0, 0], gyro_radps=[0, 0, 0]),
                       t_fused=4.7, extra={"scale": 1.01}),
    Event: Event(t=6.0, kind="gnss.lost", detail="no fix for 2.5 s", confidence=0.9, data={"age_s": 2.5}),
    Diagnostics: Diagnostics(t=7.0, devices={"imu": {"state": "ok", "counters": {"frames": 10}}},
                             engine={"mode": "navigating"}, recorder={"file": "x.mcap"}),
    ReferencePose: ReferencePose(t=8.0, lat_deg=40.1, lon_deg=-105.1, alt_m=1600.0, vel_enu_mps=[0.0, 1.0, 0.0],
                                 heading_deg=90.0, h_std_m=0.01, quality=1),
}

# (type, field, bad value, text the error must contain)
BAD: list[tuple[type, str, Any, str]] = [
    (ImuSample, "accel_mps2", [1.0, 2.0], "accel_mps2: expected 3 values"),
    (ImuSample, "gyro_radps", [1.0, "x", 2.0], "gyro_radps[1]: expected a number"),
    (ImuSample, "t", None, "t: required"),
    (ImuSample, "seq", -1, "seq: -1 is below the minimum 0"),
    (ImuSample, "seq", 1.5, "seq: expected an integer"),
    (GnssFix, "lat_deg", 91.0, "lat_deg: 91.0 is above the maximum 90"),
    (GnssFix, "quality", 12, "quality: 12 is above the maximum 9"),
    (GnssFix, "course_deg", -1.0, "course_deg: -1.0 is below the minimum 0"),
    (GnssFix, "h_std_m", -0.5, "h_std_m: -0.5 is below the minimum 0"),
    (NavState, "mode", "flying", "mode: 'flying' is not one of"),
    (NavState, "std", {"position_m": 1.0}, "std.velocity_mps: required field missing"),
    (NavState, "vel_enu_mps", [1.0, 2.0, True], "vel_enu_mps[2]: expected a number"),
    (Event, "confidence", 1.5, "confidence: 1.5 is above the maximum 1"),
    (Event, "kind", 3, "kind: expected a string"),
    (Diagnostics, "devices", [], "devices: expected an object"),
    (ReferencePose, "lon_deg", 181.0, "lon_deg: 181.0 is above the maximum 180"),
    (WheelSpeed, "wheel_mps", "fast", "wheel_mps: expected a list"),
]


def test_every_type_has_an_example() -> None:
    assert set(EXAMPLES) == set(MESSAGE_TYPES) | {NavStd, NavBiases}
    assert set(TOPIC_TYPES.values()) <= set(EXAMPLES)


@pytest.mark.parametrize("cls", list(EXAMPLES), ids=lambda c: c.__name__)
def test_round_trip_and_schema(cls: type) -> None:
    msg = EXAMPLES[cls]
    validate(msg)
    data = encode(msg)
    assert decode(cls, data) == msg
    assert from_dict(cls, to_dict(msg)) == msg
    schema = json_schema(cls)
    assert schema["title"] == schema_name(cls) and schema["title"].startswith("navd.")
    assert json.loads(schema_bytes(cls)) == schema
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(json.loads(data), schema)  # the JSON Schema and the encoder agree
    # Every field is described, with its unit where it has one.
    for f in dataclasses.fields(cls):
        prop = schema["properties"][f.name]
        assert prop.get("description") or prop.get("properties"), f.name
        if f.metadata.get("unit"):
            assert f"[{f.metadata['unit']}]" in prop["description"]


@pytest.mark.parametrize("cls,field,value,text", BAD, ids=[f"{c.__name__}.{f}" for c, f, _, _ in BAD])
def test_bad_values_rejected(cls: type, field: str, value: Any, text: str) -> None:
    d = to_dict(EXAMPLES[cls])
    d[field] = value
    with pytest.raises(ValidationError, match=text.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        from_dict(cls, d)
    # The JSON Schema rejects the same document.
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(d, json_schema(cls))


def test_unknown_and_missing_fields() -> None:
    d = to_dict(EXAMPLES[ImuSample])
    with pytest.raises(ValidationError, match="colour: unknown field"):
        from_dict(ImuSample, {**d, "colour": 1})
    del d["accel_mps2"]
    with pytest.raises(ValidationError, match="accel_mps2: required field missing"):
        from_dict(ImuSample, d)
    with pytest.raises(ValidationError, match="not JSON"):
        decode(ImuSample, b"{not json")


def test_nan_is_never_written_and_never_read() -> None:
    bad = dataclasses.replace(EXAMPLES[ImuSample], t=math.nan)
    with pytest.raises(ValueError):
        encode(bad)
    with pytest.raises(ValidationError, match="t: must be finite"):
        validate(bad)
    with pytest.raises(ValidationError):
        decode(ImuSample, b'{"t": NaN, "accel_mps2": [0,0,0], "gyro_radps": [0,0,0]}')


def test_no_fix_epoch_has_null_position() -> None:
    f = GnssFix(t=1.0, quality=0)
    assert not f.has_fix
    assert json.loads(encode(f))["lat_deg"] is None
    assert decode(GnssFix, encode(f)) == f


def test_time_conversion_keeps_nanoseconds() -> None:
    assert t_to_ns(70461.644) == 70461644000000
    assert ns_to_t(t_to_ns(1.000000001)) == pytest.approx(1.000000001, abs=1e-12)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(t=st.floats(min_value=0, max_value=1e9, allow_nan=False), acc=st.lists(finite, min_size=3, max_size=3),
       gyr=st.lists(finite, min_size=3, max_size=3), seq=st.integers(min_value=0, max_value=2**53))
def test_imu_round_trip_property(t: float, acc: list[float], gyr: list[float], seq: int) -> None:
    s = ImuSample(t=t, accel_mps2=acc, gyro_radps=gyr, seq=seq)
    assert decode(ImuSample, encode(s)) == s


@pytest.mark.parametrize("cls", list(EXAMPLES), ids=lambda c: c.__name__)
def test_fast_frozen_init_is_the_dataclass_init(cls: type) -> None:
    """navd.model.fast_init's __init__ stores what the dataclass-written one stores (all fields given,
    positionally, and only the required ones: defaults and default factories), and the type stays frozen."""
    ex = EXAMPLES[cls]
    fields = dataclasses.fields(cls)
    values = [getattr(ex, f.name) for f in fields]
    required = {f.name: getattr(ex, f.name) for f in fields
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    for args, kwargs in (((), {f.name: v for f, v in zip(fields, values, strict=True)}), (tuple(values), {}),
                         ((), required)):
        got = cls(*args, **kwargs)
        ref = cls.__new__(cls)
        cls._dataclass_init(ref, *args, **kwargs)
        assert got == ref
        assert [type(getattr(got, f.name)) for f in fields] == [type(getattr(ref, f.name)) for f in fields]
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(ex, fields[0].name, values[0])
