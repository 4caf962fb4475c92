"""Re-run a recording through the same decoders and the same engine as the daemon.

Three kinds of recording, detected from their topics:

``live`` (made by the daemon: has ``/engine/advance``)
    Every engine input was recorded with the daemon hub's global sequence
    number (MCAP ``Message.sequence``): the samples on ``/imu``,
    ``/gnss/fix``, ``/odometry/wheel``, each ``advance_to(t)`` on
    ``/engine/advance`` and any inputs the engine queue dropped
    (``/engine/dropped``).  Replay walks them in sequence order, which is the
    daemon's call order, so the engine sees exactly what it saw live and a
    ``--check`` compares the states bit for bit.

    Raw device bytes (``/raw/imu``, ``/raw/nmea``, ``/raw/can``) are fed to the
    drivers' stream decoders with their recorded arrival times
    (``log_time / 1e9``, exactly the float the driver used).  Each decoded
    sample is matched to the recorded sample at the same place of the engine
    order; the decoded one is what the engine gets.  A recorded sample the
    decoder does not produce (e.g. an epoch a driver flushed at an unplug,
    which has no bytes of its own) is pushed as recorded and counted
    (``recorded_only``), as are decoded samples that were never recorded
    (``decoded_only``) and value differences (``mismatched``).

``samples`` (imported datasets: decoded samples, no advance records)
    Samples are pushed in time order and the engine is advanced on a grid of
    the filter period, then finished.

``raw`` (raw bytes only)
    The raw chunks are decoded in arrival order, then as ``samples``.

``--outage T0:T1`` (seconds since the first sample) withholds GNSS fixes in
the window from the engine (the fixes still count as decoded).

``--start-at S`` (seconds since the first sample) gives the engine nothing
older: it starts mid-drive, as after a daemon restart (``skipped_before_start``
counts the inputs and advances left out).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.registry import make_decoder
from navd.config import Config
from navd.estimation.calibration.prior import METADATA_NAME, Calibration, metadata_record, prior_from_metadata
from navd.estimation.engine.loader import make_engine
from navd.model import pose, topics
from navd.model.engine_markers import ADVANCE_SCHEMA
from navd.model.location import location_from_state, location_schema
from navd.model.samples import Event, GnssFix, NavState, t_to_ns, to_dict
from navd.recording.reader import RecordingError, open_recording

log = logging.getLogger(__name__)

INPUT_TOPICS = topics.INPUT_TOPICS
RAW_TO_SAMPLE = topics.RAW_TO_SAMPLE
ADVANCE_TOPIC = topics.ENGINE_ADVANCE
FINISH_TOPIC = topics.ENGINE_FINISH
DROPPED_TOPIC = topics.ENGINE_DROPPED
LOOKAHEAD = 8  # decoded samples skipped at most to find the recorded one


@dataclass
class Window:
    start_s: float
    end_s: float

    def contains(self, t: float) -> bool:
        return self.start_s <= t <= self.end_s


def parse_outage(text: str) -> Window:
    """``"T0:T1"`` (seconds since the first sample) -> Window; ValueError on bad text."""
    a, sep, b = text.partition(":")
    if not sep:
        raise ValueError(f"outage {text!r}: expected T0:T1")
    w = Window(float(a), float(b))
    if not (math.isfinite(w.start_s) and math.isfinite(w.end_s)) or w.end_s <= w.start_s:
        raise ValueError(f"outage {text!r}: need finite T0 < T1")
    return w


@dataclass
class DecoderStats:
    decoded: int = 0
    matched: int = 0
    mismatched: int = 0
    recorded_only: int = 0
    decoded_only: int = 0
    first_mismatch: dict[str, Any] | None = None


@dataclass
class ReplayResult:
    path: str
    kind: str
    filter: str
    config_source: str
    states: list[NavState] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    pushed: dict[str, int] = field(default_factory=dict)
    masked: int = 0
    skipped_before_start: int = 0
    advances: int = 0
    dropped_inputs: int = 0
    decoders: dict[str, DecoderStats] = field(default_factory=dict)
    check: dict[str, Any] | None = None
    out: str | None = None
    prior: Calibration | None = None  # the calibration the engine started from
    calibration: Calibration | None = None  # what it learned (Engine.calibration() at the end)

    def summary(self) -> dict[str, Any]:
        return {
            "input": self.path,
            "kind": self.kind,
            "filter": self.filter,
            "config_source": self.config_source,
            "pushed": self.pushed,
            "gnss_masked": self.masked,
            "skipped_before_start": self.skipped_before_start,
            "advances": self.advances,
            "dropped_inputs": self.dropped_inputs,
            "states": len(self.states),
            "events": len(self.events),
            "decoders": {k: dataclasses.asdict(v) for k, v in self.decoders.items()},
            "check": self.check,
            "out": self.out,
            "calibration_prior": self.prior.to_dict() if self.prior is not None else None,
        }


class _Feeder:
    """Pushes inputs into the engine, applies outage masks, collects outputs and the input log."""

    def __init__(self, engine: Any, windows: list[Window], res: ReplayResult,
                 sink: Callable[[str, Any], None] | None, start_at_s: float = 0.0) -> None:
        self.engine = engine
        self.windows = windows
        self.res = res
        self.sink = sink
        self.t0: float | None = None
        self.start_at_s = start_at_s

    def _before_start(self, t: float) -> bool:
        if self.start_at_s > 0.0 and (self.t0 is None or t - self.t0 < self.start_at_s):
            self.res.skipped_before_start += 1
            return True
        return False

    def push(self, topic: str, sample: Any) -> None:
        if self.t0 is None:
            self.t0 = sample.t
        if self._before_start(sample.t):
            return
        if isinstance(sample, GnssFix) and self.windows:
            rel = sample.t - self.t0
            if any(w.contains(rel) for w in self.windows):
                self.res.masked += 1
                return
        self.engine.push(sample)
        self.res.pushed[topic] = self.res.pushed.get(topic, 0) + 1
        if self.sink:
            self.sink(topic, sample)

    def outputs(self, outs: Iterable[Any]) -> None:
        for o in outs:
            if isinstance(o, NavState):
                self.res.states.append(o)
                if self.sink:
                    self.sink(topics.NAV_STATE, o)
            elif isinstance(o, Event):
                self.res.events.append(o)
                if self.sink:
                    self.sink(topics.NAV_EVENTS, o)

    def finish(self) -> None:
        if self.sink:
            self.sink(FINISH_TOPIC, {"t": 0.0})
        self.outputs(self.engine.finish())

    def advance(self, t: float) -> None:
        if self._before_start(t):
            return
        self.res.advances += 1
        if self.sink:
            self.sink(ADVANCE_TOPIC, {"t": t})
        self.outputs(self.engine.advance_to(t))


def _take_decoded(q: deque[Any], recorded: Any, st: DecoderStats) -> Any:
    """The decoded sample matching ``recorded`` (see module doc), or ``recorded`` itself."""
    for k in range(min(len(q), LOOKAHEAD)):
        if q[k] == recorded:
            for _ in range(k):
                q.popleft()
                st.decoded_only += 1
            st.matched += 1
            return q.popleft()
    if q and type(q[0]) is type(recorded) and getattr(q[0], "seq", None) == getattr(recorded, "seq", None) \
            and abs(q[0].t - recorded.t) < 0.5:
        # same sample, different value: the decoder changed; the engine gets the decoded one
        got = q.popleft()
        st.mismatched += 1
        if st.first_mismatch is None:
            a, b = to_dict(recorded), to_dict(got)
            st.first_mismatch = {"t": recorded.t, "fields": sorted(k for k in a if a.get(k) != b.get(k)),
                                 "recorded": a, "decoded": b}
        return got
    st.recorded_only += 1
    return recorded


def _replay_live(recs: list[Any], feeder: _Feeder, config: Config, res: ReplayResult,
                 use_raw: bool) -> list[NavState]:
    wanted = [*INPUT_TOPICS, ADVANCE_TOPIC, FINISH_TOPIC, DROPPED_TOPIC, topics.NAV_STATE]
    if use_raw:
        wanted += list(RAW_TO_SAMPLE)
    # the daemon's sequence numbers run on across the files of one session
    msgs = sorted((m for rec in recs for m in rec.messages(wanted, log_time_order=False)), key=lambda m: m.sequence)
    dropped: set[int] = set()
    for m in msgs:
        if m.topic == DROPPED_TOPIC:
            dropped.update(int(s) for s in m.value.get("seqs", []))
    res.dropped_inputs = len(dropped)
    decoders: dict[str, Any] = {}
    queues: dict[str, deque[Any]] = {}
    if use_raw:
        present = {m.topic for m in msgs if m.topic in RAW_TO_SAMPLE}
        for raw in sorted(present):
            dec = make_decoder(raw, config)
            if dec is not None:
                decoders[raw] = dec
                queues[RAW_TO_SAMPLE[raw]] = deque()
                res.decoders[RAW_TO_SAMPLE[raw]] = DecoderStats()
            else:
                log.warning("no stream decoder for %s: using the recorded samples", raw)
    recorded_states: list[NavState] = []
    for m in msgs:
        if m.topic in decoders:
            dec = decoders[m.topic]
            t_arr = m.log_time_ns / 1e9
            # an empty chunk is the daemon's marker of a decoder flush (device gone, see navd.daemon.service)
            out = dec.feed(m.value, t_arr) if m.value else dec.flush(t_arr)
            sample_topic = RAW_TO_SAMPLE[m.topic]
            res.decoders[sample_topic].decoded += len(out)
            queues[sample_topic].extend(out)
        elif m.topic in INPUT_TOPICS:
            sample = m.value
            q = queues.get(m.topic)
            if q is not None:
                sample = _take_decoded(q, sample, res.decoders[m.topic])
            if m.sequence not in dropped:
                feeder.push(m.topic, sample)
        elif m.topic == ADVANCE_TOPIC:
            feeder.advance(float(m.value["t"]))
        elif m.topic == FINISH_TOPIC:
            feeder.finish()
        elif m.topic == topics.NAV_STATE:
            recorded_states.append(m.value)
    for topic, q in queues.items():
        res.decoders[topic].decoded_only += len(q)
    return recorded_states


def _replay_offline(samples: list[tuple[str, Any]], feeder: _Feeder, config: Config) -> None:
    period = 1.0 / config.engine.rate_hz
    horizon = config.engine.horizon_s
    order = sorted(range(len(samples)), key=lambda i: (samples[i][1].t, i))
    next_grid: float | None = None
    for i in order:
        topic, s = samples[i]
        if next_grid is None:
            next_grid = math.floor(s.t / period) * period + period
        while s.t >= next_grid:
            feeder.advance(next_grid + horizon)
            next_grid += period
        feeder.push(topic, s)
    feeder.finish()


def _compare(recorded: list[NavState], replayed: list[NavState]) -> dict[str, Any]:
    from navd.model.schema import encode

    n = min(len(recorded), len(replayed))
    out: dict[str, Any] = {"recorded": len(recorded), "replayed": len(replayed), "compared": n,
                           "identical": True, "first_difference": None}
    if not recorded:
        out["identical"] = False
        out["first_difference"] = {"index": 0, "reason": "the recording has no /nav/state to compare with"}
        return out
    for i in range(n):
        a, b = recorded[i], replayed[i]
        if encode(a) != encode(b):
            da, db = to_dict(a), to_dict(b)
            out["identical"] = False
            out["first_difference"] = {
                "index": i, "t": a.t,
                "fields": sorted(k for k in set(da) | set(db) if da.get(k) != db.get(k)),
                "recorded": da, "replayed": db,
            }
            return out
    if len(replayed) < len(recorded):
        out["identical"] = False
        out["first_difference"] = {"index": n, "reason": "replay produced fewer states than recorded"}
    # more replayed states than recorded: a cut (recovered) file lost the last outputs; not a difference
    out["replay_extra"] = max(0, len(replayed) - len(recorded))
    return out


def session_note(recs: list[Any]) -> str | None:
    """Why an exact replay of these files cannot be expected, if it cannot (None: it can)."""
    sess = [r.metadata.get("navd.session") for r in recs]
    if not all(sess):
        return None
    ids = {x["id"] for x in sess if x}
    nums = [int(x["file"]) for x in sess if x]
    if len(ids) > 1:
        return "the files come from different daemon sessions"
    if nums[0] != 1:
        return (f"the first file is file {nums[0]} of its session: the engine state it started from is in the "
                "earlier files (give them all, in order)")
    if nums != list(range(1, len(nums) + 1)):
        return "files of the session are missing or out of order"
    return None


def replay(
    path: str | Path | list[str] | list[Path],
    *,
    filter_name: str | None = None,
    config: Config | None = None,
    outages: list[Window] | None = None,
    out: str | Path | None = None,
    check: bool = False,
    use_raw: bool = True,
    start_at_s: float = 0.0,
    prior: Calibration | None = None,
    recorded_prior: bool = True,
) -> ReplayResult:
    """Replay a recording (see the module doc); raises RecordingError/OSError on unreadable input.

    ``prior``: a saved calibration to start from; without one, the prior the recorded run started
    from (MCAP metadata ``navd.calibration_prior``) unless ``recorded_prior`` is False."""
    paths = [Path(p) for p in path] if isinstance(path, list) else [Path(path)]
    recs = [open_recording(p) for p in paths]
    rec = recs[0]
    source = "given" if config is not None else "recording"
    cfg = config if config is not None else rec.config()
    if filter_name is not None:
        cfg = dataclasses.replace(cfg, engine=dataclasses.replace(cfg.engine, filter=filter_name))
    if prior is None and recorded_prior:
        try:
            prior = prior_from_metadata(rec.metadata)  # a live run's start calibration: replay is exact
        except ValueError as e:
            raise RecordingError(f"{paths[0]}: recorded calibration prior unusable: {e}") from e
    engine = make_engine(cfg, prior=prior)
    res = ReplayResult(path=", ".join(str(p) for p in paths), kind="", filter=cfg.engine.filter,
                       config_source=source, prior=prior)
    writer = None
    sink = None
    if out is not None:
        writer = _OutWriter(Path(out), cfg, str(path), rec.metadata, prior)
        sink = writer.write
    feeder = _Feeder(engine, list(outages or []), res, sink, start_at_s)
    present: dict[str, str] = {}
    for r in recs:
        present.update(r.topics)
    try:
        if ADVANCE_TOPIC in present:
            res.kind = "live"
            recorded = _replay_live(recs, feeder, cfg, res, use_raw)
            if check:
                res.check = _compare(recorded, res.states)
                note = session_note(recs)
                if note:
                    res.check["note"] = note
        else:
            has_samples = any(t in present for t in INPUT_TOPICS)
            res.kind = "samples" if has_samples else "raw"
            samples = [x for r in recs for x in _offline_samples(r, cfg, res)] if not has_samples else [
                (m.topic, m.value) for r in recs for m in r.messages(list(INPUT_TOPICS), log_time_order=False)]
            _replay_offline(samples, feeder, cfg)
            if check:
                recorded = [m.value for r in recs for m in r.messages(topics.NAV_STATE, log_time_order=False)]
                res.check = _compare(recorded, res.states)
    finally:
        if writer is not None:
            res.out = str(writer.close())
    if res.states:
        res.filter = res.states[-1].filter
    learned = getattr(engine, "calibration", None)
    res.calibration = learned() if learned is not None else None
    return res


def _offline_samples(rec: Any, cfg: Config, res: ReplayResult) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    decoders: dict[str, Any] = {}
    for m in rec.messages(list(RAW_TO_SAMPLE), log_time_order=True):
        if m.topic not in decoders:
            decoders[m.topic] = make_decoder(m.topic, cfg)
            res.decoders[RAW_TO_SAMPLE[m.topic]] = DecoderStats()
        dec = decoders[m.topic]
        if dec is None:
            continue
        got = dec.feed(m.value, m.log_time_ns / 1e9) if m.value else dec.flush(m.log_time_ns / 1e9)
        res.decoders[RAW_TO_SAMPLE[m.topic]].decoded += len(got)
        out.extend((RAW_TO_SAMPLE[m.topic], s) for s in got)
    return out


class _OutWriter:
    """The replay's own MCAP: the inputs it pushed, its advances and outputs, in order."""

    def __init__(self, path: Path, cfg: Config, source: str, meta: dict[str, dict[str, str]] | None = None,
                 prior: Calibration | None = None) -> None:
        from navd.recording import wall_clock
        from navd.recording.writer import McapRecorder

        clock = wall_clock.from_metadata(meta or {})  # the source's UTC offset: the replay lines up with it
        md = {"navd": {"source": source, "replay": "true"}}
        if prior is not None:  # a replay of this file starts from the same calibration
            md[METADATA_NAME] = metadata_record(prior)
        self.rec = McapRecorder(path, config=cfg, metadata=md,
                                flush_interval_s=None, wall_clock=clock)
        self.seq = 0
        self.pose_frames = pose.PoseFrames()

    def write(self, topic: str, msg: Any) -> None:
        self.seq += 1
        if isinstance(msg, dict):
            t = float(msg["t"])
            name = "navd.EngineFinish" if topic == FINISH_TOPIC else "navd.EngineAdvance"
            self.rec.write_json(topic, name, ADVANCE_SCHEMA, msg, max(t_to_ns(t), 0), self.seq)
            return
        t_ns = max(t_to_ns(msg.t), 0)
        self.rec.write(topic, msg, t_ns, self.seq)
        if isinstance(msg, NavState):
            loc = location_from_state(msg)
            if loc is not None:
                self.seq += 1
                self.rec.write_json(topics.NAV_LOCATION, "foxglove.LocationFix", location_schema(), loc, t_ns, self.seq)
            for topic, name, obj in self.pose_frames.messages(msg):  # Foxglove 3-D: /nav/tf, /nav/pose
                self.seq += 1
                self.rec.write_json(topic, name, pose.schema_bytes(name), obj, t_ns, self.seq)

    def close(self) -> Path:
        return self.rec.close()
