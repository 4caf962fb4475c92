"""The navd daemon: drivers -> hub -> (engine, recorder, publisher), on one asyncio loop.

Data path (docs/architecture.md).  Drivers call :meth:`Daemon.emit` on
the loop thread with raw chunks and decoded samples; the :class:`~navd.daemon.hub.Hub`
gives each a global sequence number and offers it to three bounded queues:

* ``engine``: drained by the engine loop (``[engine] rate_hz``, absolute
  deadlines, :mod:`navd.daemon.engine_loop`) which pushes the samples and then
  calls ``advance_to(now)``; what it records makes replay exact;
* ``recorder``: a worker thread writing MCAP (:mod:`navd.daemon.recorder_thread`);
* ``publisher``: a task putting outputs on Zenoh (:mod:`navd.daemon.publisher`).

Health (:mod:`navd.daemon.health`).  ``WATCHDOG=1`` is sent only while the
engine and diagnostics loops tick on time; ``READY=1`` once every configured
device is up (or after ``ready_timeout_s``); ``STATUS=`` every diagnostics
period.  SIGTERM/SIGINT stop cleanly (recording closed, Zenoh closed, exit 0);
SIGHUP starts a new recording file.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drivers.base import Driver, RawChunk, host_time_s
from drivers.registry import build_drivers
from navd.config import Config
from navd.daemon import health
from navd.daemon.calibration_store import CalibrationStore
from navd.daemon.engine_loop import (
    ADVANCE_TOPIC,
    DEVICE_OF_TOPIC,
    DROPPED_TOPIC,
    LOST_AFTER_S,
    EngineLoop,
)
from navd.daemon.hub import BatchSubscription, DirectSubscription, Envelope, Hub, Subscription
from navd.daemon.recorder_thread import BATCH_S, RecorderThread
from navd.daemon.scheduler import PeriodicLoop
from navd.daemon.sdnotify import Notifier
from navd.estimation.calibration.prior import METADATA_NAME, metadata_record
from navd.estimation.engine.loader import EngineLike, make_engine
from navd.model import pose, topics
from navd.model.engine_markers import ADVANCE_SCHEMA, DROPPED_SCHEMA
from navd.model.samples import Diagnostics, Event, GnssFix, ImuSample, NavState, WheelSpeed, t_to_ns
from navd.model.schema import encode
from navd.recording.rotation import JsonMessage, RecordingManager

if TYPE_CHECKING:
    from navd.daemon.events_worker import EventsProcess
    from navd.daemon.publisher import Publisher

__all__ = ["ADVANCE_SCHEMA", "ADVANCE_TOPIC", "DEVICE_OF_TOPIC", "DROPPED_SCHEMA", "DROPPED_TOPIC", "LOST_AFTER_S",
           "SAMPLE_TOPICS", "Daemon", "RecorderThread"]

log = logging.getLogger(__name__)

SAMPLE_TOPICS: dict[type, str] = {ImuSample: topics.IMU, GnssFix: topics.GNSS_FIX, WheelSpeed: topics.WHEEL}

StatusFn = Callable[[dict[str, Any]], None]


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
        calibration_store: CalibrationStore | None = None,
    ) -> None:
        self.config = config
        self.drivers: list[Driver] = list(drivers) if drivers is not None else build_drivers(config)
        self.record_dir = Path(record_dir) if record_dir is not None else Path(config.recording.dir)
        self.notifier = notifier or Notifier()
        self.on_status = on_status
        self.metadata = metadata or {}
        self.ready_timeout_s = ready_timeout_s
        self.hub = Hub()
        # persisted calibration: the saved one is the engine's prior, recorded for replay, and what the
        # engine learned is saved at stop (navd.daemon.calibration_store; only `navd run` passes a store)
        self.calibration_store = calibration_store
        prior = calibration_store.load() if calibration_store is not None and engine is None else None
        if calibration_store is not None:
            self.metadata = {**self.metadata, METADATA_NAME: metadata_record(prior)}
        self.engine: EngineLike = engine if engine is not None else make_engine(config, prior=prior)
        self.engine_loop = EngineLoop(self.hub, self.engine, self._output)
        self.engine_sub: Subscription = self.engine_loop.sub
        self.events_proc: EventsProcess | None = None
        self.recorder: RecorderThread | None = None
        self.manager: RecordingManager | None = None
        self.publisher: Publisher | None = None
        self.pub_sub: Subscription | None = None
        self.latest_state: NavState | None = None
        self.pose_frames = pose.PoseFrames()
        self.latest_diag: Diagnostics | None = None
        self.events: deque[Event] = deque(maxlen=200)
        self.ready = False
        self.stop_event: asyncio.Event | None = None
        self.exit_code = 0
        self.started_at = 0.0
        self.latency = health.Latency()
        self.rates = health.Rates()
        self.counts = {"unknown_items": 0}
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
        self.engine_loop.arrived(topic, now)
        if isinstance(out, GnssFix) and out.has_fix:
            from navd.model.location import location_from_fix, location_schema
            from navd.recording import wall_clock

            wall_clock.note_gnss_fix(out)  # a new file uses GNSS UTC if the host clock is off

            loc = location_from_fix(out)
            if loc is not None:
                self.hub.publish(topics.GNSS_LOCATION, JsonMessage("foxglove.LocationFix", location_schema(), loc), t_to_ns(now))

    # ------------------------------------------------------------------ outputs

    def _output(self, o: Any) -> None:
        now_ns = time.monotonic_ns()
        if isinstance(o, NavState):
            self.latest_state = o
            self.hub.publish(topics.NAV_STATE, o, now_ns)
            from navd.model.location import location_from_state, location_schema

            loc = location_from_state(o)
            if loc is not None:
                self.hub.publish(topics.NAV_LOCATION, JsonMessage("foxglove.LocationFix", location_schema(), loc), now_ns)
            for topic, name, obj in self.pose_frames.messages(o):  # Foxglove 3-D: /nav/tf, /nav/pose
                self.hub.publish(topic, JsonMessage(name, pose.schema(name), obj), now_ns)
        elif isinstance(o, Event):
            self.events.append(o)
            self.hub.publish(topics.NAV_EVENTS, o, now_ns)

    # ------------------------------------------------------------------ diagnostics

    def diagnostics(self) -> Diagnostics:
        hz = self.rates.update(self.hub.published)
        devices = health.device_table(self.drivers, hz, self.engine_loop.lost, DEVICE_OF_TOPIC)
        try:
            eng = dict(self.engine.diagnostics())
        except Exception as e:
            eng = {"error": repr(e)}
        eng["loops"] = {lp.name: lp.stats() for lp in self._loops}
        eng["hub"] = self.hub.stats()
        eng["state_rate_hz"] = round(hz.get(topics.NAV_STATE, 0.0), 2)
        eng["stall"] = self.engine_loop.stall.diagnostics(host_time_s())
        eng["counts"] = {**self.counts, "engine_errors": self.engine_loop.errors}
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
        return health.status(self.latest_state, self.rates.hz, self.manager.state if self.manager else "disabled",
                             time.monotonic() - self.started_at, stalled=self.engine_loop.stall.stalled)

    def _diag_tick(self, _deadline: float) -> None:
        diag = self.diagnostics()
        self.latest_diag = diag
        self.hub.publish(topics.DIAGNOSTICS, diag, time.monotonic_ns())
        s = self.status()
        self.notifier.status(health.status_line(s))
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
        if loops and all(lp.healthy(now) for lp in loops) and not self.engine_loop.stall.stalled:
            self.notifier.watchdog()  # a stalled engine (samples in, no state out) is not healthy

    # ------------------------------------------------------------------ publisher

    def _publish(self, env: Envelope) -> None:
        """Inside Hub.publish, on the loop thread: Zenoh puts never block (CongestionControl.DROP), so
        the sample goes out at once, with no queue and no task wake-up per message."""
        pub = self.publisher
        if pub is None:
            return
        if env.payload is None:  # encoded once: the recorder writes these same bytes (Envelope.payload)
            with contextlib.suppress(TypeError, ValueError):  # put() counts the error when it encodes again
                env.payload = encode(env.item)
        pub.put_topic(env.topic, env.item, env.payload)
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
            sub = BatchSubscription("recorder", 50000, interval_s=BATCH_S)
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
            # first: the put goes out before the queues see the item, and they reuse its JSON bytes
            self.pub_sub = self.hub.subscribe(DirectSubscription("publisher", self._publish, published), first=True)
        events_cfg = getattr(self.config, "events", None)
        if events_cfg is not None and events_cfg.enabled:
            from navd.daemon.events_worker import EventsProcess

            esub = BatchSubscription("events", 5000, (topics.IMU, topics.GNSS_FIX))
            self.hub.subscribe(esub)
            self.events_proc = EventsProcess(self.config, esub, loop, self._output)
        for p in recovered:  # now recorded and published
            self._output(Event(t=host_time_s(), kind="recording.recovered",
                               detail=f"recovered {p.name} left by an unclean exit", data={"file": str(p)}))
        for d in self.drivers:
            self._tasks.append(loop.create_task(self._run_driver(d), name=f"driver:{d.name}"))
        self._engine_loop = PeriodicLoop("engine", 1.0 / self.config.engine.rate_hz, self.engine_loop.tick)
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
        """Stop drivers and loops, close Zenoh and the recording (bounded: ~2 s worst case)."""
        for lp in self._loops:  # first, so no WATCHDOG=1 follows STOPPING=1
            await lp.stop()
        self.notifier.stopping()
        for t in self._tasks:
            t.cancel()
        if self._tasks:
            await asyncio.wait(self._tasks, timeout=0.5)
        self._tasks.clear()
        # the recorder and the event detector finish in worker threads while Zenoh closes here
        loop = asyncio.get_running_loop()
        waits: list[asyncio.Future[None]] = []
        if self.recorder is not None:
            self.recorder.sub.close()
            waits.append(loop.run_in_executor(None, self.recorder.join, 1.5))
        if self.events_proc is not None:
            waits.append(loop.run_in_executor(None, self.events_proc.stop, 0.4))
        if self.publisher is not None:
            self.publisher.close()
        await asyncio.gather(*waits)
        if self.recorder is not None and self.recorder.is_alive():
            log.error("recorder did not finish in time; the .part will be recovered at next start")
        self._save_calibration()
        self.notifier.close()

    def _save_calibration(self) -> None:
        """What the engine learned -> the state directory (the next start's prior)."""
        learned = getattr(self.engine, "calibration", None)
        if self.calibration_store is None or learned is None:
            return
        try:
            cal = learned()
            if cal is None:
                log.info("nothing learned this run: saved calibration left as it was")
                return
            path = self.calibration_store.save(dataclasses.replace(
                cal, source="navd run, stopped " + time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())))
            log.info("calibration saved to %s", path)
        except Exception as e:  # stopping must not fail on a full disk or a read-only state directory
            log.error("calibration not saved: %s", e)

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
