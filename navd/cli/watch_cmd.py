"""`navd watch`: the fleet view, a Zenoh client of a daemon or a router (navd.fleet.view).

On a terminal the table refreshes in place (one line per car, the latest events below);
with ``--json`` or when stdout is not a terminal it is a log, one line per update.
TLS, credentials and any Zenoh option: ``--zenoh-config FILE`` / ``ZENOH_CONFIG`` / ``--zenoh K=V``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from navd.model.errors import UsageError


def register(sub: Any) -> None:
    from navd.cli.router_cmd import add_zenoh_flags
    from navd.fleet.view import SORT_KEYS

    p: argparse.ArgumentParser = sub.add_parser(
        "watch", help="fleet view over Zenoh: every car's mode, speed, std, GNSS, last seen (client mode)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of a daemon or router (default tcp/127.0.0.1:7447 unless the Zenoh file "
                        "sets one; repeatable)")
    p.add_argument("--vehicle", default="*", metavar="ID", help="vehicle id (default: every vehicle)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: until Ctrl-C)")
    p.add_argument("--sort", choices=SORT_KEYS, default="vehicle", help="row order (default vehicle)")
    p.add_argument("--interval", type=float, default=0.5, metavar="S", help="refresh period (default 0.5 s)")
    p.add_argument("--json", action="store_true",
                   help="a JSON line per update (state, event, presence) and a summary line at the end")
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def document(view: Any, now: float) -> dict[str, Any]:
    """Per vehicle: presence, state rate, last state, diagnostics, latest events (the --json summary)."""
    from navd.model.schema import to_dict

    with view.lock:
        rows = dict(view.rows)
        events = list(view.events)
    return {v: {"alive": row.alive, "state_rate_hz": round(view.rate_hz(row, now), 2),
                "state": to_dict(row.state) if row.state is not None else None,
                "diagnostics": to_dict(row.diag) if row.diag is not None else None,
                "events": [f"{e.kind}: {e.detail}" for _, ev, e in events if ev == v][-3:]}
            for v, row in sorted(rows.items())}


def run(args: argparse.Namespace) -> int:
    from navd.client import NavClient
    from navd.config import ConfigError
    from navd.fleet.router import attachment_meta
    from navd.fleet.view import FleetView, format_update
    from navd.fleet.zenoh_config import client_layers, parse_assignments
    from navd.model.samples import NavState, decode

    layers = client_layers(args.connect, config_file=args.zenoh_config, assignments=args.zenoh,
                           default_connect=["tcp/127.0.0.1:7447"])
    where = ", ".join(map(str, layers.merged().get("connect/endpoints", ([], ""))[0]))
    try:
        client = NavClient(args.connect, vehicle=args.vehicle, config_file=args.zenoh_config,
                           zenoh_options=dict(parse_assignments(args.zenoh)))
    except ConfigError:
        raise
    except Exception as e:  # zenoh.ZError: nothing listens there, TLS refused, bad credentials
        raise UsageError(f"cannot connect to {where}: {e}") from None
    view = FleetView()
    live = sys.stdout.isatty() and not args.json
    try:
        client.subscribe("state", lambda v, st: view.on_state(v, st, time.time()))
        client.subscribe("diagnostics", lambda v, d: view.on_diag(v, d, time.time()))
        client.subscribe("events", lambda v, e: view.on_event(v, e, time.time()))
        client.subscribe_alive(view.on_alive)
        for r in client.session.get(f"navd/{args.vehicle}/state", timeout=2.0):
            if r.ok is not None:
                try:
                    st = decode(NavState, r.ok.payload.to_bytes())
                except Exception:  # a foreign payload
                    continue
                view.seed(str(r.ok.key_expr).split("/")[1], st, attachment_meta(r.ok.attachment))
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        if live:
            sys.stdout.write("\x1b[2J")
        while time.monotonic() < end:
            time.sleep(min(args.interval, max(0.0, end - time.monotonic())))
            now = time.time()
            if live:
                lines = view.render(now, args.sort, header=f"navd watch {where}: ")
                # redraw in place: home, each line cleared to its end, then clear below
                sys.stdout.write("\x1b[H" + "".join(f"{ln}\x1b[K\n" for ln in lines) + "\x1b[J")
                sys.stdout.flush()
                continue
            for u in view.take_updates(now):
                print(json.dumps(u) if args.json else format_update(u), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        client.close()
    if args.json:
        print(json.dumps({"type": "summary", "vehicles": document(view, time.time())}), flush=True)
    return 0
