"""`navd events`: vehicle events (gear shifts, engine on/off, doors, passengers) in a recording."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from navd.model import topics
from navd.model.errors import UsageError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "events", help="detected vehicle events: gear shifts, engine on/off, doors, passenger movement"
    )
    p.add_argument("file", metavar="IN.mcap", help="navd recording with /imu (and /gnss/fix)")
    p.add_argument("--config", metavar="PATH", help="configuration to use (default: the one stored in the recording)")
    p.add_argument("--min-confidence", type=float, default=0.0, metavar="C", help="only events at or above this confidence")
    p.add_argument("--json", action="store_true", help="print the events as one JSON document")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from navd import config as cfgmod
    from navd.analysis.events import EventDetector
    from navd.model.samples import to_dict
    from navd.recording.reader import RecordingError, open_recording

    try:
        rec = open_recording(args.file)
        cfg = cfgmod.load(args.config) if args.config else rec.config()
        det = EventDetector(cfg)
        events = []
        t_first: float | None = None
        n_imu = 0
        for m in rec.messages(topics=[topics.IMU, topics.GNSS_FIX]):
            if m.topic == topics.IMU:
                n_imu += 1
                if t_first is None:
                    t_first = float(m.value.t)
            events += det.push(m.value)
        events += det.finish()
    except RecordingError as err:
        raise UsageError(str(err)) from None
    if n_imu == 0:
        raise UsageError(f"{args.file}: no /imu messages")
    events = [e for e in events if (e.confidence or 0.0) >= args.min_confidence]
    t0 = t_first or 0.0
    if args.json:
        doc = {
            "source": str(args.file),
            "t_first_imu": t0,
            "events": [to_dict(e) for e in events],
            "engine": [{"state": k, "t_start": a, "t_end": b} for k, a, b in det.engine_intervals],
            "counters": det.counters,
        }
        json.dump(doc, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    print(f"{args.file}: {len(events)} events ({n_imu} IMU samples; times from the first IMU sample)")
    for e in events:
        extra = ""
        d = e.data or {}
        if e.kind == "vehicle.gear_shift":
            sp = d.get("speed_mps")
            extra = f"dip {d['dip_mps2']:.2f} m/s^2 for {d['width_s']:.2f} s" + (f" at {sp:.1f} m/s" if sp is not None else "")
        elif e.kind in ("vehicle.door", "vehicle.passenger"):
            extra = f"{d['duration_s']:.2f} s, tilt change {d['tilt_change_deg']:.2f} deg"
        elif e.kind.startswith("vehicle.engine"):
            extra = f"vibration {d['vibration_rms_before_mps2']:.3f} -> {d['vibration_rms_after_mps2']:.3f} m/s^2"
        print(f"  {e.t - t0:8.2f} s  {e.kind:20s} conf {e.confidence or 0:.2f}  {extra}")
    for k, a, b in det.engine_intervals:
        end = f"{b - t0:.1f}" if b is not None else "end"
        print(f"  engine {k} from {a - t0:.1f} s to {end} s")
    return 0
