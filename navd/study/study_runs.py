"""Running filters over a recording: the main run and one forked run per outage (see navd.study.evaluate)."""

from __future__ import annotations

import copy
import logging
import math
import multiprocessing as mp
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navd.analysis.metrics import EnuOrigin, Track, WindowMetrics, score_window
from navd.config import Config
from navd.model.errors import UsageError
from navd.model.samples import NavState
from navd.study.outages import Outage
from navd.study.study_inputs import Inputs

log = logging.getLogger(__name__)

STEP_S = 0.02
MAIN_TAIL_S = 5.0  # the main run stops this long after the last outage
NOT_NAVIGATING = ("warming", "aligning")

EngineFactory = Callable[[Config, str], Any]
ProgressFn = Callable[[str, float, float], None]  # (filter, done seconds of data, total)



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
    from navd.estimation.engine.engine import Engine

    return Engine(config, name)


def _preload(name: str) -> None:
    """Import the engine and the filter's module before the clock starts: a process pays that once,
    not per recording (and a study's first filter would otherwise carry it alone)."""
    import importlib

    from navd.estimation.engine import engine  # noqa: F401
    from navd.estimation.filters.registry import FILTER_MODULES

    module = FILTER_MODULES.get(name)
    if module is not None:
        importlib.import_module(module)


class _EngineDriver:
    """Pushes samples and advances one engine on the step grid t_k = t0 + k * step_s."""

    def __init__(self, engine: Any, inputs: Inputs, step_s: float, times: list[float] | None = None) -> None:
        self.engine = engine
        self.inputs = inputs
        self.step_s = step_s
        self.k = 0
        self.i = 0
        # the sample times as python floats: step() reads one per sample, numpy scalar indexing costs more
        self._times = inputs.times.tolist() if times is None else times

    def t(self, k: int) -> float:
        return self.inputs.t_start_s + k * self.step_s

    def step(self, mask: Outage | None, sink: SolutionArrays) -> None:
        t_next = self.t(self.k + 1)
        samples, times, is_gnss = self.inputs.samples, self._times, self.inputs.is_gnss
        n = len(samples)
        i = self.i
        push = self.engine.push
        while i < n and times[i] <= t_next:
            if mask is None or not (is_gnss[i] and mask.contains(times[i])):
                push(samples[i])
            i += 1
        self.i = i
        sink.add(self.engine.advance_to(t_next))
        self.k += 1

    def fork(self) -> _EngineDriver:
        r = _EngineDriver(copy.deepcopy(self.engine), self.inputs, self.step_s, self._times)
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
    _preload(name)
    windows = sorted(windows)
    t_stop = min(inputs.t_end_s, max((o.end_s for o in windows), default=inputs.t_end_s) + MAIN_TAIL_S)
    total = (t_stop - inputs.t_start_s) + sum(o.length_s for o in windows)
    done = 0.0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    main_sink = SolutionArrays()
    fork_sinks: list[tuple[Outage, SolutionArrays, float]] = []
    last_report = 0.0
    try:
        runner = _EngineDriver(factory(inputs.config, name), inputs, step_s)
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


# CPU cost of a filter relative to the planar ones (bench/speed_table.py): the pool's order
RELATIVE_COST = {"ins-ukf": 12.0, "pf": 5.0, "ins": 3.0, "ukf": 1.5}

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


def _default_signals() -> None:
    """A forked pool worker dies on SIGTERM/SIGINT whatever handler its parent had installed (a handler
    copied from a parent that embeds navd would make ``Pool.terminate`` wait for ever)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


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
        pool = ctx.Pool(jobs, initializer=_default_signals)
        th = threading.Thread(target=pump, daemon=True)
        th.start()
        try:
            # the slowest filters first, so the pool's last minutes are not one long filter alone
            order = sorted(filters, key=lambda f: -RELATIVE_COST.get(f, 1.0))
            asyncs = {f: pool.apply_async(_worker, (f, list(windows), step_s)) for f in order}
            for f in filters:  # results in the requested order
                results[f] = asyncs[f].get()
            pool.close()  # the workers end on the pool's sentinels: no signal needed
            pool.join()
        finally:
            pool.terminate()  # after an error (or Ctrl-C): SIGTERM, which the workers obey (_default_signals)
            pool.join()
            stop.set()
            th.join()
            _INPUTS, _QUEUE = None, None
    else:
        for f in filters:
            results[f] = run_filter(f, inputs, windows, step_s, engine_factory, bar)
    bar.close()
    return Study(inputs, list(filters), sorted(windows), results, list(lengths_s), step_s, jobs, time.perf_counter() - t0)
