"""A small Python API to navd's Zenoh outputs, for other programs.

    from navd.client import NavClient
    with NavClient("tcp/127.0.0.1:7447", vehicle="car-1") as c:
        print(c.latest_state())                    # NavState | None (asks the queryable)
        c.subscribe_state(lambda s: print(s.speed_mps))

The client is a Zenoh *client* session connected to the daemon (or a router); TLS,
credentials or any other Zenoh option come from a standard Zenoh JSON5 file
(``config_file=`` or ``ZENOH_CONFIG``) or ``zenoh_options`` (docs/fleet.md);
``vehicle="*"`` follows every vehicle.  Callbacks run on a Zenoh thread: hand
the state to your own loop (``loop.call_soon_threadsafe``) if you use asyncio.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from types import TracebackType
from typing import Any

from navd.fleet.zenoh_config import client_layers
from navd.model.samples import Diagnostics, Event, GnssFix, NavState, WheelSpeed, decode

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
KEY_TYPES: dict[str, type] = {
    "state": NavState,
    "events": Event,
    "diagnostics": Diagnostics,
    "gnss": GnssFix,
    "odometry": WheelSpeed,
}


def client_config(connect: list[str] | None, extra: dict[str, Any] | None = None,
                  config_file: str | None = None) -> Any:
    """Client defaults < Zenoh JSON5 file (``config_file`` or ``ZENOH_CONFIG``) < ``extra`` < ``connect``."""
    return client_layers(connect, options=extra, config_file=config_file, default_connect=[DEFAULT_ENDPOINT]).build()


def vehicle_of(key_expr: str) -> str:
    parts = key_expr.split("/")
    return parts[1] if len(parts) > 2 else ""


class NavClient:
    def __init__(self, connect: str | list[str] | None = None, vehicle: str = "*",
                 zenoh_options: dict[str, Any] | None = None, config_file: str | None = None) -> None:
        """``connect=None``: the endpoints of the Zenoh file, else ``DEFAULT_ENDPOINT``."""
        import zenoh

        zenoh.init_log_from_env_or("error")
        self.vehicle = vehicle
        eps = [connect] if isinstance(connect, str) else (list(connect) if connect else None)
        self.session = zenoh.open(client_config(eps, zenoh_options, config_file))  # ZError if nothing listens
        self._subs: list[Any] = []

    def _key(self, what: str) -> str:
        return f"navd/{self.vehicle}/{what}"

    def subscribe(self, what: str, callback: Callable[[str, Any], None]) -> None:
        """``callback(vehicle, message)`` for every message on navd/<vehicle>/<what>."""
        cls = KEY_TYPES[what]

        def on_sample(s: Any) -> None:
            try:
                msg: Any = decode(cls, s.payload.to_bytes())
            except Exception as e:  # a bad payload from a foreign publisher: skip it
                log.debug("bad %s payload: %s", what, e)
                return
            callback(vehicle_of(str(s.key_expr)), msg)

        self._subs.append(self.session.declare_subscriber(self._key(what), on_sample))

    def subscribe_state(self, callback: Callable[[NavState], None]) -> None:
        """``callback(state)`` for every NavState (of every followed vehicle)."""
        self.subscribe("state", lambda _v, st: callback(st))

    def latest(self, what: str = "state", timeout_s: float = 2.0) -> dict[str, Any]:
        """Ask the queryables: vehicle -> latest message (state or diagnostics)."""
        cls = KEY_TYPES[what]
        out: dict[str, Any] = {}
        for r in self.session.get(self._key(what), timeout=timeout_s):
            if r.ok is None:
                continue
            try:
                out[vehicle_of(str(r.ok.key_expr))] = decode(cls, r.ok.payload.to_bytes())
            except Exception as e:
                log.debug("bad reply: %s", e)
        return out

    def latest_state(self, timeout_s: float = 2.0) -> NavState | None:
        """The latest NavState of the followed vehicle (the first one when following '*')."""
        got = self.latest("state", timeout_s)
        return next(iter(got.values()), None)

    def alive(self, timeout_s: float = 1.0) -> list[str]:
        """Vehicles whose daemon holds its liveliness token."""
        out = []
        for r in self.session.liveliness().get(self._key("alive"), timeout=timeout_s):
            if r.ok is not None:
                out.append(vehicle_of(str(r.ok.key_expr)))
        return sorted(out)

    def subscribe_alive(self, callback: Callable[[str, bool], None]) -> None:
        """``callback(vehicle, alive)`` when a daemon appears or disappears."""
        import zenoh

        def on_token(s: Any) -> None:
            callback(vehicle_of(str(s.key_expr)), s.kind == zenoh.SampleKind.PUT)

        self._subs.append(self.session.liveliness().declare_subscriber(self._key("alive"), on_token, history=True))

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception as e:
                log.debug("undeclare: %s", e)
        self._subs.clear()
        self.session.close()

    def __enter__(self) -> NavClient:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def subscribe_state(callback: Callable[[NavState], None], connect: str | None = None,
                    vehicle: str = "*") -> NavClient:
    """Follow NavState; returns the client (close it when done)."""
    c = NavClient(connect, vehicle)
    c.subscribe_state(callback)
    return c


def latest_state(connect: str | None = None, vehicle: str = "*", timeout_s: float = 2.0) -> NavState | None:
    """One-shot: the latest NavState from the queryable (None if no daemon answers)."""
    with NavClient(connect, vehicle) as c:
        return c.latest_state(timeout_s)
