"""With GNSS: the raw fixes against the fused solution, and the jumps of the published state at bad fixes.

For a recording with a reference (the reference only scores): the horizontal error of the raw GNSS fixes
(RMSE, median, max over ``navd evaluate``'s window), the same for each filter's main run (all GNSS, the
published states of ``navd evaluate``'s main run), and the largest change of the published state's
error between two consecutive outputs (0.02 s apart): overall, and within ``--after-s`` of a bad fix
(a fix whose own error against the reference exceeds ``--bad-fix-m``).  A filter that follows a bad fix
shows it as a jump of its error; one that weighs it down shows a few centimetres.

    PYTHONPATH=$PWD python bench/with_gnss.py kingston.mcap --blind --filters ins,lkf,ekf,baseline
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from navd.analysis.metrics import interpolate
from navd.model.samples import GnssFix
from navd.study import blind, evaluate
from navd.study.study_inputs import Inputs


def raw_fix_errors(inp: Inputs) -> tuple[np.ndarray, np.ndarray]:
    """(t, horizontal error) of every fix inside the evaluation window with a reference around it."""
    fixes = [s for s in inp.samples if isinstance(s, GnssFix) and inp.t_start_s <= s.t <= inp.t_end_s]
    t = np.array([f.t for f in fixes], dtype=float)
    en = inp.origin.to_enu(np.array([f.lat_deg for f in fixes]), np.array([f.lon_deg for f in fixes]),
                           np.array([f.alt_m or 0.0 for f in fixes]))[:, :2]
    ref, valid = interpolate(inp.reference, t)
    e = np.hypot(*(en - ref.en_m).T)
    return t[valid], e[valid]


def jumps(t: np.ndarray, err_en: np.ndarray) -> np.ndarray:
    """|change of the error vector| between consecutive published states (at t[1:])."""
    return np.hypot(*np.diff(err_en, axis=0).T)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("--blind", action="store_true")
    ap.add_argument("--filters", default="ins,lkf,ekf,baseline")
    ap.add_argument("--bad-fix-m", type=float, default=10.0, help="a fix this far from the reference is bad")
    ap.add_argument("--after-s", type=float, default=10.0, help="jumps counted this long after a bad fix")
    a = ap.parse_args(argv)
    inp = evaluate.load_inputs(a.recording)
    if a.blind:
        inp, _ = blind.blind_inputs(inp)
    tf, ef = raw_fix_errors(inp)
    bad = tf[ef > a.bad_fix_m]
    print(f"window {inp.rel(inp.t_start_s):.0f}-{inp.rel(inp.t_end_s):.0f} s; {len(ef)} fixes, {len(bad)} bad (> {a.bad_fix_m:g} m)")
    print("| solution | horizontal RMSE, m | median, m | max, m | largest step, m | largest step near a bad fix, m |")
    print("|---|---|---|---|---|---|")
    print(f"| raw GNSS fixes | {np.sqrt(np.mean(ef**2)):.2f} | {np.median(ef):.2f} | {ef.max():.1f} | - | - |")
    for name in [f.strip() for f in a.filters.split(",") if f.strip()]:
        r = evaluate.run_filter(name, inp, [])
        if r.main is None or not len(r.main.t_s):
            print(f"| {name} | failed: {r.error} | | | | |")
            continue
        m = r.main.window(inp.t_start_s, inp.t_end_s)
        ref, valid = interpolate(inp.reference, m.t_s)
        t = m.t_s[valid]
        d = m.en_m[valid] - ref.en_m[valid]
        e = np.hypot(*d.T)
        j = jumps(t, d)
        near = np.zeros(len(j), dtype=bool)
        for tb in bad:
            near |= (t[1:] >= tb) & (t[1:] <= tb + a.after_s)
        jn = f"{j[near].max():.2f} (at {inp.rel(float(t[1:][near][np.argmax(j[near])])):.1f} s)" if near.any() else "-"
        print(f"| {name} | {np.sqrt(np.mean(e**2)):.2f} | {np.median(e):.2f} | {e.max():.1f} | "
              f"{j.max():.2f} (at {inp.rel(float(t[1 + int(np.argmax(j))])):.1f} s) | {jn} |")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
