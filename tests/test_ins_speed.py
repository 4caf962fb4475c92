"""The speed work's contracts: the python-float hot-path models equal the reference models,
and a damaged recording reads with counted skips (docs/reliability.md F1)."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from navd.estimation.filters.ins import aiding, nhc_fast
from navd.estimation.filters.ins.ekf import IL, ILX, NX, InsEkf, _inv_small
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import euler_to_quat
from navd.recording.reader import open_recording

SEEDS = Path(__file__).parent / "data" / "fuzz_seeds" / "mcap"


def _random_ekf(rng: np.random.Generator, estimate_mounting: bool) -> InsEkf:
    p = InsParams(estimate_mounting=estimate_mounting, odo_lever_arm_m=tuple(rng.normal(0, 1.0, 3)))
    kf = InsEkf(p)
    r, pi, y = rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(-math.pi, math.pi)
    x = Nominal(lat=0.7, lon=-1.8, h=100.0, v=tuple(rng.normal(0, 10.0, 3)), q=euler_to_quat(r, pi, y))
    x.mount = list(rng.normal(0, 0.03, 2))
    x.lever_z, x.lever_x = rng.normal(0, 0.5), rng.normal(0, 1.5)  # the estimated lever-arm parts
    kf.initialize(x, kf.default_sigmas(1.0, 0.1, 0.02, 0.1))
    kf.last_omega_b = tuple(rng.normal(0, 0.3, 3))
    return kf


@pytest.mark.parametrize("estimate_mounting", [True, False])
def test_fast_nhc_is_aiding_nhc(estimate_mounting: bool) -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        kf = _random_ekf(rng, estimate_mounting)
        cvb = nhc_fast.mount_rows(kf.x.mount[0], kf.x.mount[1])
        np.testing.assert_allclose(np.array(cvb), aiding.mount_dcm(kf.x.mount[0], kf.x.mount[1]), rtol=0, atol=1e-15)
        ref = aiding.nhc(kf, 0.1, 0.3)
        got = nhc_fast.nhc(kf, cvb, 0.1, 0.3)
        for a, b in zip(ref, got, strict=True):
            assert a.shape == b.shape
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


def test_lever_arm_columns_are_the_derivative_of_the_vehicle_velocity() -> None:
    """The NHC / odometer Jacobian columns of the estimated lever-arm parts (down IL, forward ILX) are
    -d v_v / d(estimate) (error = true - estimate): a central difference of the model."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        kf = _random_ekf(rng, True)
        _, J = aiding.vehicle_velocity(kf)
        for col, name in ((IL, "lever_z"), (ILX, "lever_x")):
            x0 = getattr(kf.x, name)
            h = 1e-4
            setattr(kf.x, name, x0 + h)
            vp, _ = aiding.vehicle_velocity(kf)
            setattr(kf.x, name, x0 - h)
            vm, _ = aiding.vehicle_velocity(kf)
            setattr(kf.x, name, x0)
            np.testing.assert_allclose(J[:, col], -(vp - vm) / (2 * h), rtol=1e-7, atol=1e-9)
        assert abs(J[1, ILX]) > 0.0  # the lateral row sees the forward lever (yaw rate x offset)


def test_small_inverse() -> None:
    rng = np.random.default_rng(3)
    for m in (1, 2, 3, 4):
        A = rng.normal(size=(m, m))
        S = A @ A.T + np.eye(m)
        np.testing.assert_allclose(_inv_small(S) @ S, np.eye(m), atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        _inv_small(np.zeros((2, 2)))


def test_dcm_cache_is_read_only_and_follows_the_attitude() -> None:
    kf = _random_ekf(np.random.default_rng(1), True)
    C = kf.dcm()
    with pytest.raises(ValueError):
        C[0, 0] = 2.0
    kf.x.q = euler_to_quat(0.0, 0.0, 0.5)
    assert kf.dcm() is not C and abs(kf.dcm()[1, 0] - math.sin(0.5)) < 1e-15
    assert kf.P.shape == (NX, NX)


def _chunked_copy(tmp_path: Path) -> Path:
    src = SEEDS / "drive0708_zstd.mcap"
    dst = tmp_path / "d.mcap"
    shutil.copy(src, dst)
    return dst


def test_bit_flipped_chunk_is_skipped_and_counted(tmp_path: Path) -> None:
    path = _chunked_copy(tmp_path)
    rec = open_recording(path)
    n_all = sum(1 for _ in rec.messages())
    ci = rec._chunk_indexes[0]
    data = bytearray(path.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length - 20] ^= 0x10  # inside the compressed records
    path.write_bytes(bytes(data))
    rec = open_recording(path)
    got = list(rec.messages())  # no exception
    assert rec.damage.chunks_skipped >= 1 and rec.damage.reasons
    assert len(got) < n_all


def _generic_plain(v: object) -> object:
    """The plain, type-by-isinstance conversion that schema.to_dict's fast path must equal."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _generic_plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
        return [_generic_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _generic_plain(x) for k, x in v.items()}
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


def test_fast_encode_is_the_generic_conversion() -> None:
    import json

    from navd.model import schema
    from navd.model.samples import NavBiases, NavState, NavStd

    msgs = [m.value for m in open_recording(SEEDS / "drive0708_zstd.mcap").messages() if not isinstance(m.value, (bytes, dict))]
    msgs.append(NavState(t=1.0, mode="navigating", filter="ins", lat_deg=45.0, lon_deg=np.float64(7.0), alt_m=None,
                         vel_enu_mps=[1.0, 2.0, 0.0], speed_mps=2.2, heading_deg=10.0, roll_deg=0.1, pitch_deg=-0.2,
                         distance_m=3.0, std=NavStd(position_m=1.0, velocity_mps=0.1, heading_deg=1.0),
                         biases=NavBiases(accel_mps2=list(np.zeros(3)), gyro_radps=[0.0, 1e-5, 2]),
                         t_fused=0.9, extra={"a": 1.5, "b": np.float64(2.0)}))
    assert len(msgs) > 10
    for m in msgs:
        assert schema.encode(m) == json.dumps(_generic_plain(m), separators=(",", ":"), allow_nan=False).encode()
    with pytest.raises(ValueError):
        schema.encode(dataclasses.replace(msgs[-1], speed_mps=math.nan))
