"""Import a CAN log into MCAP: wheel speeds decoded with a DBC, raw frames kept.

Sources (``navd import can SRC --dbc DBC --config navd.toml --out X.mcap``):

* candump ``.log``, Vector ``.asc``, ``.blf`` (and ``.csv``/``.trc``/``.mf4``): python-can's
  ``can.LogReader`` (ASC with absolute timestamps);
* a comma2k19 ``raw_can`` directory of NumPy arrays ``t``, ``src``, ``address``, ``data``
  (``src`` = bus number -> the frame's channel).

The ``[can]`` section names the message, the signals per wheel, their unit and the counted
wheels; ``[can] log_channel`` picks one bus of a multi-bus log (comma: ``"0"``).  Every frame
goes to ``/raw/can`` in the record encoding of drivers/can_odometry.py (chunks of up to 256
frames); every decoded wheel frame to ``/odometry/wheel``.  ``t`` = the log's own timestamps.
A DBC that fails to load stops the import with the file and line (UsageError, exit 2).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.can_odometry import (
    CanOdometryDecoder,
    DbcError,
    Frame,
    WheelSpec,
    WheelSpeedDecoder,
    encode_frames,
    frame_from_message,
    load_dbc,
)
from navd import config as navd_config
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.samples import t_to_ns
from navd.recording.writer import McapRecorder

COMMA_FILES = ("t", "src", "address", "data")


@dataclass
class CanImportResult:
    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    counters: dict[str, int | float] = field(default_factory=dict)


def _comma_dir(src: Path) -> Path | None:
    for d in (src, src / "raw_can", src / "processed_log" / "CAN" / "raw_can"):
        if all((d / n).is_file() for n in COMMA_FILES):
            return d
    return None


def comma_frames(d: Path) -> Iterator[Frame]:
    import numpy as np

    try:
        t, bus, addr, data = (np.load(d / n, allow_pickle=False) for n in COMMA_FILES)
    except (OSError, ValueError) as e:
        raise UsageError(f"{d}: not a comma raw_can folder of .npy arrays ({e})") from None
    if not len(t) == len(bus) == len(addr) == len(data):
        raise UsageError(f"{d}: arrays t/src/address/data differ in length")
    # numpy's |S8 strips trailing NUL bytes from each item: take the fixed 8-byte rows instead
    # (the arrays keep no DLC; every frame is read as 8 bytes, which the wheel message has).
    if data.dtype.kind != "S":
        raise UsageError(f"{d}/data: expected a bytes array (|S8), got {data.dtype}")
    width = data.dtype.itemsize
    rows = np.ascontiguousarray(data).view(np.uint8).reshape(-1, width)
    for i in range(len(t)):
        a = int(addr[i])
        b = int(bus[i])
        yield Frame(float(t[i]), a, rows[i].tobytes(), 1 if a > 0x7FF else 0, b if 0 <= b <= 255 else 255)


def log_frames(path: Path) -> Iterator[Frame]:
    import can

    try:
        reader = can.LogReader(str(path), relative_timestamp=False) if path.suffix.lower() == ".asc" \
            else can.LogReader(str(path))
    except Exception as e:  # unknown suffix, unreadable
        raise UsageError(f"cannot read CAN log {path}: {e}") from None
    with reader:
        for msg in reader:
            yield frame_from_message(msg)


def import_can(src: str | Path, dbc: str | Path, out: str | Path, config: navd_config.Config | None = None,
               compression: str = "zstd", chunk_frames: int = 256) -> CanImportResult:
    src = Path(src)
    cfg = config or navd_config.Config()
    try:
        wheel = WheelSpeedDecoder(load_dbc(dbc), WheelSpec.from_config(cfg.can), str(dbc))
    except DbcError as e:
        raise UsageError(str(e)) from None
    if src.is_dir():
        d = _comma_dir(src)
        if d is None:
            raise UsageError(f"{src}: a folder must hold the comma arrays {', '.join(COMMA_FILES)}")
        frames: Iterator[Frame] = comma_frames(d)
        fmt = "comma-npy"
    elif src.is_file():
        frames, fmt = log_frames(src), src.suffix.lstrip(".").lower()
    else:
        raise UsageError(f"cannot read {src}: no such file or directory")
    dec = CanOdometryDecoder(wheel, time_base="can")
    counts = {"/raw/can": 0, topics.WHEEL: 0}
    cfg_out = replace(cfg, can=replace(cfg.can, dbc=str(Path(dbc).resolve())))  # replay re-decodes with it
    rec = McapRecorder(out, config=cfg_out, metadata={"import": {"format": f"can-{fmt}", "source": src.name}},
                       compression=compression)
    seq = 0
    batch: list[Frame] = []

    def flush_batch() -> None:
        nonlocal seq
        if not batch:
            return
        rec.write_raw(topics.RAW_CAN, encode_frames(batch), t_to_ns(batch[-1].timestamp), counts[topics.RAW_CAN])
        counts[topics.RAW_CAN] += 1
        for ws in dec.feed_frames(batch, batch[-1].timestamp):
            rec.write(topics.WHEEL, ws, t_to_ns(ws.t), seq)
            seq += 1
            counts[topics.WHEEL] += 1
        batch.clear()

    try:
        for f in frames:
            batch.append(f)
            if len(batch) >= chunk_frames:
                flush_batch()
        flush_batch()
        path = rec.close()
    except BaseException:
        rec.abort()
        raise
    return CanImportResult(path, counts, dec.counters())


def register_format(fmt: Any) -> None:
    """`navd import can SRC --dbc DBC [--config navd.toml] --out X.mcap`."""
    from navd.cli import import_cmd

    p = fmt.add_parser("can", help="CAN log (candump .log, .asc, .blf, comma raw_can arrays) + DBC",
                       description="Import a CAN log: /raw/can frames and /odometry/wheel decoded with the DBC "
                       "and the [can] section of --config. See docs/can.md.")
    p.add_argument("src", metavar="SRC", help="candump .log, Vector .asc, .blf, or a comma raw_can folder")
    p.add_argument("--dbc", required=True, metavar="DBC", help="DBC that decodes the wheel-speed message")
    import_cmd._common(p)
    p.set_defaults(func=_run)


def _run(args: Any) -> int:
    import json
    import sys

    from navd.cli import import_cmd

    cfg = navd_config.load(args.config) if args.config else None
    res = import_can(args.src, args.dbc, import_cmd._check_out(args.out), cfg, args.compression)
    if args.json:
        print(json.dumps({"out": str(res.path), "counts": res.counts, "counters": res.counters}, sort_keys=True))
    else:
        c = res.counters
        print(f"{res.path}: " + ", ".join(f"{k} {v}" for k, v in res.counts.items())
              + f"; frames {c['frames']}, wheel frames {c['wheel_frames']}, decode errors {c['decode_errors']}, "
              f"error frames {c['error_frames']}, other channel {c['other_channel']}", file=sys.stderr)
    return 0
