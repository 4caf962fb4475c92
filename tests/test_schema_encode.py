"""navd.model.schema.encode (the generated per-type fast path) writes exactly the bytes of the generic
``json.dumps(to_dict(m), separators=(",", ":"), allow_nan=False)``, and refuses what it refused."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from navd.data import bundled_drive_path
from navd.model.samples import (
    Diagnostics,
    Event,
    GnssFix,
    ImuSample,
    NavBiases,
    NavState,
    NavStd,
    ReferencePose,
    WheelSpeed,
)
from navd.model.schema import dumps_compact, encode, to_dict
from navd.recording.reader import open_recording


def generic(m: Any) -> bytes:
    return json.dumps(to_dict(m), separators=(",", ":"), allow_nan=False).encode()


def state(**kw: Any) -> NavState:
    base: dict[str, Any] = dict(
        t=11194.032361640999, mode="navigating", filter="ins", lat_deg=40.09598397669325, lon_deg=-105.14226466755751,
        alt_m=1605.8767059715465, vel_enu_mps=[-8.680450295038533, -0.46986879907493107, 0.20432565278815296],
        speed_mps=8.693157884967848, heading_deg=266.97850429462994, roll_deg=1.4397374328837849,
        pitch_deg=1.0536309297972761, distance_m=686.8969994675411,
        std=NavStd(position_m=1.0912517096286345, velocity_mps=0.1596579097795093, heading_deg=1.0188399307259546),
        biases=NavBiases(accel_mps2=[-0.0878935880483385, 0.06425543479817296, 0.11149471886509145],
                         gyro_radps=[-0.00019393584584966487, -0.0010831868805175943, 1.2e-05]),
        t_fused=11194.025741278001, extra={"odo_scale": 0.0, "mounting_aligned": 1.0, "n": 3, "flag": True})
    base.update(kw)
    return NavState(**base)


REPRESENTATIVE: list[Any] = [
    ImuSample(t=1.0, accel_mps2=[0.1, 0.2, 9.81], gyro_radps=[1e-05, -2.5e-07, 0.0]),
    ImuSample(t=11194.082082331, accel_mps2=[0.6864660143792629, 0.24516599792493507, 9.433996837058663],
              gyro_radps=[-0.007330380028767526, 0.053529250788537666, 0.00479966022835199],
              mag_ut=[21.01622772216797, 3.917088270187378, -48.00748825073242], t_device=None, seq=14706),
    ImuSample(t=2.0, accel_mps2=np.array([0.1, 0.2, 9.81]), gyro_radps=(1, 2, 3),  # numpy, a tuple of ints
              mag_ut=[np.float32(21.5), np.float64(3.25), 1], t_device=np.float64(5.5), seq=np.int64(7)),
    ImuSample(t=1e16, accel_mps2=[-0.0, 1e-300, 5e-324], gyro_radps=[1e300, -1e-7, 123456789.0], seq=True),
    state(),
    state(lat_deg=None, lon_deg=None, alt_m=None, heading_deg=None, roll_deg=None, pitch_deg=None, biases=None,
          t_fused=None, extra=None),
    state(extra={"nested": {"a": [1, 2.5, None], "b": "x\u00e9\"\\"}, "arr": np.array([1.0, 2.0]),
                 "np": np.float64(0.1), "tuple": (1, 2), 3: "int key", "none": None}),
    state(vel_enu_mps=np.array([1.0, 2.0, 3.0]), std={"position_m": 1.0, "velocity_mps": 2.0, "heading_deg": 3.0},
          speed_mps=np.float32(1.5), mode="zvu", filter="lkf \u00fc"),
    GnssFix(t=3.0, quality=0),
    GnssFix(t=3.0, quality=1, lat_deg=40.1, lon_deg=-105.2, alt_m=1600.0, t_utc=1.7e9, vel_ne_mps=[1.0, -2.0],
            num_sats=9, h_std_m=1.5, tod_utc_s=86400.5),
    WheelSpeed(t=4.0, wheel_mps=[1.0, 1.1, 1.2, 1.3], speed_mps=1.15, wheels=["fl", "fr", "rl", "rr"]),
    Event(t=5.0, kind="gnss.lost", detail="no fix for 3.00 s", data={"topic": "/gnss/fix", "last_s": 2.0}),
    Event(t=5.0, kind="x", data={"deep": [{"a": 1}, [1, [2, [3]]]], "f": float(np.float64(2.0))}),
    Diagnostics(t=6.0, devices={"imu": {"state": "ok", "counters": {"frames": 10}, "rate_hz": 100.0}},
                engine={"loops": {"engine": {"overruns": 0}}, "hub": {"published": {"/imu": 5}}}, recorder=None),
    ReferencePose(t=7.0, lat_deg=1.0, lon_deg=2.0, alt_m=3.0, quality=4),
]


@pytest.mark.parametrize("m", REPRESENTATIVE, ids=lambda m: type(m).__name__)
def test_fast_encode_is_byte_identical_to_the_generic_path(m: Any) -> None:
    assert encode(m) == generic(m)
    assert encode(m) == encode(m)  # the memoised function gives the same again


def test_fast_encode_is_byte_identical_on_the_bundled_drive() -> None:
    rec = open_recording(bundled_drive_path())
    n: dict[str, int] = {}
    for m in rec.messages(["/imu", "/gnss/fix", "/nav/state", "/reference", "/odometry/wheel"]):
        if n.get(m.topic, 0) >= 400:
            continue
        n[m.topic] = n.get(m.topic, 0) + 1
        assert encode(m.value) == generic(m.value), m.topic
    assert n.get("/imu") == 400 and n.get("/gnss/fix") == 400


@pytest.mark.parametrize("bad", [
    ImuSample(t=math.nan, accel_mps2=[0.0, 0.0, 0.0], gyro_radps=[0.0, 0.0, 0.0]),
    ImuSample(t=1.0, accel_mps2=[0.0, math.inf, 0.0], gyro_radps=[0.0, 0.0, 0.0]),
    ImuSample(t=1.0, accel_mps2=np.array([0.0, np.nan, 0.0]), gyro_radps=[0.0, 0.0, 0.0]),
    state(extra={"ratio": -math.inf}),
    state(std=NavStd(position_m=math.nan, velocity_mps=0.0, heading_deg=0.0)),
])
def test_nan_and_infinity_are_refused_like_json_dumps(bad: Any) -> None:
    with pytest.raises(ValueError) as generic_err:
        generic(bad)
    with pytest.raises(ValueError) as fast_err:
        encode(bad)
    assert str(fast_err.value) == str(generic_err.value)


def test_a_value_json_cannot_hold_is_a_type_error_like_json_dumps() -> None:
    bad = Event(t=1.0, kind="x", data={"obj": object()})
    with pytest.raises(TypeError):
        generic(bad)
    with pytest.raises(TypeError):
        encode(bad)
    with pytest.raises(TypeError):
        encode({"not": "a message"})  # not a dataclass: refused as before


def test_dumps_compact_is_json_dumps_compact() -> None:
    obj = {"timestamp": {"sec": 1, "nsec": 2}, "frame_id": "w\u00f6rld", "x": [1e-05, 2.5, None, True], "n": 3}
    assert dumps_compact(obj) == json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    with pytest.raises(ValueError):
        dumps_compact({"x": math.nan})
