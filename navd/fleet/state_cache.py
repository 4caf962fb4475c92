"""The fleet router's memory: the latest state, diagnostics and events of every car, and its presence.

Pure bookkeeping with an injected wall clock (``now`` in Unix seconds is passed in), so
"a car that stopped 30 s ago" is tested without sleeping.  Payloads are kept as the
car published them (JSON identical to MCAP) with their Zenoh encoding and timestamp;
the router never re-encodes a car's message.

Presence: a car is ``online`` while its liveliness token ``navd/<vehicle>/alive`` exists.
A car seen only through its messages (no token ever seen) counts as online while its
last message is younger than ``stale_after_s``.  Cars are never forgotten: an offline
car keeps its last state and its last-seen time.

Thread safety: Zenoh calls in from several threads; every method takes the lock.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

KINDS = ("state", "diagnostics", "events")


@dataclass(slots=True)
class Stored:
    """One message as received: payload, encoding (e.g. ``application/json;navd.NavState``), Zenoh timestamp.

    ``payload`` and ``encoding`` are kept as given (``bytes``/``str``, or Zenoh's ``ZBytes``/
    ``Encoding`` straight from the sample: no copy on the router's hot path); :attr:`data` is bytes.
    """

    payload: Any
    encoding: Any
    timestamp: Any = None
    received_unix_s: float = 0.0

    @property
    def data(self) -> bytes:
        return self.payload if isinstance(self.payload, bytes) else bytes(self.payload.to_bytes())


@dataclass
class CarRecord:
    vehicle: str
    state: Stored | None = None
    diagnostics: Stored | None = None
    events: deque[Stored] = field(default_factory=lambda: deque(maxlen=20))
    token: bool | None = None  # None: never seen a liveliness token
    joined_unix_s: float | None = None
    left_unix_s: float | None = None
    last_seen_unix_s: float | None = None
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))


def vehicle_of(key_expr: str) -> str | None:
    """``navd/<vehicle>/<what>`` -> vehicle (None for anything else)."""
    parts = key_expr.split("/")
    return parts[1] if len(parts) == 3 and parts[0] == "navd" and parts[1] else None


class FleetCache:
    def __init__(self, *, keep_events: int = 20, stale_after_s: float = 5.0) -> None:
        self.keep_events = keep_events
        self.stale_after_s = stale_after_s
        self._cars: dict[str, CarRecord] = {}
        self._lock = threading.Lock()
        self.joins = 0
        self.leaves = 0

    def _car(self, vehicle: str) -> CarRecord:
        rec = self._cars.get(vehicle)
        if rec is None:
            rec = self._cars[vehicle] = CarRecord(vehicle, events=deque(maxlen=self.keep_events))
        return rec

    def on_message(self, vehicle: str, kind: str, msg: Stored) -> None:
        """A state, diagnostics or events sample from ``vehicle`` (``msg.received_unix_s`` = now)."""
        with self._lock:
            rec = self._car(vehicle)
            if kind == "state":
                rec.state = msg
            elif kind == "diagnostics":
                rec.diagnostics = msg
            elif kind == "events":
                rec.events.append(msg)
            else:
                return
            rec.counts[kind] += 1
            rec.last_seen_unix_s = msg.received_unix_s

    def on_alive(self, vehicle: str, alive: bool, now: float) -> bool:
        """Token PUT (joined) or DELETE (left); returns True when the presence changed."""
        with self._lock:
            rec = self._car(vehicle)
            if rec.token == alive:
                return False
            rec.token = alive
            if alive:
                rec.joined_unix_s = now
                self.joins += 1
            else:
                rec.left_unix_s = now
                self.leaves += 1
            return True

    def _online(self, rec: CarRecord, now: float) -> bool:
        if rec.token is not None:
            return rec.token
        return rec.last_seen_unix_s is not None and now - rec.last_seen_unix_s <= self.stale_after_s

    def meta(self, vehicle: str, now: float) -> dict[str, Any]:
        """What the router knows about one car besides its payloads (sent as the reply attachment)."""
        with self._lock:
            rec = self._cars[vehicle]
            return self._meta(rec, now)

    def _meta(self, rec: CarRecord, now: float) -> dict[str, Any]:
        seen = rec.last_seen_unix_s
        return {
            "vehicle": rec.vehicle,
            "online": self._online(rec, now),
            "last_seen_unix_s": seen,
            "age_s": None if seen is None else round(now - seen, 3),
            "joined_unix_s": rec.joined_unix_s,
            "left_unix_s": rec.left_unix_s,
            "counts": dict(rec.counts),
        }

    def latest(self, kind: str) -> list[tuple[str, Stored]]:
        """(vehicle, latest message) for every car that has one, sorted by vehicle."""
        with self._lock:
            out = []
            for v in sorted(self._cars):
                rec = self._cars[v]
                msg = rec.state if kind == "state" else rec.diagnostics if kind == "diagnostics" else None
                if msg is not None:
                    out.append((v, msg))
            return out

    def events(self, vehicle: str) -> list[Stored]:
        with self._lock:
            rec = self._cars.get(vehicle)
            return list(rec.events) if rec else []

    def vehicles(self) -> list[str]:
        with self._lock:
            return sorted(self._cars)

    def summary(self, now: float) -> dict[str, Any]:
        """Every car's presence and counters (the router's ``navd/@fleet`` reply)."""
        with self._lock:
            cars = {v: self._meta(rec, now) for v, rec in sorted(self._cars.items())}
        return {"now_unix_s": now, "cars": cars, "online": sum(1 for m in cars.values() if m["online"]),
                "joins": self.joins, "leaves": self.leaves}
