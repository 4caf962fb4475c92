"""Rebuild tests/data/fuzz_seeds/ from real streams (``python bench/fuzz.py --make-seeds``).

Sources (all BSD/MIT, see tests/data/fuzz_seeds/README.md): the gpsd NMEA captures in
tests/data/gpsd (BSD-2-Clause), the bundled drive navd/data/drive_0708.mcap and its
rtklib files (BSD-3-Clause) played through navd's own emulators, the comma2k19 RAV4 CAN
log and its opendbc DBC in tests/data/comma2k19 (MIT).  Seeds are kept small (a few KB)
so the fuzzer runs fast; the first seed of each stream target (``00_*``) is clean and
is also the "valid stream after damage" of the splice property.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from fuzz_targets import CSV_SEP, RAV4_DBC, ROOT, SEEDS_DIR

GPSD = ROOT / "tests" / "data" / "gpsd"
COMMA = ROOT / "tests" / "data" / "comma2k19" / "b0c9d2329ad1606b_2018-08-02--08-34-47" / "40" / "processed_log" / "CAN" / "raw_can"
GPSD_LOGS = ("neo-m8n", "bu353s4", "gp-320fw-2019-04-06-overflow", "saab-r4", "mtk-3301", "sirfstarv-nmea",
             "GPSmap-76S", "beidou-bd")


def _write(target: str, name: str, data: bytes) -> None:
    d = SEEDS_DIR / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data)


def _drive() -> Path:
    from navd.data import bundled_drive_path

    return bundled_drive_path()


def nmea_seeds() -> None:
    from emulators.nmea import epochs_from_fixes, fixes_from_recording

    epochs = epochs_from_fixes(fixes_from_recording(_drive())[40:52])
    _write("nmea", "00_emulator_drive0708.nmea", b"".join(line for ep in epochs for line in ep.lines))
    for name in GPSD_LOGS:
        raw = (GPSD / f"{name}.log").read_bytes()
        cut = raw[:2500]
        _write("nmea", f"gpsd_{name}.nmea", cut[: cut.rfind(b"\n") + 1] or cut)


def _imu_emulator(protocol: str) -> object:
    from emulators import motionnode
    from emulators.imu_sources import RecordedSource

    full = RecordedSource.from_mcap(_drive())
    i0 = 3000  # the car is moving: every channel changes
    src = RecordedSource("drive0708", [t - full.t_s[i0] for t in full.t_s[i0 : i0 + 400]], full.values[i0 : i0 + 400])
    return motionnode.Emulator(src, rate_hz=100.0, protocol=protocol, autostart=False)


def imu_seeds() -> None:
    emu = _imu_emulator("sdk")
    frames = [emu.encode_sample(k)[0] for k in range(120)]  # type: ignore[attr-defined]
    _write("sdk", "00_emulator_drive0708.sdk", emu.handshake() + b"".join(frames))  # type: ignore[attr-defined]
    _write("sdk", "emulator_frames_only.sdk", b"".join(frames[60:]))
    emu = _imu_emulator("legacy-serial")
    packets = [emu.encode_sample(k)[0] for k in range(150)]  # type: ignore[attr-defined]
    _write("legacy", "00_emulator_drive0708.legacy", b"".join(packets))


def can_seeds() -> None:
    import numpy as np

    from drivers.can_odometry import Frame, encode_frames

    t = np.load(COMMA / "t")
    src = np.load(COMMA / "src")
    addr = np.load(COMMA / "address")
    data = np.load(COMMA / "data")
    keep = [i for i in range(20000) if src[i] == 0 and addr[i] in (170, 180, 37, 36)][:240]
    frames = [Frame(float(t[i]), int(addr[i]), bytes(data[i]), 0, int(src[i])) for i in keep]
    _write("can", "00_comma2k19_rav4.can", encode_frames(frames))
    mixed = [Frame(float(t[i]), int(addr[i]), bytes(data[i]), 0, int(src[i])) for i in range(300)]
    _write("can", "comma2k19_all_buses.can", encode_frames(mixed))


def dbc_seeds() -> None:
    _write("dbc", "demo_wheel_speeds.dbc", (ROOT / "navd" / "data" / "demo_wheel_speeds.dbc").read_bytes())
    lines = RAV4_DBC.read_text(encoding="utf-8").splitlines(keepends=True)
    head = [ln for ln in lines[:40] if not ln.startswith(("BO_", " SG_"))]
    blocks: list[str] = []
    take = False
    for ln in lines:
        if ln.startswith("BO_ "):
            take = ln.split()[1] in ("170", "180", "37")
        if take:
            blocks.append(ln)
    _write("dbc", "rav4_wheel_speeds.dbc", "".join(head + blocks).encode("utf-8"))


def toml_seeds() -> None:
    from navd import config as cfg

    _write("toml", "default.toml", cfg.render_default().encode("utf-8"))
    _write("toml", "small.toml", (
        b'[imu]\ndriver = "motionnode"\nurl = "/dev/ttyUSB0"\nrate_hz = 100.0\n\n'
        b'[gnss]\ndriver = "nmea"\nurl = "/dev/ttyACM0"\nbaud = 9600\n\n'
        b'[can]\nenabled = true\ndbc = "car.dbc"\nwheel_names = ["fl", "fr", "rl", "rr"]\n\n'
        b'[vehicle]\nname = "car-1"\n'))


def csv_seeds() -> None:
    from navd.model import topics
    from navd.recording.reader import open_recording

    rec = open_recording(_drive())
    imu = ["t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps"]
    for i, m in enumerate(rec.messages(topics.IMU)):
        if i >= 40:
            break
        s = m.value
        imu.append(",".join(f"{v:.6f}" for v in (s.t, *s.accel_mps2, *s.gyro_radps)))
    gnss = ["t_s,lat_deg,lon_deg,alt_m,speed_mps,course_deg,h_std_m,quality,num_sats"]
    for i, m in enumerate(rec.messages(topics.GNSS_FIX)):
        if i >= 4:
            break
        f = m.value
        gnss.append(",".join(str(v if v is not None else "") for v in (
            f.t, f.lat_deg, f.lon_deg, f.alt_m, f.speed_mps, f.course_deg, f.h_std_m, f.quality, f.num_sats)))
    _write("csv", "drive0708.csv", ("\n".join(imu) + "\n").encode() + CSV_SEP + ("\n".join(gnss) + "\n").encode())


def rtklib_seeds() -> None:
    d = ROOT / "navd" / "data" / "rtklibexplorer-drive-0708"
    pos = (d / "gnss_1934_sf.pos").read_bytes().splitlines(keepends=True)
    _write("rtklib", "pos.bin", b"\x00" + b"".join(pos[:60]))
    imu = (d / "imu_1934.csv").read_bytes().splitlines(keepends=True)
    _write("rtklib", "imu.bin", b"\x01" + b"".join(imu[:80]))
    _write("rtklib", "tag.bin", b"\x02" + (d / "imu_1934.csv.tag").read_bytes()[:1500])


def mcap_seeds() -> None:
    from navd import config as cfg
    from navd.importers.writer import write_streams
    from navd.model import topics
    from navd.recording.reader import open_recording

    rec = open_recording(_drive())
    imu = [m.value for _, m in zip(range(60), rec.messages(topics.IMU), strict=False)]
    gnss = [m.value for _, m in zip(range(3), rec.messages(topics.GNSS_FIX), strict=False)]
    with tempfile.TemporaryDirectory() as tmp:
        for comp in ("zstd", "none"):
            out = Path(tmp) / f"seed_{comp}.mcap"
            path, _ = write_streams(out, cfg.Config(), "fuzz seed: 0.6 s of drive_0708", {"format": "fuzz-seed"},
                                    comp, [(topics.IMU, imu), (topics.GNSS_FIX, gnss)])
            _write("mcap", f"drive0708_{comp}.mcap", Path(path).read_bytes())


def make_seeds() -> None:
    for target in ("nmea", "sdk", "legacy", "can", "dbc", "toml", "csv", "rtklib", "mcap"):
        shutil.rmtree(SEEDS_DIR / target, ignore_errors=True)
    nmea_seeds()
    imu_seeds()
    can_seeds()
    dbc_seeds()
    toml_seeds()
    csv_seeds()
    rtklib_seeds()
    mcap_seeds()
    for d in sorted(SEEDS_DIR.iterdir()):
        if d.is_dir():
            files = sorted(d.iterdir())
            print(f"{d.name}: {len(files)} seeds, {sum(f.stat().st_size for f in files)} bytes")
