"""`navd stats`: frame statistics, resolution, MODE bias, warm-up, normality and spectra of an IMU log."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from navd.cli.allan_cmd import add_input_args, load
from navd.model.errors import UsageError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "stats", help="frame statistics, resolution, MODE bias, warm-up, PDF and spectrum per IMU axis"
    )
    add_input_args(p)
    p.add_argument("--channels", nargs="+", metavar="CH", help="channels or groups (gyro accel mag gyro_x ...)")
    p.add_argument("--frame", type=int, default=1000, metavar="N", help="samples per frame (default 1000)")
    p.add_argument("--accel-tolerance", type=float, metavar="MPS2", help="warm-up tolerance of accel frame means [m/s^2]")
    p.add_argument("--gyro-tolerance", type=float, metavar="DEGPS", help="warm-up tolerance of gyro frame means [deg/s]")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--plot", metavar="PNG", help="write the frame-statistics plot")
    p.add_argument("--spectrum-plot", metavar="PNG", help="write the spectrum plot")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from navd.analysis.stats import stats_report

    if args.frame < 2:
        raise UsageError("--frame must be >= 2")
    log = load(args)
    tol: dict[str, float] = {}
    if args.accel_tolerance is not None:
        tol["accel"] = args.accel_tolerance
    if args.gyro_tolerance is not None:
        tol["gyro"] = math.radians(args.gyro_tolerance)
    try:
        rep = stats_report(log, args.channels, args.frame, tol)
    except ValueError as e:
        raise UsageError(f"{args.file}: {e}") from None
    rep["notes"] = log.notes
    title = f"{args.file} ({rep['duration_s'] / 3600:.2f} h at {log.rate_hz:g} Hz)"
    if args.plot:
        from navd.analysis.plots import frame_stats_plot

        frame_stats_plot(rep, args.plot, title)
        print(f"plot written to {args.plot}", file=sys.stderr)
    if args.spectrum_plot:
        from navd.analysis.plots import spectrum_plot

        spectrum_plot(rep, args.spectrum_plot, title)
        print(f"plot written to {args.spectrum_plot}", file=sys.stderr)
    if args.json:
        json.dump(rep, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(text_report(rep))
    return 0


def text_report(rep: dict[str, Any]) -> str:
    from navd.analysis.plots import _SCALE

    lines = [f"{rep['source']}: {rep['duration_s']:.0f} s at {rep['rate_hz']:g} Hz, frames of {rep['frame']} samples"]
    lines += [f"note: {n}" for n in rep.get("notes", [])]
    lines.append(
        f"{'channel':8s} {'unit':6s} {'mean':>10s} {'MODE':>10s} {'std':>9s} {'resol.':>9s} {'warm-up':>9s} "
        f"{'kurt':>6s} {'overlap':>7s} {'bw Hz':>6s}"
    )
    for name, c in rep["channels"].items():
        f, unit = _SCALE[name.split("_")[0]]
        res = f"{c['resolution'] * f:.3g}" if c["resolution"] else "-"
        warm = "never" if c["warmup_s"] is None else f"{c['warmup_s'] / 60:.1f} min"
        lines.append(
            f"{name:8s} {unit:6s} {c['mean'] * f:10.4g} {c['mode'] * f:10.4g} {c['std'] * f:9.3g} {res:>9s} {warm:>9s} "
            f"{c['normality']['excess_kurtosis']:6.2f} {c['normality']['overlap']:7.3f} {c['spectrum']['bandwidth_hz']:6.2g}"
        )
    return "\n".join(lines)
