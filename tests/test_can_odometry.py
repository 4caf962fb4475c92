"""CAN odometry: the real comma2k19 RAV4 log, DBC errors, log formats, a live virtual bus."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import cantools
import numpy as np
import pytest
from driver_waits import until

from drivers.base import Backoff, RawChunk
from drivers.can_odometry import (
    CanOdometryDecoder,
    CanOdometryDriver,
    DbcError,
    Frame,
    WheelSpec,
    WheelSpeedDecoder,
    decode_frames,
    driver_from_config,
    encode_frames,
    load_dbc,
)
from emulators.can import Emulator
from navd import config as navd_config
from navd.cli import main
from navd.importers.can_log import import_can
from navd.model.samples import WheelSpeed
from navd.recording.reader import open_recording

D = Path(__file__).parent / "data" / "comma2k19"
RAW = D / "b0c9d2329ad1606b_2018-08-02--08-34-47" / "40" / "processed_log" / "CAN" / "raw_can"
DBC = D / "dbc" / "toyota_rav4_2017_pt_generated.dbc"
DBC_2018 = D / "dbc" / "toyota_rav4_2017_pt_generated.2018-08-29_f70b8dc.dbc"
BUS0 = navd_config.from_dict({"can": {"log_channel": "0"}})


def test_licenses_copied() -> None:
    assert (D / "LICENSE.comma2k19").exists() and (D / "dbc" / "LICENSE.opendbc").exists()


def test_comma_import_equals_direct_cantools_decode(tmp_path: Path) -> None:
    res = import_can(RAW, DBC, tmp_path / "can.mcap", BUS0)
    assert res.counts["/odometry/wheel"] == 4974
    got = [m.value for m in open_recording(res.path).messages(topics=["/odometry/wheel"])]
    assert len(got) == 4974 and all(isinstance(w, WheelSpeed) for w in got)
    # the oracle: cantools directly on the arrays, bus 0, id 0xAA
    t, src, addr = (np.load(RAW / n) for n in ("t", "src", "address"))
    data = np.load(RAW / "data")
    sel = np.nonzero((src == 0) & (addr == 0xAA))[0]
    assert len(sel) == 4974
    db: Any = cantools.database.load_file(str(DBC))
    order = ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"]
    for w, i in zip(got, sel, strict=True):
        raw = np.frombuffer(data[i : i + 1].tobytes(), dtype=np.uint8).tobytes()
        ref: dict[str, float] = db.decode_message(0xAA, raw, decode_choices=False)
        assert w.t == pytest.approx(float(t[i]), abs=1e-9)
        assert w.wheel_mps == pytest.approx([ref[s] / 3.6 for s in order], abs=1e-12)
        assert w.speed_mps == pytest.approx((ref["WHEEL_SPEED_RL"] + ref["WHEEL_SPEED_RR"]) / 7.2, abs=1e-12)
    speeds = np.array([w.speed_mps for w in got])
    assert speeds.min() > 7.5 and speeds.max() < 20.5  # SOURCES.md: 8.0-19.8 m/s
    # every frame kept raw, re-decodable by the same stream decoder (replay)
    raw_frames = []
    for m in open_recording(res.path).messages(topics=["/raw/can"]):
        frames, rest = decode_frames(m.value)
        assert rest == 0
        raw_frames += frames
    assert len(raw_frames) == 135468


def test_2018_dbc_gives_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(DbcError, match=r"f70b8dc\.dbc: line 4, column 1: invalid syntax at: CM_"):
        load_dbc(DBC_2018)
    rc = main(["import", "can", str(RAW), "--dbc", str(DBC_2018), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert rc == 2 and "line 4" in err and "f70b8dc.dbc" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
    # the daemon's start-up path: a ConfigError (exit 2 in the CLI) naming the file and the line
    cfg = navd_config.from_dict({"can": {"enabled": True, "dbc": str(DBC_2018)}})
    with pytest.raises(navd_config.ConfigError, match=r"f70b8dc\.dbc: line 4"):
        driver_from_config(cfg.can)
    with pytest.raises(DbcError, match="cannot read DBC"):
        load_dbc(tmp_path / "missing.dbc")
    with pytest.raises(DbcError, match="no signal WHEEL_SPEED_XX"):
        WheelSpeedDecoder(load_dbc(DBC), WheelSpec(wheel_signals=("WHEEL_SPEED_XX",) * 4))


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_python_can_log_formats(tmp_path: Path, suffix: str) -> None:
    """Write the first 2000 bus-0 frames of the comma log with python-can's loggers, import them back."""
    import can

    t, src, addr = (np.load(RAW / n) for n in ("t", "src", "address"))
    rows = np.load(RAW / "data").view(np.uint8).reshape(-1, 8)
    sel = np.nonzero(src == 0)[0][:2000]
    path = tmp_path / f"drive{suffix}"
    with can.Logger(str(path)) as logger:
        for i in sel:
            logger.on_message_received(can.Message(timestamp=float(t[i]), arbitration_id=int(addr[i]),
                                                   data=rows[i].tobytes(), is_extended_id=False, channel=0))
    n_wheel = int(np.sum(addr[sel] == 0xAA))
    res = import_can(path, DBC, tmp_path / "x.mcap", None)
    assert res.counts["/odometry/wheel"] == n_wheel > 50
    assert res.counters["frames"] == 2000 and res.counters["decode_errors"] == 0


def test_record_encoding_roundtrip_and_garbage() -> None:
    frames = [Frame(1.5, 0xAA, bytes(range(8))), Frame(2.0, 0x18FEF100, b"\x01", 1, 3), Frame(2.5, 0, b"", 4)]
    blob = encode_frames(frames)
    assert decode_frames(blob) == (frames, 0)
    dec = CanOdometryDecoder(WheelSpeedDecoder(load_dbc(DBC), WheelSpec()))
    # split in odd pieces: partial records are carried over
    out = []
    for i in range(0, len(blob), 7):
        out += dec.feed(blob[i : i + 7], 10.0)
    c = dec.counters()
    assert c["frames"] == 3 and c["error_frames"] == 1 and c["wheel_frames"] == 1 and len(out) == 1


def test_virtual_bus_100hz_with_bus_errors() -> None:
    """CAN emulator at 100 Hz on a python-can virtual bus -> driver; error frames, short frames,
    a bus that raises, and a silent period are all counted, and the driver keeps delivering."""
    import can

    spec = WheelSpec()
    emu = Emulator(DBC, [(0.0, 10.0), (10.0, 15.0)], spec, channel="navd-test-can", rate_hz=100.0,
                      scale_error=0.0, noise_mps=0.0, error_frame_rate=0.05, bad_dlc_rate=0.05, seed=3)
    opened = {"n": 0}

    class FlakyBus:
        """A real virtual bus whose first connection fails with a CanOperationError after 50 frames."""

        def __init__(self) -> None:
            opened["n"] += 1
            self.bus = can.Bus(interface="virtual", channel="navd-test-can")
            self.left = 50 if opened["n"] == 1 else 10**9

        def recv(self, timeout: float | None = None) -> can.Message | None:
            self.left -= 1
            if self.left < 0:
                raise can.CanOperationError("bus-off (injected)")
            return self.bus.recv(timeout=timeout)

        def shutdown(self) -> None:
            self.bus.shutdown()

    dec = CanOdometryDecoder(WheelSpeedDecoder(load_dbc(DBC), spec))
    drv = CanOdometryDriver(dec, silent_timeout_s=0.3, backoff=Backoff(0.05, 0.2), bus_factory=FlakyBus)
    got: list[WheelSpeed] = []
    raw: list[RawChunk] = []
    states: list[str] = []

    def emit(x: object) -> None:
        if isinstance(x, WheelSpeed):
            got.append(x)
        elif isinstance(x, RawChunk):
            raw.append(x)

    async def scenario() -> None:
        task = asyncio.create_task(drv.run(emit))
        await until(lambda: drv.c["connects"] == 1, "the open")  # virtual bus delivers only to open buses
        emu.start()
        await until(lambda: drv.c["read_errors"] == 1 and drv.c["connects"] == 2 and len(got) > 80,
                    "the injected bus error, the reconnect and 80 samples")
        emu.silence(0.8)
        await until(lambda: drv.state() != "ok", "the silence")
        states.append(drv.state())
        await until(lambda: drv.state() == "ok", "wheel speeds again")
        states.append(drv.state())
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    try:
        asyncio.run(scenario())
    finally:
        emu.stop()
    c = drv.counters()
    assert c["read_errors"] == 1 and c["connects"] == 2
    assert c["error_frames"] > 0 and c["decode_errors"] > 0
    assert c["silent_periods"] >= 1 and states == ["silent", "ok"]
    assert drv.transitions[-1][1] == "disconnected" and "error" in [s for _, s in drv.transitions]
    assert all(isinstance(r.data, bytes) and r.topic == "/raw/can" for r in raw)
    for w in got:  # the profile is 10..15 m/s, no scale error or noise here
        assert w.speed_mps is not None
        assert 9.9 <= w.speed_mps <= 15.1 and w.wheel_mps == pytest.approx([w.speed_mps] * 4, abs=0.006)
    ts = [w.t for w in got]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    dt = np.diff(ts)
    assert np.median(dt) == pytest.approx(0.01, abs=0.003)


def test_emulator_scale_error_and_noise_are_seeded() -> None:
    spec = WheelSpec()
    wheel = WheelSpeedDecoder(load_dbc(DBC), spec)
    a = Emulator(DBC, [(0.0, 20.0), (5.0, 20.0)], spec, scale_error=0.02, noise_mps=0.05, seed=7)
    b = Emulator(DBC, [(0.0, 20.0), (5.0, 20.0)], spec, scale_error=0.02, noise_mps=0.05, seed=7)
    assert a.scales == b.scales and any(abs(k - 1.0) > 0.002 for k in a.scales)
    ws = [wheel.decode(a.frame_data(i / 100), i / 100) for i in range(400)]
    mean = np.mean([w.wheel_mps for w in ws], axis=0)
    # the DBC resolution is 0.01 km/h; the mean over 400 frames recovers each wheel's scale
    assert mean == pytest.approx([20.0 * k for k in a.scales], abs=0.02)
    assert np.std([w.wheel_mps[0] for w in ws]) == pytest.approx(0.05, rel=0.25)


def test_demo_dbc_matches_the_rav4_layout() -> None:
    from emulators.can import DEMO_DBC

    demo = WheelSpeedDecoder(load_dbc(DEMO_DBC), WheelSpec())
    rav4 = WheelSpeedDecoder(load_dbc(DBC), WheelSpec())
    payload = bytes([0x1A, 0x3F, 0x1A, 0x40, 0x1A, 0x41, 0x1A, 0x42])
    assert demo.frame_id == rav4.frame_id == 0xAA
    assert demo.decode(payload, 0.0).wheel_mps == rav4.decode(payload, 0.0).wheel_mps
