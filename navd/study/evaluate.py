"""The GPS-outage study: run filters on a recording with GNSS masked, score them against /reference.

How a filter is driven (the same Engine the daemon runs):

1. The recording's /imu, /gnss/fix and /odometry/wheel samples are sorted by
   sample time and pushed into ``Engine(config, filter)``; after every
   ``step_s`` of sensor time (0.02 s) the engine is advanced to that time.
2. The *main run* sees all GNSS.  Just before each outage starts (at the last
   step boundary before the outage start) the main engine is deep-copied and
   the copy continues alone with the fixes inside [start, end] removed, until
   the outage ends.  Every outage is therefore scored alone, after exactly the
   GNSS history a fresh run with only that outage would have had: because the
   engine is deterministic, the copy's outputs are bit-identical to such a
   fresh run (the test suite checks this), at a fraction of the cost.  The
   main run over the same window gives the "with GNSS" figures.
3. NavStates are converted to local ENU about the first reference sample and
   scored with :mod:`navd.analysis.metrics`.

Filters run in separate processes (``jobs``); every filter's result depends
only on its inputs, so the numbers do not depend on ``jobs``.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import multiprocessing as mp
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navd.analysis.metrics import EnuOrigin, Track, WindowMetrics, reference_stats, score_window, summarize
from navd.config import Config
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ImuSample, NavState, ReferencePose, WheelSpeed
from navd.study import outages as outage_plan
from navd.study.outages import Outage

log = logging.getLogger(__name__)

STEP_S = 0.02
MAIN_TAIL_S = 5.0  # the main run stops this long after the last outage
NOT_NAVIGATING = ("warming", "aligning")

EngineFactory = Callable[[Config, str], Any]
ProgressFn = Callable[[str, float, float], None]  # (filter, done seconds of data, total)


# --------------------------------------------------------------------------- inputs


@dataclass
class Inputs:
    """Everything a study needs from one recording."""

    path: str
    config: Config
    config_source: str
    samples: list[Any]  # ImuSample | GnssFix | WheelSpeed, sorted by t
    times: np.ndarray
    is_gnss: np.ndarray
    reference: Track
    origin: EnuOrigin
    t_start_s: float  # first sensor sample
    t_end_s: float  # last time with sensors and reference
    counts: dict[str, int]

    def rel(self, t_s: float) -> float:
        """Seconds since the start of the recording."""
        return t_s - self.t_start_s


def reference_track(refs: Sequence[ReferencePose], origin: EnuOrigin) -> Track:
    """/reference as an ENU track; velocity differenced from positions where the reference has none."""
    refs = sorted(refs, key=lambda r: r.t)
    t = np.array([r.t for r in refs], dtype=float)
    enu = origin.to_enu([r.lat_deg for r in refs], [r.lon_deg for r in refs], [r.alt_m for r in refs])
    en = enu[:, :2]
    vel = np.full((len(refs), 2), np.nan)
    for i, r in enumerate(refs):
        if r.vel_enu_mps is not None:
            vel[i] = r.vel_enu_mps[:2]
    missing = ~np.isfinite(vel).all(axis=1)
    if missing.any() and len(refs) >= 2:
        diff = np.stack([np.gradient(en[:, i], t) for i in range(2)], -1)
        vel[missing] = diff[missing]
    hdg = np.array([np.nan if r.heading_deg is None else r.heading_deg for r in refs], dtype=float)
    return Track(t, en, np.nan_to_num(vel), heading_deg=hdg if np.isfinite(hdg).any() else None)


def load_inputs(path: str | os.PathLike[str], config: Config | None = None, seed: int | None = None) -> Inputs:
    """Read a recording; ``config`` None: the one stored in it (defaults if it has none)."""
    from navd.recording.reader import open_recording

    p = Path(path)
    if not p.exists():
        raise UsageError(f"cannot read {p}: no such file")
    try:
        rec = open_recording(p)
    except Exception as e:  # RecordingError, OSError: unreadable input
        raise UsageError(f"cannot read {p}: {e}") from None
    source = "given"
    if config is None:
        source = "recording" if rec.config_dict() is not None else "defaults"
        config = rec.config()
    if seed is not None:
        config = dataclasses.replace(config, engine=dataclasses.replace(config.engine, seed=seed))
    samples: list[Any] = []
    refs: list[ReferencePose] = []
    counts = {"/imu": 0, topics.GNSS_FIX: 0, topics.WHEEL: 0, topics.REFERENCE: 0}
    for m in rec.messages([topics.IMU, topics.GNSS_FIX, topics.WHEEL, topics.REFERENCE]):
        v = m.value
        if isinstance(v, ReferencePose):
            refs.append(v)
        elif isinstance(v, (ImuSample, GnssFix, WheelSpeed)):
            samples.append(v)
        else:
            continue
        counts[m.topic] += 1
    if counts[topics.IMU] == 0:
        raise UsageError(f"{p}: no /imu samples to drive a filter with")
    if len(refs) < 2:
        raise UsageError(f"{p}: no /reference to score against (need a recording with reference truth)")
    samples.sort(key=lambda s: s.t)  # stable: recording order on equal times
    times = np.array([s.t for s in samples], dtype=float)
    is_gnss = np.array([isinstance(s, GnssFix) for s in samples], dtype=bool)
    refs.sort(key=lambda r: r.t)
    origin = EnuOrigin(refs[0].lat_deg, refs[0].lon_deg, refs[0].alt_m)
    ref = reference_track(refs, origin)
    imu_t = times[~is_gnss]
    t_end = float(min(imu_t[-1], ref.t_s[-1]))
    return Inputs(str(p), config, source, samples, times, is_gnss, ref, origin, float(times[0]), t_end, counts)


# --------------------------------------------------------------------------- running one filter


@dataclass
class SolutionArrays:
    """NavStates of a run as arrays (navigating states only), ENU about the study origin."""

    t: list[float] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    lon: list[float] = field(default_factory=list)
    alt: list[float] = field(default_factory=list)
    vel: list[tuple[float, float]] = field(default_factory=list)
    pos_std: list[float] = field(default_factory=list)
    vel_std: list[float] = field(default_factory=list)
    heading: list[float] = field(default_factory=list)
    modes: dict[str, int] = field(default_factory=dict)

    def add(self, out: Sequence[Any]) -> None:
        for s in out:
            if not isinstance(s, NavState):
                continue
            self.modes[s.mode] = self.modes.get(s.mode, 0) + 1
            if s.mode in NOT_NAVIGATING or s.lat_deg is None or s.lon_deg is None:
                continue
            self.t.append(s.t)
            self.lat.append(s.lat_deg)
            self.lon.append(s.lon_deg)
            self.alt.append(s.alt_m if s.alt_m is not None else 0.0)
            self.vel.append((s.vel_enu_mps[0], s.vel_enu_mps[1]))
            self.pos_std.append(s.std.position_m)
            self.vel_std.append(s.std.velocity_mps)
            self.heading.append(math.nan if s.heading_deg is None else s.heading_deg)

    def track(self, origin: EnuOrigin) -> Track:
        n = len(self.t)
        if n == 0:
            return Track(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))
        order = np.argsort(np.array(self.t), kind="stable")
        enu = origin.to_enu(np.array(self.lat), np.array(self.lon), np.array(self.alt))
        return Track(
            np.array(self.t)[order],
            enu[order, :2],
            np.array(self.vel)[order],
            np.array(self.pos_std)[order],
            np.array(self.vel_std)[order],
            np.array(self.heading)[order],
        )


@dataclass
class Case:
    """One (filter, outage): metrics in the outage and the same window with GNSS."""

    filter: str
    outage: Outage
    metrics: WindowMetrics
    with_gnss: WindowMetrics
    wall_s: float
    track: Track  # the outage run's solution inside the window (for plots)


@dataclass
class FilterResult:
    name: str
    cases: list[Case]
    main: Track | None
    wall_s: float
    cpu_s: float
    data_s: float
    modes: dict[str, int]
    error: str | None = None

    @property
    def realtime_factor(self) -> float | None:
        """Seconds of data per second of wall time (main run + outage runs counted together)."""
        return self.data_s / self.wall_s if self.wall_s > 0 else None

    @property
    def realtime_factor_cpu(self) -> float | None:
        """The same per CPU second of the filter's process: stable on a loaded machine."""
        return self.data_s / self.cpu_s if self.cpu_s > 0 else None


def _default_engine(config: Config, name: str) -> Any:
    try:
        from navd.estimation.engine.engine import Engine
    except ModuleNotFoundError as e:
        if e.name != "navd.estimation.engine.engine":
            raise
        raise UsageError("navd.estimation.engine.engine is not available in this build") from None
    return Engine(config, name)


class _Runner:
    """Pushes samples and advances one engine on the step grid t_k = t0 + k * step_s."""

    def __init__(self, engine: Any, inputs: Inputs, step_s: float) -> None:
        self.engine = engine
        self.inputs = inputs
        self.step_s = step_s
        self.k = 0
        self.i = 0

    def t(self, k: int) -> float:
        return self.inputs.t_start_s + k * self.step_s

    def step(self, mask: Outage | None, sink: SolutionArrays) -> None:
        t_next = self.t(self.k + 1)
        samples, times, is_gnss = self.inputs.samples, self.inputs.times, self.inputs.is_gnss
        n = len(samples)
        while self.i < n and times[self.i] <= t_next:
            if not (mask is not None and is_gnss[self.i] and mask.contains(float(times[self.i]))):
                self.engine.push(samples[self.i])
            self.i += 1
        sink.add(self.engine.advance_to(t_next))
        self.k += 1

    def fork(self) -> _Runner:
        r = _Runner(copy.deepcopy(self.engine), self.inputs, self.step_s)
        r.k, r.i = self.k, self.i
        return r


def run_filter(
    name: str,
    inputs: Inputs,
    windows: Sequence[Outage],
    step_s: float = STEP_S,
    engine_factory: EngineFactory | None = None,
    progress: ProgressFn | None = None,
) -> FilterResult:
    """The main run plus one forked run per outage; never raises for a filter's own failure."""
    factory = engine_factory or _default_engine
    windows = sorted(windows)
    t_stop = min(inputs.t_end_s, max((o.end_s for o in windows), default=inputs.t_end_s) + MAIN_TAIL_S)
    total = (t_stop - inputs.t_start_s) + sum(o.length_s for o in windows)
    done = 0.0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    main_sink = SolutionArrays()
    fork_sinks: list[tuple[Outage, SolutionArrays, float]] = []
    last_report = 0.0
    try:
        runner = _Runner(factory(inputs.config, name), inputs, step_s)
        pending = list(windows)
        while runner.t(runner.k) < t_stop:
            while pending and runner.t(runner.k + 1) >= pending[0].start_s:
                o = pending.pop(0)
                w0 = time.perf_counter()
                fr = runner.fork()
                sink = SolutionArrays()
                # past the end by the horizon, so an engine that emits on its delayed horizon covers the end too
                t_fork_stop = o.end_s + inputs.config.engine.horizon_s + step_s
                while fr.t(fr.k) < t_fork_stop and fr.i < len(inputs.samples):
                    fr.step(o, sink)
                fork_sinks.append((o, sink, time.perf_counter() - w0))
                done += o.length_s
            runner.step(None, main_sink)
            if runner.i >= len(inputs.samples):
                main_sink.add(runner.engine.finish())
                break
            if progress is not None and time.perf_counter() - last_report > 0.5:
                last_report = time.perf_counter()
                progress(name, done + runner.t(runner.k) - inputs.t_start_s, total)
    except UsageError:
        raise
    except Exception as e:  # a filter that fails is reported in its column, the study goes on
        log.warning("filter %s failed: %s: %s", name, type(e).__name__, e)
        return FilterResult(name, [], None, time.perf_counter() - wall0, time.process_time() - cpu0, 0.0,
                            main_sink.modes, f"{type(e).__name__}: {e}")
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if progress is not None:
        progress(name, total, total)
    main = main_sink.track(inputs.origin)
    cases = []
    for o, sink, w in fork_sinks:
        tr = sink.track(inputs.origin)
        m = score_window(tr, inputs.reference, o.start_s, o.end_s)
        g = score_window(main, inputs.reference, o.start_s, o.end_s)
        cases.append(Case(name, o, m, g, w, tr.window(o.start_s, o.end_s)))
    # data processed: the main run plus every outage run (each forked run covers its outage)
    data_s = (t_stop - inputs.t_start_s) + sum(o.length_s for o in windows)
    return FilterResult(name, cases, main, wall, cpu, data_s, main_sink.modes)


# --------------------------------------------------------------------------- the study


@dataclass
class Study:
    inputs: Inputs
    filters: list[str]
    windows: list[Outage]
    results: dict[str, FilterResult]
    lengths_s: list[float]
    step_s: float
    jobs: int
    wall_s: float

    def groups(self) -> list[tuple[str, float, list[Outage]]]:
        """(group, length, windows) in table order: KF-GINS / custom by length, then sliding."""
        out = []
        keys = sorted({(o.group, o.length_s) for o in self.windows}, key=lambda k: (k[0] == "sliding", k[1]))
        for g, length in keys:
            out.append((g, length, [o for o in self.windows if o.group == g and o.length_s == length]))
        return out

    def cases(self, group: str, length_s: float, filt: str) -> list[Case]:
        r = self.results.get(filt)
        if r is None:
            return []
        return [c for c in r.cases if c.outage.group == group and c.outage.length_s == length_s]


_INPUTS: Inputs | None = None  # inherited by forked worker processes
_QUEUE: Any = None


def _worker(name: str, windows: list[Outage], step_s: float) -> FilterResult:
    assert _INPUTS is not None

    def prog(f: str, d: float, t: float) -> None:
        if _QUEUE is not None:
            _QUEUE.put((f, d, t))

    return run_filter(name, _INPUTS, windows, step_s, progress=prog)


class ProgressBar:
    """One line on stderr: overall share of data processed, per-filter state."""

    def __init__(self, filters: Sequence[str], enabled: bool) -> None:
        self.state = {f: (0.0, 1.0) for f in filters}
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self._lock = threading.Lock()

    def __call__(self, f: str, done: float, total: float) -> None:
        with self._lock:
            self.state[f] = (done, max(total, 1e-9))
            if not self.enabled:
                return
            frac = sum(d / t for d, t in self.state.values()) / max(len(self.state), 1)
            n = int(frac * 30)
            running = [f for f, (d, t) in self.state.items() if 0 < d < t]
            line = f"\r[{'#' * n}{'.' * (30 - n)}] {100 * frac:5.1f}% {time.perf_counter() - self.t0:6.0f} s {' '.join(running)[:40]:<40}"
            sys.stderr.write(line)
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def run_study(
    inputs: Inputs,
    filters: Sequence[str],
    windows: Sequence[Outage],
    lengths_s: Sequence[float],
    step_s: float = STEP_S,
    jobs: int = 1,
    engine_factory: EngineFactory | None = None,
    progress: bool = False,
) -> Study:
    """Run every filter over all windows (in ``jobs`` processes) and collect the results."""
    global _INPUTS, _QUEUE
    t0 = time.perf_counter()
    bar = ProgressBar(filters, progress)
    results: dict[str, FilterResult] = {}
    jobs = max(1, min(jobs, len(filters)))
    if jobs > 1 and engine_factory is None and "fork" in mp.get_all_start_methods():
        ctx = mp.get_context("fork")
        _INPUTS, _QUEUE = inputs, ctx.Queue()
        stop = threading.Event()

        def pump() -> None:
            while not stop.is_set():
                try:
                    bar(*_QUEUE.get(timeout=0.2))
                except queue.Empty:
                    continue

        # Fork the workers before the progress thread exists: no thread is copied into a child.
        pool = ctx.Pool(jobs)
        th = threading.Thread(target=pump, daemon=True)
        th.start()
        try:
            asyncs = {f: pool.apply_async(_worker, (f, list(windows), step_s)) for f in filters}
            for f, a in asyncs.items():
                results[f] = a.get()
            pool.close()
        finally:
            pool.terminate()
            pool.join()
            stop.set()
            th.join()
            _INPUTS, _QUEUE = None, None
    else:
        for f in filters:
            results[f] = run_filter(f, inputs, windows, step_s, engine_factory, bar)
    bar.close()
    return Study(inputs, list(filters), sorted(windows), results, list(lengths_s), step_s, jobs, time.perf_counter() - t0)


def plan_for(inputs: Inputs, lengths_s: Sequence[float], starts_rel_s: Sequence[float] | None, sliding: bool = True) -> list[Outage]:
    """The outage windows for a recording (see :mod:`navd.study.outages`)."""
    return outage_plan.plan(inputs.t_start_s, inputs.t_end_s, navigation_start(inputs), lengths_s, starts_rel_s,
                            sliding=sliding)


def navigation_start(inputs: Inputs) -> float | None:
    """When the filters can first navigate: the reference speed above the GNSS-course heading threshold.

    With ``[alignment] heading_source = "magnetometer"`` the heading is known at
    standstill, so the first motion counts instead.
    """
    al = getattr(inputs.config, "alignment", None)
    threshold = outage_plan.MOVING_SPEED_MPS
    if al is not None and getattr(al, "heading_source", "gnss") != "magnetometer":
        threshold = max(threshold, float(al.heading_min_speed_mps))
    ref = inputs.reference
    span = outage_plan.motion_span(ref.t_s, ref.speed_mps, threshold)
    return None if span is None else span[0]


# --------------------------------------------------------------------------- output


def _f(v: float | None, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def _pair(a: float | None, b: float | None, fmt: str = ".1f") -> str:
    return f"{_f(a, fmt)} / {_f(b, fmt)}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def group_title(study: Study, group: str, length_s: float, windows: Sequence[Outage]) -> str:
    inp = study.inputs
    starts = ", ".join(f"{inp.rel(o.start_s):g}" for o in windows)
    nav = navigation_start(inp)
    what = {
        "kf-gins": "KF-GINS method: a start every 60 s after convergence",
        "sliding": "the thesis' sliding starts, 5-21 s after the navigation start"
        + ("" if nav is None else f" at {inp.rel(nav):g} s"),
        "custom": "given starts",
    }.get(group, group)
    return f"{length_s:g} s GPS outages ({what}; starts at {starts} s)"


def summary_rows(study: Study, group: str, length_s: float) -> list[list[str]]:
    rows: list[tuple[str, Callable[[dict[str, Any], dict[str, Any]], str]]] = [
        ("velocity RMSE, km/h (RMS over outages)", lambda s, g: _f(s["vel_rmse_kmh"])),
        ("velocity max error, km/h (worst)", lambda s, g: _f(s["vel_max_kmh"])),
        ("horizontal error max, m (RMS over outages)", lambda s, g: _f(s["pos_max_m_rms"])),
        ("horizontal error max, m (worst)", lambda s, g: _f(s["pos_max_m"])),
        ("horizontal error at end, m (median)", lambda s, g: _f(s["pos_end_m_median"])),
        ("drift, % of distance (median)", lambda s, g: _f(s["drift_pct_median"])),
        ("heading RMSE, deg (vs reference heading, else its course)", lambda s, g: _f(s["heading_rmse_deg"])),
        ("inside 3 sigma, position / velocity, %", lambda s, g: _pair(
            None if s["sigma3_coverage"] is None else 100 * s["sigma3_coverage"],
            None if s["sigma3_coverage_vel"] is None else 100 * s["sigma3_coverage_vel"], ".0f")),
        ("with GNSS: velocity RMSE km/h / horizontal RMSE m", lambda s, g: _pair(g["vel_rmse_kmh"], g["pos_rmse_m"], ".2f")),
    ]
    sums = {}
    for f in study.filters:
        cs = study.cases(group, length_s, f)
        sums[f] = (summarize([c.metrics.to_dict() for c in cs]), summarize([c.with_gnss.to_dict() for c in cs]))
    out = []
    for label, fn in rows:
        out.append([label] + [fn(*sums[f]) if study.results[f].error is None else "failed" for f in study.filters])
    return out


def format_plan(inputs: Inputs, windows: Sequence[Outage]) -> str:
    """The outage windows, one per line (``--dry-run``)."""
    nav = navigation_start(inputs)
    lines = [
        f"{Path(inputs.path).name}: {inputs.t_end_s - inputs.t_start_s:.1f} s with reference; navigation start "
        + ("unknown (the reference never exceeds the heading speed)" if nav is None else f"at {inputs.rel(nav):g} s"),
        "| group | length (s) | start (s) | end (s) |",
        "|---|---|---|---|",
    ]
    for o in windows:
        lines.append(f"| {o.group} | {o.length_s:g} | {inputs.rel(o.start_s):g} | {inputs.rel(o.end_s):g} |")
    return "\n".join(lines) + "\n"


def headline_rows(study: Study) -> list[list[str]]:
    """Per outage set: velocity RMSE, RMS of the max horizontal error (KF-GINS) and the median end error."""
    rows = []
    for group, length, windows in study.groups():
        label = f"{length:g} s {group} ({len(windows)})"
        sums = {f: summarize([c.metrics.to_dict() for c in study.cases(group, length, f)]) for f in study.filters}
        for key, what in (("vel_rmse_kmh", "velocity RMSE, km/h"), ("pos_max_m_rms", "max horizontal error, m (RMS)"),
                          ("pos_end_m_median", "horizontal error at end, m (median)")):
            rows.append([label, what] + [
                "failed" if study.results[f].error else _f(sums[f][key]) for f in study.filters])
            label = ""
    inp = study.inputs
    full = {}
    for f in study.filters:
        r = study.results[f]
        full[f] = None if r.main is None or not len(r.main) else score_window(r.main, inp.reference, inp.t_start_s, inp.t_end_s)
    for i, (key, what) in enumerate((("vel_rmse_kmh", "velocity RMSE, km/h"), ("pos_rmse_m", "horizontal RMSE, m"))):
        rows.append(["with GNSS, main run" if i == 0 else "", what] + [
            "failed" if study.results[f].error else _f(None if full[f] is None else getattr(full[f], key), ".2f")
            for f in study.filters])
    return rows


def format_tables(study: Study) -> str:
    """The thesis-style tables: one per outage length (outages as rows, filters as columns)."""
    inp = study.inputs
    lines = [
        f"navd evaluate {Path(inp.path).name}: {len(study.windows)} outages, filters {', '.join(study.filters)}; "
        f"config from {inp.config_source}, seed {inp.config.engine.seed}",
    ]
    for group, length, windows in study.groups():
        lines += ["", "### " + group_title(study, group, length, windows), ""]
        header = ["outage (s)", "drive: m, turn deg, stop s"] + study.filters
        rows = []
        for o in windows:
            rs = reference_stats(inp.reference, o.start_s, o.end_s)
            row = [f"{inp.rel(o.start_s):g}-{inp.rel(o.end_s):g}",
                   f"{rs['distance_m']:.0f}, {rs['turn_deg']:.0f}, {rs['stopped_s']:.0f}"]
            for f in study.filters:
                c = next((c for c in study.cases(group, length, f) if c.outage == o), None)
                if c is None:
                    row.append("failed" if study.results[f].error else "-")
                else:
                    row.append(f"{_pair(c.metrics.vel_rmse_kmh, c.metrics.vel_max_kmh)} ({_f(c.metrics.pos_max_m)})")
            rows.append(row)
        lines.append("Per outage: velocity error RMSE / max in km/h (max horizontal error in m)")
        lines.append("")
        lines += _table(header, rows)
        lines += ["", "Over these outages:", ""]
        lines += _table(["metric"] + study.filters, summary_rows(study, group, length))
    lines += ["", "### Summary of all outage sets", ""]
    lines += _table(["outages", "metric"] + study.filters, headline_rows(study))
    lines += ["", "### Run time", ""]
    rows = []
    for f in study.filters:
        r = study.results[f]
        if r.error:
            rows.append([f, "failed: " + r.error[:60], "-", "-", "-"])
        else:
            rows.append([f, _f(r.wall_s, ".1f"), _f(r.cpu_s, ".1f"), _f(r.data_s, ".0f"), _f(r.realtime_factor_cpu, ".0f")])
    lines += _table(["filter", "wall s", "CPU s", "data s", "x real time per CPU s"], rows)
    goals = goals_check(study)
    if goals["lines"]:
        lines += ["", "### Goals", ""] + [f"- {g}" for g in goals["lines"]]
    return "\n".join(lines) + "\n"


def goals_check(study: Study) -> dict[str, Any]:
    """The issue's goals for the best non-baseline filter: 60 s velocity RMSE <= 1 km/h, 30 s max error <= 5 m."""
    out: dict[str, Any] = {"lines": []}
    real = [f for f in study.filters if f != "baseline" and study.results[f].error is None]
    for key, length, metric, limit, label, unit in (
        ("vel_rmse_60s_kmh", 60.0, "vel_rmse_kmh", 1.0, "velocity RMSE in 60 s outages", "km/h"),
        ("pos_max_30s_m", 30.0, "pos_max_m", 5.0, "max horizontal error in 30 s outages (worst outage)", "m"),
        ("pos_max_30s_rms_m", 30.0, "pos_max_m_rms", 5.0,
         "max horizontal error in 30 s outages, RMS over outages (the KF-GINS metric; for comparison)", "m"),
    ):
        best: tuple[float, str] | None = None
        for f in real:
            cs = study.cases("kf-gins", length, f) or study.cases("custom", length, f)
            if not cs:
                continue
            v = summarize([c.metrics.to_dict() for c in cs])[metric]
            if v is not None and (best is None or v < best[0]):
                best = (v, f)
        if best is None:
            continue
        ok = best[0] <= limit
        out[key] = {"best_filter": best[1], "value": best[0], "goal": limit, "met": ok}
        out["lines"].append(f"{label}: best {best[1]} {best[0]:.2f} {unit} (goal <= {limit:g} {unit}): {'met' if ok else 'NOT met'}")
    return out


def to_json(study: Study) -> dict[str, Any]:
    """The whole study as one JSON-able document."""
    inp = study.inputs
    cases = []
    for f in study.filters:
        for c in study.results[f].cases:
            d: dict[str, Any] = {
                "filter": f,
                "group": c.outage.group,
                "length_s": c.outage.length_s,
                "outage_start_s": c.outage.start_s,
                "outage_end_s": c.outage.end_s,
                "outage_start_rel_s": inp.rel(c.outage.start_s),
                "outage_end_rel_s": inp.rel(c.outage.end_s),
                "reference": reference_stats(inp.reference, c.outage.start_s, c.outage.end_s),
            }
            d.update(c.metrics.to_dict())
            d["with_gnss"] = c.with_gnss.to_dict()
            d["wall_s"] = c.wall_s
            cases.append(d)
    summary: dict[str, Any] = {}
    for group, length, _ in study.groups():
        summary[f"{group}/{length:g}s"] = {
            f: summarize([c.metrics.to_dict() for c in study.cases(group, length, f)]) for f in study.filters
        }
    filters = {}
    for f in study.filters:
        r = study.results[f]
        filters[f] = {
            "error": r.error,
            "wall_s": r.wall_s,
            "cpu_s": r.cpu_s,
            "data_s": r.data_s,
            "realtime_factor": r.realtime_factor,
            "realtime_factor_cpu": r.realtime_factor_cpu,
            "modes": r.modes,
        }
        if r.main is not None and len(r.main):
            filters[f]["with_gnss"] = score_window(r.main, inp.reference, inp.t_start_s, inp.t_end_s).to_dict()
    goals = goals_check(study)
    goals.pop("lines")
    return {
        "recording": inp.path,
        "config_source": inp.config_source,
        "seed": inp.config.engine.seed,
        "step_s": study.step_s,
        "t_start_s": inp.t_start_s,
        "t_end_s": inp.t_end_s,
        "origin": dataclasses.asdict(inp.origin),
        "samples": inp.counts,
        "filters": study.filters,
        "outages": [
            {"group": o.group, "length_s": o.length_s, "start_s": o.start_s, "end_s": o.end_s,
             "start_rel_s": inp.rel(o.start_s), "end_rel_s": inp.rel(o.end_s)}
            for o in study.windows
        ],
        "cases": cases,
        "summary": summary,
        "filter_runs": filters,
        "goals": goals,
        "jobs": study.jobs,
        "wall_s": study.wall_s,
    }
