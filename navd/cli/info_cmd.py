"""`navd info FILE.mcap [--json]`: topics, counts, rates, time span, gaps, metadata."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from navd.model.errors import UsageError
from navd.recording.reader import Recording, RecordingError, open_recording


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "info", help="summarise a recording: topics, counts, rates, time span, gaps, metadata"
    )
    p.add_argument("file", metavar="FILE.mcap", help="recording (finished, .part or cut short)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--config", action="store_true", help="also print the stored configuration in full")
    p.set_defaults(func=run)


def _open(path: str) -> Recording:
    try:
        return open_recording(path)
    except (RecordingError, OSError) as e:
        if isinstance(e, OSError):
            raise UsageError(f"cannot read {path}: {e.strerror or e}") from None
        raise UsageError(str(e)) from None


def _metadata_view(rec: Recording, full_config: bool) -> dict[str, Any]:
    """Metadata with JSON-text values parsed (config shown in full only on request)."""
    out: dict[str, Any] = {}
    for name, md in rec.metadata.items():
        view: dict[str, Any] = {}
        for k, v in md.items():
            if k == "config" and name == "navd":
                view[k] = json.loads(v) if full_config else "(stored; --config shows it)"
                continue
            if v[:1] in "{[":
                try:
                    view[k] = json.loads(v)
                    continue
                except json.JSONDecodeError:
                    pass
            view[k] = v
        out[name] = view
    return out


def gnss_accuracy(rec: Recording) -> dict[str, int] | None:
    """Fixes on /gnss/fix without an accuracy (no std, no HDOP: the engine uses the default std of
    their quality) and with 0 satellites reported; None without /gnss/fix."""
    from navd.estimation.measurements import has_accuracy
    from navd.model import topics as tp
    from navd.model.samples import GnssFix

    if tp.GNSS_FIX not in rec.summary:
        return None
    out = {"fixes": 0, "no_accuracy": 0, "zero_sats": 0}
    for m in rec.messages([tp.GNSS_FIX]):
        f = m.value
        if not isinstance(f, GnssFix) or not f.has_fix:
            continue
        out["fixes"] += 1
        out["no_accuracy"] += 0 if has_accuracy(f) else 1
        out["zero_sats"] += 1 if f.num_sats == 0 else 0
    return out


def info_dict(rec: Recording, full_config: bool = True) -> dict[str, Any]:
    topics = {t: s.to_dict() for t, s in sorted(rec.summary.items())}
    for d in topics.values():  # JSON has no NaN: the "more gaps than listed" marker becomes null
        d["gaps"] = [[None if isinstance(x, float) and math.isnan(x) else x for x in g] for g in d["gaps"]]
    starts = [s.start_s for s in rec.summary.values() if s.start_s is not None]
    ends = [s.end_s for s in rec.summary.values() if s.end_s is not None]
    return {
        "file": str(rec.path),
        "topics": topics,
        "start_s": min(starts) if starts else None,
        "end_s": max(ends) if ends else None,
        "duration_s": (max(ends) - min(starts)) if starts else None,
        "messages": sum(s.count for s in rec.summary.values()),
        "metadata": _metadata_view(rec, full_config),
        "recovered": rec.recovered,
        "recovery": rec.recovery.to_dict() if rec.recovery else None,
        "gnss_accuracy": gnss_accuracy(rec),
    }


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def run(args: argparse.Namespace) -> int:
    rec = _open(args.file)
    info = info_dict(rec, full_config=True)
    if args.json:
        print(json.dumps(info, sort_keys=True, allow_nan=False))
        return 0
    w = sys.stdout.write
    w(f"file      {rec.path}\n")
    if rec.recovered and rec.recovery:
        r = rec.recovery
        w(f"recovered YES: not closed cleanly; {r.messages} messages in {r.chunks} complete chunks, "
          f"{r.bytes_used} of {r.file_bytes} bytes ({r.bytes_lost} lost)\n")
    if info["start_s"] is not None:
        w(f"span      {info['start_s']:.3f} .. {info['end_s']:.3f} s  ({info['duration_s']:.1f} s)\n")
    w(f"messages  {info['messages']}\n\n")
    w(f"{'topic':<22} {'schema':<22} {'count':>8} {'rate Hz':>9} {'start s':>14} {'end s':>14} {'gaps':>5} {'max dt s':>9}\n")
    for topic, d in info["topics"].items():
        w(f"{topic:<22} {(d['schema'] or '(raw)'):<22} {d['count']:>8} {_fmt(d['rate_hz'], '.2f'):>9} "
          f"{_fmt(d['start_s'], '.3f'):>14} {_fmt(d['end_s'], '.3f'):>14} {d['gap_count']:>5} "
          f"{_fmt(d['max_gap_s'], '.3f'):>9}{'' if d['monotonic'] else '  NOT MONOTONIC'}\n")
    acc = info["gnss_accuracy"]
    if acc and (acc["no_accuracy"] or acc["zero_sats"]):
        w(f"\ngnss      {acc['no_accuracy']} of {acc['fixes']} fixes without accuracy (no std, no HDOP: "
          f"default std by quality, [fusion] no_accuracy_pos_std_m); {acc['zero_sats']} report 0 satellites\n")
    gaps = [(t, g) for t, d in info["topics"].items() for g in d["gaps"] if g[0] is not None]
    if gaps:
        w("\ngaps (> 3x the median interval):\n")
        for t, (start, length) in gaps[:20]:
            w(f"  {t:<22} at {start:.3f} s for {length:.3f} s\n")
    w("\nmetadata\n")
    for name, md in _metadata_view(rec, args.config).items():
        w(f"  [{name}]\n")
        for k, v in md.items():
            text = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            if len(text) > 300 and not args.config:
                text = text[:297] + "..."
            w(f"    {k}: {text}\n")
    return 0
