"""`navd watch`: a Zenoh client showing the live state, rates and diagnostics of one or many vehicles."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections import defaultdict, deque
from typing import Any

from navd.model.errors import UsageError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("watch", help="live view of navd daemons over Zenoh (client mode)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of a daemon or router (default tcp/127.0.0.1:7447; repeatable)")
    p.add_argument("--vehicle", default="*", metavar="ID", help="vehicle id (default: every vehicle)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: until Ctrl-C)")
    p.add_argument("--json", action="store_true",
                   help="at the end print one JSON document (per vehicle: last state, rates, diagnostics)")
    p.set_defaults(func=run)


class View:
    """What we know per vehicle; updated from Zenoh threads under a lock."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.state: dict[str, Any] = {}
        self.diag: dict[str, Any] = {}
        self.events: dict[str, deque[str]] = defaultdict(lambda: deque(maxlen=3))
        self.times: dict[str, deque[float]] = defaultdict(lambda: deque(maxlen=200))
        self.alive: dict[str, bool] = {}

    def on_state(self, v: str, st: Any) -> None:
        with self.lock:
            self.state[v] = st
            self.times[v].append(time.monotonic())

    def on_diag(self, v: str, d: Any) -> None:
        with self.lock:
            self.diag[v] = d

    def on_event(self, v: str, e: Any) -> None:
        with self.lock:
            self.events[v].append(f"{e.kind}: {e.detail}")

    def on_alive(self, v: str, alive: bool) -> None:
        with self.lock:
            self.alive[v] = alive

    def rate(self, v: str) -> float:
        ts = [t for t in self.times[v] if t > time.monotonic() - 2.0]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0

    def lines(self) -> list[str]:
        out = []
        with self.lock:
            for v in sorted(set(self.state) | set(self.alive)):
                st = self.state.get(v)
                alive = "up" if self.alive.get(v, st is not None) else "DOWN"
                if st is None:
                    out.append(f"{v:<12} {alive:<4} (no state yet)")
                    continue
                d = self.diag.get(v)
                devs = ""
                if d is not None:
                    devs = " ".join(f"{k}={x.get('state', '?')}@{x.get('rate_hz', 0):.0f}Hz"
                                    for k, x in sorted(d.devices.items()))
                    rec = (d.recorder or {}).get("state", "?")
                    devs += f" rec={rec}"
                pos = f"{st.lat_deg:.6f},{st.lon_deg:.6f}" if st.lat_deg is not None and st.lon_deg is not None else "-"
                hdg = f"{st.heading_deg:5.1f}" if st.heading_deg is not None else "   - "
                out.append(f"{v:<12} {alive:<4} {st.mode:<10} {st.filter:<8} {st.speed_mps * 3.6:5.1f} km/h "
                           f"hdg {hdg} std {st.std.position_m:5.2f} m  {pos}  {self.rate(v):4.0f} Hz  {devs}")
                for e in self.events.get(v, ()):
                    out.append(f"{'':<17}event {e}")
        return out

    def document(self) -> dict[str, Any]:
        from navd.model.schema import to_dict

        with self.lock:
            return {v: {"alive": self.alive.get(v), "state_rate_hz": round(self.rate(v), 2),
                        "state": to_dict(st),
                        "diagnostics": to_dict(self.diag[v]) if v in self.diag else None,
                        "events": list(self.events.get(v, ()))}
                    for v, st in self.state.items()}


def run(args: argparse.Namespace) -> int:
    from navd.client import DEFAULT_ENDPOINT, NavClient

    eps = args.connect or [DEFAULT_ENDPOINT]
    try:
        client = NavClient(eps, vehicle=args.vehicle)
    except Exception as e:  # zenoh.ZError: nothing listens there
        raise UsageError(f"cannot connect to {', '.join(eps)}: {e}") from None
    view = View()
    tty = sys.stderr.isatty()
    try:
        client.subscribe("state", view.on_state)
        client.subscribe("diagnostics", view.on_diag)
        client.subscribe("events", view.on_event)
        client.subscribe_alive(view.on_alive)
        for v, st in client.latest("state").items():
            view.on_state(v, st)
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        shown = 0
        while time.monotonic() < end:
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
            lines = view.lines() or [f"waiting for navd/{args.vehicle}/state on {', '.join(eps)} ..."]
            if tty:
                sys.stderr.write(("\x1b[F\x1b[K" * shown) + "\n".join(lines) + "\n")
                shown = len(lines)
            else:
                print("\n".join(lines), file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        client.close()
    if args.json:
        json.dump(view.document(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    return 0
