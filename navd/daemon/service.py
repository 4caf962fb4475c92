"""The navd daemon: drivers -> hub -> (engine, recorder, publisher), on one asyncio loop.

Data path (architecture.md section 1).  Drivers call :meth:`Daemon.emit` on
the loop thread with raw chunks and decoded samples; the :class:`~navd.daemon.hub.Hub`
gives each a global sequence number and offers it to three bounded queues:

* ``engine``: drained by the engine loop (``[engine] rate_hz``, absolute
  deadlines) which pushes the samples and then calls ``advance_to(now)``;
* ``recorder``: a worker thread writing MCAP (disk stalls never block the loop);
* ``publisher``: a task putting outputs on Zenoh.

Exact replay.  The engine's output depends on its inputs *and* on which
inputs were present at each ``advance_to``.  Both are recorded with the hub's
sequence number as MCAP ``Message.sequence``: every sample on ``/imu``,
``/gnss/fix``, ``/odometry/wheel``, every ``advance_to(t)`` on
``/engine/advance`` (``{"t": t}``) and, if the engine queue ever overflowed,
the sequence numbers it lost on ``/engine/dropped``.  Because the engine queue
is drained immediately before each ``advance_to`` on the same thread, the
sequence order *is* the call order; ``navd replay`` sorts by it.

Health.  ``WATCHDOG=1`` is sent only while the engine and diagnostics loops
tick on time; ``READY=1`` once every configured device is up (or after
``ready_timeout_s``); ``STATUS=`` every diagnostics period.  SIGTERM/SIGINT
stop cleanly (recording closed, Zenoh closed, exit 0); SIGHUP starts a new
recording file.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from drivers.base import Driver, RawChunk, host_time_s
from drivers.registry import build_drivers
from navd.config import Config
from navd.daemon.hub import Envelope, Hub, Subscription, ThreadSubscription
from navd.daemon.scheduler import PeriodicLoop
from navd.daemon.sdnotify import Notifier
from navd.estimation.engine.loader import EngineLike, make_engine
from navd.model import topics
from navd.model.samples import Diagnostics, Event, GnssFix, ImuSample, NavState, WheelSpeed, t_to_ns
from navd.recording.rotation import JsonMessage, RecordingManager

log = logging.getLogger(__name__)

SAMPLE_TOPICS: dict[type, str] = {ImuSample: topics.IMU, GnssFix: topics.GNSS_FIX, WheelSpeed: topics.WHEEL}
INPUT_TOPICS = topics.INPUT_TOPICS
ADVANCE_TOPIC = topics.ENGINE_ADVANCE
DROPPED_TOPIC = topics.ENGINE_DROPPED
ADVANCE_SCHEMA = {
    "title": "navd.EngineAdvance",
    "type": "object",
    "properties": {"t": {"type": "number", "description": "Engine.advance_to argument [s, navd timeline]"}},
    "required": ["t"],
}
DROPPED_SCHEMA = {
    "title": "navd.EngineDropped",
    "type": "object",
    "properties": {"seqs": {"type": "array", "items": {"type": "integer"},
                            "description": "sequence numbers of inputs the engine queue dropped"}},
    "required": ["seqs"],
}
# A device is reported lost after this long without samples [s]
LOST_AFTER_S = {"/imu": 0.5, topics.GNSS_FIX: 3.0, topics.WHEEL: 1.0}
DEVICE_OF_TOPIC = {"/imu": "imu", topics.GNSS_FIX: "gnss", topics.WHEEL: "can"}

StatusFn = Callable[[dict[str, Any]], None]


class _Rates:
    """Per-topic arrival rates over the last diagnostics period [Hz]."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self._t = time.monotonic()
        self.hz: dict[str, float] = {}

    def update(self, counts: dict[str, int]) -> dict[str, float]:
        now = time.monotonic()
        dt = max(now - self._t, 1e-6)
        self.hz = {k: (v - self._last.get(k, 0)) / dt for k, v in counts.items()}
        self._last, self._t = dict(counts), now
        return self.hz


class _Latency:
    """Arrival -> Zenoh put latency of IMU samples [s] (last N)."""

    def __init__(self, n: int = 20000) -> None:
        self.values: deque[float] = deque(maxlen=n)

    def add(self, v: float) -> None:
        self.values.append(v)

    def summary(self) -> dict[str, float]:
        if not self.values:
            return {}
        v = sorted(self.values)
        return {"n": len(v), "p50_us": v[len(v) // 2] * 1e6, "p99_us": v[min(len(v) - 1, int(len(v) * 0.99))] * 1e6,
                "max_us": v[-1] * 1e6}


class RecorderThread(threading.Thread):
    """Owns the RecordingManager; writes what the hub queues; ``None`` ends it."""

    def __init__(self, manager: RecordingManager, sub: ThreadSubscription) -> None:
        super().__init__(name="navd-recorder", daemon=True)
        self.manager = manager
        self.sub = sub
        self.reopen_requested = threading.Event()
        self.failed: str | None = None
        self.write_errors = 0

    def run(self) -> None:
        q = self.sub.queue
        m = self.manager
        try:
            while True:
                env: Envelope | None | bool
                try:
                    env = q.get(timeout=0.2)
                except queue.Empty:  # idle: flush on time
                    env = False
                if self.reopen_requested.is_set():
                    self.reopen_requested.clear()
                    m.reopen()
                if env is None:
                    break
                if isinstance(env, Envelope):
                    try:
                        m.write(env.topic, env.item, env.t_ns, env.seq)
                    except (TypeError, ValueError) as e:  # a message the writer refuses: counted, skipped
                        self.write_errors += 1
                        if self.write_errors <= 3:
                            log.error("cannot record %s message: %s", env.topic, e)
                else:
                    m.maybe_flush()
        except Exception as e:  # a bug here must not take navigation down: log, stop recording
            self.failed = repr(e)
            log.exception("recorder thread failed")
        finally:
            try:
                m.close()
            except Exception:
                log.exception("closing the recording failed")


class Daemon:
    """Run the configured drivers, engine, recorder and publisher until stopped.

    Loop affinity: every method runs on the event loop thread, except those of
    :class:`RecorderThread` and the Zenoh query callbacks (see navd.daemon.publisher).
    """

    def __init__(
        self,
        config: Config,
        drivers: Sequence[Driver] | None = None,
        *,
        record_dir: str | Path | None = None,
        notifier: Notifier | None = None,
        on_status: StatusFn | None = None,
        metadata: dict[str, dict[str, Any]] | None = None,
        ready_timeout_s: float = 10.0,
        engine: EngineLike | None = None,
    ) -> None:
        self.config = config
        self.drivers: list[Driver] = list(drivers) if drivers is not None else build_drivers(config)
        self.record_dir = Path(record_dir) if record_dir is not None else Path(config.recording.dir)
        self.notifier = notifier or Notifier()
        self.on_status = on_status
        self.metadata = metadata or {}
        self.ready_timeout_s = ready_timeout_s
        self.hub = Hub()
        self.engine: EngineLike = engine if engine is not None else make_engine(config)
        self.engine_sub = self.hub.subscribe(Subscription("engine", 20000, INPUT_TOPICS))
        self.events_proc: Any = None
        self.recorder: RecorderThread | None = None
        self.manager: RecordingManager | None = None
        self.publisher: Any = None
        self.pub_sub: Subscription | None = None
        self.latest_state: NavState | None = None
        self.latest_diag: Diagnostics | None = None
        self.events: deque[Event] = deque(maxlen=200)
        self.ready = False
        self.stop_event: asyncio.Event | None = None
        self.exit_code = 0
        self.started_at = 0.0
        self.latency = _Latency()
        self.rates = _Rates()
        self.counts = {"unknown_items": 0, "engine_errors": 0}
        self._last_arrival: dict[str, float] = {}
        self._lost: dict[str, float] = {}
        self._tasks: list[asyncio.Task[Any]] = []
        self._loops: list[PeriodicLoop] = []
        self._engine_loop: PeriodicLoop | None = None
        self._diag_loop: PeriodicLoop | None = None

    # ------------------------------------------------------------------ input

    def emit(self, out: Any) -> None:
        """Driver output (RawChunk or sample); called on the loop thread, never blocks."""
        if isinstance(out, RawChunk):
            self.hub.publish(out.topic, out.data, out.t_ns)
            return
        topic = SAMPLE_TOPICS.get(type(out))
        if topic is None:
            self.counts["unknown_items"] += 1
            return
        now = host_time_s()
        self.hub.publish(topic, out, t_to_ns(now))
        self._last_arrival[topic] = now
        lost_at = self._lost.pop(topic, None)
        if lost_at is not None:
            dev = DEVICE_OF_TOPIC[topic]
            gap = now - lost_at + LOST_AFTER_S[topic]
            self._output(Event(t=now, kind=f"{dev}.restored", detail=f"{dev} samples again after a {gap:.2f} s gap",
                               data={"gap_s": round(gap, 3), "topic": topic}))
        if isinstance(out, GnssFix) and out.has_fix:
            from navd.model.location import location_from_fix, location_schema

            loc = location_from_fix(out)
            if loc is not None:
                self.hub.publish(topics.GNSS_LOCATION, JsonMessage("foxglove.LocationFix", location_schema(), loc), t_to_ns(now))

    # ------------------------------------------------------------------ engine loop

    def _output(self, o: Any) -> None:
        now_ns = time.monotonic_ns()
        if isinstance(o, NavState):
            self.latest_state = o
            self.hub.publish(topics.NAV_STATE, o, now_ns)
            from navd.model.location import location_from_state, location_schema

            loc = location_from_state(o)
            if loc is not None:
                self.hub.publish(topics.NAV_LOCATION, JsonMessage("foxglove.LocationFix", location_schema(), loc), now_ns)
        elif isinstance(o, Event):
            self.events.append(o)
            self.hub.publish(topics.NAV_EVENTS, o, now_ns)

    def _engine_tick(self, _deadline: float) -> None:
        dropped = self.engine_sub.take_dropped_seqs()
        if dropped:
            self.hub.publish(DROPPED_TOPIC, JsonMessage("navd.EngineDropped", DROPPED_SCHEMA, {"seqs": dropped}),
                             time.monotonic_ns())
            self._output(Event(t=host_time_s(), kind="engine.input_dropped",
                               detail=f"engine queue full: {len(dropped)} inputs dropped"))
        for env in self.engine_sub.drain():
            self.engine.push(env.item)
        t = host_time_s()
        self.hub.publish(ADVANCE_TOPIC, JsonMessage("navd.EngineAdvance", ADVANCE_SCHEMA, {"t": t}), t_to_ns(t))
        try:
            outs = self.engine.advance_to(t)
        except Exception:  # an engine bug: counted; the loop and the recording go on
            self.counts["engine_errors"] += 1
            if self.counts["engine_errors"] <= 3:
                log.exception("engine.advance_to failed")
            outs = []
        for o in outs:
            self._output(o)
        self._check_lost(t)

    def _check_lost(self, now: float) -> None:
        for topic, last in self._last_arrival.items():
            if topic not in self._lost and now - last > LOST_AFTER_S[topic]:
                self._lost[topic] = now
                dev = DEVICE_OF_TOPIC[topic]
                self._output(Event(t=now, kind=f"{dev}.lost", detail=f"no {dev} samples for {now - last:.2f} s",
                                   data={"topic": topic, "last_s": last}))

    # ------------------------------------------------------------------ diagnostics

    def diagnostics(self) -> Diagnostics:
        hz = self.rates.update(dict(self.hub.published))
        devices: dict[str, Any] = {}
        for d in self.drivers:
            try:
                devices[d.name] = {"state": d.state(), "counters": d.counters()}
            except Exception as e:
                devices[getattr(d, "name", "?")] = {"state": "error", "error": repr(e)}
        for topic, dev in DEVICE_OF_TOPIC.items():
            if dev in devices:
                devices[dev]["rate_hz"] = round(hz.get(topic, 0.0), 2)
                devices[dev]["lost"] = topic in self._lost
        try:
            eng = dict(self.engine.diagnostics())
        except Exception as e:
            eng = {"error": repr(e)}
        eng["loops"] = {lp.name: lp.stats() for lp in self._loops}
        eng["hub"] = self.hub.stats()
        eng["state_rate_hz"] = round(hz.get(topics.NAV_STATE, 0.0), 2)
        eng["counts"] = dict(self.counts)
        if self.events_proc is not None:
            eng["event_detector"] = self.events_proc.stats()
        if self.publisher is not None:
            eng["publisher"] = {**self.publisher.stats(), "imu_latency": self.latency.summary()}
        rec: dict[str, Any] = self.manager.stats() if self.manager is not None else {"state": "disabled"}
        if self.recorder is not None:
            rec["write_errors"] = self.recorder.write_errors
            if self.recorder.failed:
                rec["thread_failed"] = self.recorder.failed
        return Diagnostics(t=host_time_s(), devices=devices, engine=eng, recorder=rec)

    def status(self) -> dict[str, Any]:
        st = self.latest_state
        hz = self.rates.hz
        return {
            "mode": st.mode if st else "starting",
            "filter": st.filter if st else None,
            "speed_mps": st.speed_mps if st else None,
            "heading_deg": st.heading_deg if st else None,
            "position_std_m": st.std.position_m if st else None,
            "lat_deg": st.lat_deg if st else None,
            "lon_deg": st.lon_deg if st else None,
            "rates_hz": {k: round(hz.get(t, 0.0), 1) for k, t in
                         (("imu", topics.IMU), ("gnss", topics.GNSS_FIX), ("wheel", topics.WHEEL), ("state", topics.NAV_STATE))},
            "recording": self.manager.state if self.manager else "disabled",
            "uptime_s": time.monotonic() - self.started_at,
        }

    def _diag_tick(self, _deadline: float) -> None:
        diag = self.diagnostics()
        self.latest_diag = diag
        self.hub.publish(topics.DIAGNOSTICS, diag, time.monotonic_ns())
        s = self.status()
        self.notifier.status(
            f"mode={s['mode']} imu={s['rates_hz']['imu']:.0f}Hz gnss={s['rates_hz']['gnss']:.1f}Hz "
            f"state={s['rates_hz']['state']:.0f}Hz rec={s['recording']}"
        )
        if not self.ready and (all(d.state() == "ok" for d in self.drivers)
                               or time.monotonic() - self.started_at > self.ready_timeout_s):
            self._set_ready()
        if self.on_status is not None:
            try:
                self.on_status(s)
            except Exception:
                log.exception("status callback failed")

    def _set_ready(self) -> None:
        self.ready = True
        states = ", ".join(f"{d.name}={d.state()}" for d in self.drivers) or "no devices"
        self.notifier.ready(f"running ({states})")
        log.info("ready (%s)", states)

    def _watchdog_tick(self, _deadline: float) -> None:
        now = asyncio.get_running_loop().time()
        loops = [lp for lp in (self._engine_loop, self._diag_loop) if lp is not None]
        if loops and all(lp.healthy(now) for lp in loops):
            self.notifier.watchdog()

    # ------------------------------------------------------------------ publisher

    async def _publish_task(self) -> None:
        assert self.pub_sub is not None
        sub, pub = self.pub_sub, self.publisher
        while True:
            env = await sub.get()
            pub.put_topic(env.topic, env.item)
            if env.topic == topics.IMU:
                self.latency.add(time.monotonic_ns() / 1e9 - env.t_ns / 1e9)

    # ------------------------------------------------------------------ recorder

    def _recorder_event(self, kind: str, detail: str, data: dict[str, Any]) -> None:
        """From the recorder thread (via call_soon_threadsafe)."""
        self._output(Event(t=host_time_s(), kind=kind, detail=detail, data=data))

    def request_reopen(self) -> None:
        if self.recorder is not None:
            log.info("SIGHUP: starting a new recording file")
            self.recorder.reopen_requested.set()

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.started_at = time.monotonic()
        self.notifier.status("starting")
        recovered: list[Path] = []
        if self.config.recording.enabled:

            def on_event(kind: str, detail: str, data: dict[str, Any]) -> None:
                loop.call_soon_threadsafe(self._recorder_event, kind, detail, data)

            self.manager = RecordingManager(self.config, self.record_dir, on_event=on_event, metadata=self.metadata)
            recovered = self.manager.recover_parts()
            self.manager.enforce_cap()
            self.manager.open()
            sub = ThreadSubscription("recorder", 50000)
            self.hub.subscribe(sub)
            self.recorder = RecorderThread(self.manager, sub)
            self.recorder.start()
        if self.config.publisher.enabled:
            from navd.daemon.publisher import Publisher

            self.publisher = Publisher(self.config)
            self.publisher.open()  # ConfigError on a bad [zenoh] table or a busy port
            published = {topics.NAV_STATE, topics.NAV_EVENTS, topics.DIAGNOSTICS, topics.GNSS_FIX, topics.WHEEL}
            if self.config.publisher.publish_imu:
                published.add(topics.IMU)
            self.pub_sub = self.hub.subscribe(Subscription("publisher", 2000, published))
            self._tasks.append(loop.create_task(self._publish_task(), name="publisher"))
        events_cfg = getattr(self.config, "events", None)
        if events_cfg is not None and events_cfg.enabled:
            from navd.daemon.events_worker import EventsProcess

            esub = ThreadSubscription("events", 5000, (topics.IMU, topics.GNSS_FIX))
            self.hub.subscribe(esub)
            self.events_proc = EventsProcess(self.config, esub, loop, self._output)
        for p in recovered:  # now recorded and published
            self._output(Event(t=host_time_s(), kind="recording.recovered",
                               detail=f"recovered {p.name} left by an unclean exit", data={"file": str(p)}))
        for d in self.drivers:
            self._tasks.append(loop.create_task(self._run_driver(d), name=f"driver:{d.name}"))
        self._engine_loop = PeriodicLoop("engine", 1.0 / self.config.engine.rate_hz, self._engine_tick)
        self._diag_loop = PeriodicLoop("diagnostics", self.config.publisher.diagnostics_period_s, self._diag_tick)
        self._loops = [self._engine_loop, self._diag_loop]
        if self.notifier.watchdog_period_s:
            self._loops.append(PeriodicLoop("watchdog", self.notifier.watchdog_period_s, self._watchdog_tick))
        for lp in self._loops:
            lp.start()
        if not self.drivers:
            self._set_ready()

    async def _run_driver(self, d: Driver) -> None:
        try:
            await d.run(self.emit)
        except asyncio.CancelledError:
            raise
        except Exception as e:  # the contract says drivers never raise; if one does, say so and go on
            log.exception("driver %s stopped", d.name)
            self._output(Event(t=host_time_s(), kind=f"{d.name}.failed", detail=f"driver stopped: {e!r}"))

    async def stop(self) -> None:
        """Stop drivers and loops, close Zenoh and the recording (bounded: ~1.5 s worst case)."""
        self.notifier.stopping()
        for lp in self._loops:
            await lp.stop()
        for t in self._tasks:
            t.cancel()
        if self._tasks:
            await asyncio.wait(self._tasks, timeout=0.5)
        self._tasks.clear()
        if self.publisher is not None:
            self.publisher.close()
        if self.events_proc is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.events_proc.stop, 0.4)
        if self.recorder is not None:
            self.recorder.sub.close()
            await asyncio.get_running_loop().run_in_executor(None, self.recorder.join, 1.5)
            if self.recorder.is_alive():
                log.error("recorder did not finish in time; the .part will be recovered at next start")
        self.notifier.close()

    async def run(self, stop: asyncio.Event | None = None, *, handle_signals: bool = True) -> int:
        """Start, wait for ``stop`` (or SIGTERM/SIGINT), stop; returns the exit code."""
        loop = asyncio.get_running_loop()
        self.stop_event = stop or asyncio.Event()
        installed: list[signal.Signals] = []
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.stop_event.set)
                installed.append(sig)
            loop.add_signal_handler(signal.SIGHUP, self.request_reopen)
            installed.append(signal.SIGHUP)
        try:
            await self.start()
            await self.stop_event.wait()
        finally:
            await self.stop()
            for sig in installed:
                with contextlib.suppress(Exception):
                    loop.remove_signal_handler(sig)
        return self.exit_code

    @property
    def recording_files(self) -> list[str]:
        return list(self.manager.files) if self.manager else []
