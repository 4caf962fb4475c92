"""Output equivalence of two code paths: the published states of a filter over the bundled drive.

A speed change that is not bit-identical must show that the outputs move by at most 1e-9
relative (issue 13).  This runs filters through the Engine the way ``navd evaluate`` does
(main run, ``run_filter``) and keeps every NavState (position, velocity, attitude, the stds,
biases and the numeric extras) and, after each engine step, the diagonal of the filter's
covariance (``filter.kf.P`` or ``filter.P`` where the filter has one).

    python bench/equivalence.py --ref REV [--filters ins,ins-ukf,...] [--tol 1e-9]
        runs the drive with the code of git revision REV (``git archive`` into a temporary
        directory, a child process) and with this checkout, and prints per filter and field the
        largest relative difference |a - b| / max(|a|, |b|) (0 where both are 0) and, for the
        position, the largest distance in metres; exit status 1 above ``--tol``.
    python bench/equivalence.py --dump OUT.npz --filters ins   (the child's job)
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tarfile
import tempfile
from typing import Any

import numpy as np

STATE_FIELDS = ("t", "lat_deg", "lon_deg", "alt_m", "ve", "vn", "vu", "speed_mps", "heading_deg", "roll_deg",
                "pitch_deg", "distance_m", "std_pos_m", "std_vel_mps", "std_heading_deg",
                "ba0", "ba1", "ba2", "bg0", "bg1", "bg2")


class _Recorder:
    """An Engine that keeps what it publishes and the filter's covariance diagonal after each advance."""

    def __init__(self, engine: Any) -> None:
        self.engine = engine
        self.rows: list[list[float]] = []
        self.extra_keys: list[str] | None = None
        self.extras: list[list[float]] = []
        self.pdiag: list[np.ndarray] = []

    def push(self, sample: Any) -> None:
        self.engine.push(sample)

    def _keep(self, out: list[Any]) -> list[Any]:
        from navd.model.samples import NavState

        for s in out:
            if not isinstance(s, NavState) or s.lat_deg is None or s.heading_deg is None:
                continue
            b = s.biases
            ba = b.accel_mps2 if b is not None else (math.nan,) * 3
            bg = b.gyro_radps if b is not None else (math.nan,) * 3
            self.rows.append([s.t, s.lat_deg, s.lon_deg, s.alt_m if s.alt_m is not None else math.nan,
                              *s.vel_enu_mps, s.speed_mps, s.heading_deg,
                              math.nan if s.roll_deg is None else s.roll_deg,
                              math.nan if s.pitch_deg is None else s.pitch_deg, s.distance_m,
                              s.std.position_m, s.std.velocity_mps, s.std.heading_deg, *ba, *bg])
            ex = {k: float(v) for k, v in (s.extra or {}).items() if isinstance(v, (int, float))}
            if self.extra_keys is None:
                self.extra_keys = sorted(ex)
            self.extras.append([ex.get(k, math.nan) for k in self.extra_keys])
        f = self.engine.supervisor.filter
        P = getattr(getattr(f, "kf", None), "P", None)
        if P is None:
            P = getattr(f, "P", None)
        if isinstance(P, np.ndarray) and P.ndim == 2:
            self.pdiag.append(np.array(P.diagonal()))
        return out

    def advance_to(self, t_s: float) -> list[Any]:
        return self._keep(self.engine.advance_to(t_s))

    def finish(self) -> list[Any]:
        return self._keep(self.engine.finish())


def dump(filters: list[str], out_path: str) -> None:
    from navd.data import bundled_drive_path
    from navd.estimation.engine.engine import Engine
    from navd.study.study_inputs import load_inputs
    from navd.study.study_runs import run_filter

    inputs = load_inputs(bundled_drive_path())
    arrays: dict[str, np.ndarray] = {}
    for name in filters:
        recs: list[_Recorder] = []

        def factory(cfg: Any, n: str, recs: list[_Recorder] = recs) -> _Recorder:
            r = _Recorder(Engine(cfg, n))
            recs.append(r)
            return r

        res = run_filter(name, inputs, [], engine_factory=factory)
        if res.error:
            raise SystemExit(f"{name}: {res.error}")
        r = recs[0]
        arrays[f"{name}/state"] = np.array(r.rows, dtype=float)
        arrays[f"{name}/extra"] = np.array(r.extras, dtype=float)
        arrays[f"{name}/extra_keys"] = np.array(r.extra_keys or [], dtype=str)
        n = max((len(p) for p in r.pdiag), default=0)  # (the filter may restart with another size)
        arrays[f"{name}/pdiag"] = np.array([np.pad(p, (0, n - len(p)), constant_values=np.nan) for p in r.pdiag])
    np.savez(out_path, **arrays)  # type: ignore[arg-type]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b| / max(|a|, |b|); NaN in the same places counts as equal."""
    if a.shape != b.shape:
        return math.inf
    both_nan = np.isnan(a) & np.isnan(b)
    if np.any(np.isnan(a) != np.isnan(b)):
        return math.inf
    d = np.abs(np.where(both_nan, 0.0, a - b))
    s = np.maximum(np.abs(np.where(both_nan, 0.0, a)), np.abs(np.where(both_nan, 0.0, b)))
    r = np.where(d == 0.0, 0.0, d / np.where(s == 0.0, 1.0, s))
    return float(r.max()) if r.size else 0.0


def compare(ref_path: str, new_path: str, filters: list[str]) -> dict[str, dict[str, float]]:
    ref, new = np.load(ref_path), np.load(new_path)
    out: dict[str, dict[str, float]] = {}
    for name in filters:
        res: dict[str, float] = {}
        a, b = ref[f"{name}/state"], new[f"{name}/state"]
        res["states"] = float(len(a))
        if a.shape != b.shape:
            res["shape"] = math.inf
            out[name] = res
            continue
        for j, fld in enumerate(STATE_FIELDS):
            res[fld] = _rel(a[:, j], b[:, j])
        lat = np.radians(a[:, 1])
        dn = np.radians(b[:, 1] - a[:, 1]) * 6.37e6
        de = np.radians(b[:, 2] - a[:, 2]) * 6.37e6 * np.cos(lat)
        res["pos_diff_m"] = float(np.max(np.hypot(dn, de))) if len(a) else 0.0
        res["alt_diff_m"] = float(np.max(np.abs(b[:, 3] - a[:, 3]))) if len(a) else 0.0
        if list(ref[f"{name}/extra_keys"]) != list(new[f"{name}/extra_keys"]):
            res["extra_keys"] = math.inf
        else:
            ea, eb = ref[f"{name}/extra"], new[f"{name}/extra"]
            res["extra"] = _rel(ea, eb)
        res["P_diag"] = _rel(ref[f"{name}/pdiag"], new[f"{name}/pdiag"])
        out[name] = res
    return out


def _run_dump(src: str, filters: list[str], out: str) -> None:
    env = dict(os.environ, PYTHONPATH=src)
    subprocess.run([sys.executable, os.path.abspath(__file__), "--dump", out, "--filters", ",".join(filters)],
                   check=True, env=env, cwd=src)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--filters", default="ins", help="comma-separated filter names")
    ap.add_argument("--dump", help="write this checkout's outputs to this .npz and exit")
    ap.add_argument("--ref", help="git revision to compare against (default: HEAD)")
    ap.add_argument("--ref-npz", help="a dump of the reference made earlier (instead of --ref)")
    ap.add_argument("--tol", type=float, default=1e-9, help="largest relative difference accepted")
    a = ap.parse_args(argv)
    filters = [f for f in a.filters.split(",") if f]
    if a.dump:
        dump(filters, a.dump)
        return 0
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory() as d:
        ref_npz = a.ref_npz
        if ref_npz is None:
            src = os.path.join(d, "ref")
            os.makedirs(src)
            tar = os.path.join(d, "ref.tar")
            subprocess.run(["git", "-C", here, "archive", "-o", tar, a.ref or "HEAD"], check=True)
            with tarfile.open(tar) as t:
                t.extractall(src, filter="data")
            ref_npz = os.path.join(d, "ref.npz")
            _run_dump(src, filters, ref_npz)
        new_npz = os.path.join(d, "new.npz")
        _run_dump(here, filters, new_npz)
        res = compare(ref_npz, new_npz, filters)
    worst = 0.0
    for name, r in res.items():
        n = int(r.pop("states"))
        pos, alt = r.pop("pos_diff_m", 0.0), r.pop("alt_diff_m", 0.0)
        m = max(r.values()) if r else 0.0
        worst = max(worst, m)
        top = ", ".join(f"{k} {v:.1e}" for k, v in sorted(r.items(), key=lambda kv: -kv[1])[:4])
        print(f"{name}: {n} states, max relative difference {m:.2e} ({top}); position {pos:.2e} m, "
              f"height {alt:.2e} m")
    print(f"worst {worst:.2e}: {'within' if worst <= a.tol else 'ABOVE'} {a.tol:g}")
    return 0 if worst <= a.tol else 1


if __name__ == "__main__":
    sys.exit(main())
