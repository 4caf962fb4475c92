"""Import an NMEA 0183 log (any receiver capture, e.g. the gpsd regression logs) into MCAP.

Every line goes to ``/raw/nmea`` (so ``navd replay`` re-decodes the exact bytes) and every
epoch the decoder (drivers/nmea.py) assembles goes to ``/gnss/fix`` (+ ``/gnss/location``).
A log has no arrival times, so the time base is the receiver's: ``t`` = UTC seconds since 1970
when the date is known, else the UTC time of day (seconds) of the fix; a line's log time is
the time of the newest epoch seen before it.  Bad sentences are counted, never fatal; the
counters are returned (``navd import nmea --json`` prints them).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.nmea import NmeaDecoder, options_from_config
from navd import config as navd_config
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.location import location_from_fix, write_location
from navd.model.samples import GnssFix, t_to_ns
from navd.recording.writer import McapRecorder


@dataclass
class NmeaImportResult:
    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    counters: dict[str, int | float] = field(default_factory=dict)


def _fix_time(f: GnssFix, last: float) -> float:
    if f.t_utc is not None:
        return f.t_utc
    if f.tod_utc_s is not None:
        return f.tod_utc_s
    return last


def import_nmea(src: str | Path, out: str | Path, config: navd_config.Config | None = None,
                compression: str = "zstd") -> NmeaImportResult:
    src = Path(src)
    try:
        data = src.read_bytes()
    except OSError as e:
        raise UsageError(f"cannot read {src}: {e.strerror or e}") from None
    cfg = config or navd_config.Config()
    dec = NmeaDecoder(options_from_config(cfg.gnss))
    counts = {"/raw/nmea": 0, topics.GNSS_FIX: 0, topics.GNSS_LOCATION: 0}
    rec = McapRecorder(out, config=cfg, metadata={"import": {"format": "nmea", "source": src.name}},
                       compression=compression)
    t_last = 0.0
    seq = 0

    def put(fixes: list[GnssFix]) -> None:
        nonlocal t_last, seq
        for f in fixes:
            t = _fix_time(f, t_last)
            t_last = t
            fx = replace(f, t=t, t_host=None, latency_s=None)
            rec.write(topics.GNSS_FIX, fx, t_to_ns(t), seq)
            counts[topics.GNSS_FIX] += 1
            if write_location(rec, topics.GNSS_LOCATION, location_from_fix(fx), t_to_ns(t), seq):
                counts[topics.GNSS_LOCATION] += 1
            seq += 1

    try:
        for i, line in enumerate(data.splitlines(keepends=True)):
            rec.write_raw(topics.RAW_NMEA, line, t_to_ns(t_last), i)
            counts[topics.RAW_NMEA] += 1
            put(dec.feed(line, t_last))
        put(dec.flush(t_last))
        path = rec.close()
    except BaseException:
        rec.abort()
        raise
    return NmeaImportResult(path, counts, dec.counters())


def register_format(fmt: Any) -> None:
    """`navd import nmea LOG --out X.mcap` (hooked into navd/cli/import_cmd.py)."""
    from navd.cli import import_cmd

    p = fmt.add_parser("nmea", help="NMEA 0183 log (receiver capture)",
                       description="Import an NMEA 0183 log: /raw/nmea lines and decoded /gnss/fix epochs "
                       "(time base: receiver UTC). See docs/gnss.md.")
    p.add_argument("log", metavar="LOG", help="NMEA text log (CR, LF or CRLF line ends)")
    import_cmd._common(p)
    p.set_defaults(func=_run)


def _run(args: Any) -> int:
    import json
    import sys

    from navd.cli import import_cmd

    cfg = navd_config.load(args.config) if args.config else None
    res = import_nmea(args.log, import_cmd._check_out(args.out), cfg, args.compression)
    if args.json:
        print(json.dumps({"out": str(res.path), "counts": res.counts, "counters": res.counters}, sort_keys=True))
    else:
        c = res.counters
        print(f"{res.path}: " + ", ".join(f"{k} {v}" for k, v in res.counts.items())
              + f"; sentences {c['sentences']}, bad checksums {c['bad_checksums']}, no checksum {c['no_checksum']}, "
              f"unparsable {c['unparsable']}, unknown types {c['unknown_types']}, no-fix epochs {c['nofix_epochs']}",
              file=sys.stderr)
    return 0
