"""`navd allan`: overlapping Allan deviation and noise terms per IMU axis."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from navd.model.errors import UsageError


def add_input_args(p: argparse.ArgumentParser) -> None:
    """The input options shared by the analysis commands."""
    p.add_argument("file", metavar="FILE", help="navd MCAP (/imu), CSV (neutral imu.csv or --columns) or R .rda")
    p.add_argument("--rate", type=float, metavar="HZ", help="sample rate (default: from the file's time column)")
    p.add_argument("--columns", metavar="MAP", help="CSV column mapping channel=column[:unit],... (see docs/analysis.md)")
    p.add_argument("--start", type=float, metavar="S", help="use data from S seconds after the first sample")
    p.add_argument("--end", type=float, metavar="S", help="use data up to S seconds after the first sample")


def load(args: argparse.Namespace) -> Any:
    from navd.analysis.inputs import load_imu

    if args.rate is not None and args.rate <= 0:
        raise UsageError("--rate must be > 0")
    log = load_imu(args.file, rate_hz=args.rate, columns=args.columns)
    return log.window(args.start, args.end)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "allan", help="Allan deviation and noise terms (N, B, K, ...) per IMU axis"
    )
    add_input_args(p)
    p.add_argument("--channels", nargs="+", metavar="CH", help="channels or groups (gyro accel mag gyro_x ...); default all")
    p.add_argument("--taus", choices=("octave", "dense", "all"), default="octave", help="tau spacing (default octave)")
    p.add_argument("--terms", default="Q,N,B,K", help="terms to fit, from Q,N,B,K,R (default Q,N,B,K)")
    p.add_argument("--gauss-markov", choices=("auto", "yes", "no"), default="auto", help="fit a Gauss-Markov term")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--plot", metavar="PNG", help="write a log-log plot with bands and fitted terms")
    p.add_argument("--to-config", metavar="TOML", help="write the [noise] section: '-' prints it, a path merges it into that file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from navd.analysis.noise_fit import TERMS
    from navd.analysis.noise_report import analyse, noise_config, to_json

    terms = tuple(t.strip().upper() for t in args.terms.split(",") if t.strip())
    bad = [t for t in terms if t not in TERMS]
    if bad:
        raise UsageError(f"--terms: unknown {', '.join(bad)} (known: {', '.join(TERMS)})")
    if args.json and args.to_config == "-":
        raise UsageError("--json and --to-config - both want stdout: give --to-config a file")
    log = load(args)
    try:
        analysed = analyse(log, args.channels, taus=args.taus, terms=terms, gauss_markov=args.gauss_markov)
    except ValueError as e:
        raise UsageError(f"{args.file}: {e}") from None
    duration = float(log.t_s[-1] - log.t_s[0]) if log.n > 1 else 0.0
    done = []
    if args.plot:
        from navd.analysis.plots import allan_plot

        allan_plot(analysed, args.plot, title=f"{args.file} ({duration / 3600:.2f} h at {log.rate_hz:g} Hz)")
        done.append(f"plot written to {args.plot}")
    if args.to_config:
        from navd.analysis.config_write import write_section

        values = noise_config(analysed)
        if not values:
            raise UsageError("no accel or gyro channel: nothing to write to [noise]")
        done.append(write_section(args.to_config, "noise", values, comment=f"from navd allan {args.file}"))
    if args.json:
        doc = to_json(log.rate_hz, analysed, source=str(args.file), duration_s=duration)
        doc["notes"] = log.notes
        json.dump(doc, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    elif args.to_config != "-":
        print(text_report(log, analysed, duration))
    for d in done:
        print(d, file=sys.stderr)
    return 0


def text_report(log: Any, analysed: dict[str, Any], duration_s: float) -> str:
    lines = [f"{log.source}: {log.n} samples, {duration_s / 3600:.2f} h at {log.rate_hz:g} Hz"]
    lines += [f"note: {n}" for n in log.notes]
    for name, ca in analysed.items():
        if ca.fit is None:
            lines.append(f"{name:8s} fit failed: {ca.fit_error}")
            continue
        parts = []
        for k, t in ca.fit.terms.items():
            mark = "" if t.observed else " (not seen)"
            extra = f" tau {ca.fit.gm_tau_s:.3g} s" if k == "GM" else ""
            parts.append(f"{k} = {t.value:.4g} +- {t.std:.2g} {t.unit}{extra}{mark}")
        ro = ca.fit.readoff
        lines.append(f"{name:8s} " + "; ".join(parts))
        lines.append(
            f"{'':8s} read-off: adev(1 s) = {ro.get('adev_1s', float('nan')):.4g} {ca.unit}, "
            f"min {ro['adev_min']:.4g} {ca.unit} at {ro['tau_min_s']:.4g} s"
        )
    return "\n".join(lines)
