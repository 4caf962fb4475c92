"""A separate Zenoh *client* process watching one navd vehicle (used by test_demo_integration).

    python tests/zenoh_probe.py ENDPOINT VEHICLE

Prints one JSON line per observation on stdout (flushed): ``alive`` (PUT/DELETE of the liveliness
token), ``mode`` (each mode change of the state stream), ``event``, ``query`` (result of asking the
state and diagnostics queryables every second), ``count`` (states received so far, every second), and at the end (stdin closed) ``summary``
with the state arrival times.  Host monotonic times (``mono``) let the test line them up.
"""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh


def out(obj: dict) -> None:  # type: ignore[type-arg]
    obj["mono"] = time.monotonic()
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> int:
    endpoint, vehicle = sys.argv[1], sys.argv[2]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = None
    while session is None:  # the daemon may not listen yet
        try:
            session = zenoh.open(conf)
        except Exception:
            time.sleep(0.1)
    lock = threading.Lock()
    state_times: list[float] = []
    last_mode: list[str | None] = [None]
    stop = threading.Event()

    def on_state(s: zenoh.Sample) -> None:
        st = json.loads(s.payload.to_bytes())
        with lock:
            state_times.append(time.monotonic())
            if st["mode"] != last_mode[0]:
                last_mode[0] = st["mode"]
                out({"type": "mode", "mode": st["mode"], "t": st["t"], "encoding": str(s.encoding)})

    def on_event(s: zenoh.Sample) -> None:
        e = json.loads(s.payload.to_bytes())
        out({"type": "event", "kind": e["kind"], "detail": e.get("detail", ""), "data": e.get("data")})

    def on_alive(s: zenoh.Sample) -> None:
        out({"type": "alive", "kind": "PUT" if s.kind == zenoh.SampleKind.PUT else "DELETE", "key": str(s.key_expr)})

    subs = [
        session.declare_subscriber(f"navd/{vehicle}/state", on_state),
        session.declare_subscriber(f"navd/{vehicle}/events", on_event),
        session.liveliness().declare_subscriber(f"navd/{vehicle}/alive", on_alive, history=True),
    ]

    def querier() -> None:
        while not stop.wait(1.0):
            with lock:
                n = len(state_times)
            out({"type": "count", "states": n})
            for what in ("state", "diagnostics"):
                try:
                    replies = [json.loads(r.ok.payload.to_bytes()) for r in
                               session.get(f"navd/{vehicle}/{what}", timeout=1.0) if r.ok]
                except Exception as e:  # session closing
                    out({"type": "query", "what": what, "error": repr(e)})
                    continue
                doc = {"type": "query", "what": what, "replies": len(replies)}
                if replies and what == "state":
                    doc["mode"] = replies[0]["mode"]
                if replies and what == "diagnostics":
                    doc["recorder"] = (replies[0].get("recorder") or {}).get("state")
                    doc["devices"] = {k: v.get("state") for k, v in replies[0]["devices"].items()}
                out(doc)

    th = threading.Thread(target=querier, daemon=True)
    th.start()
    sys.stdin.read()  # until the test closes our stdin
    stop.set()
    th.join(3)
    for s in subs:
        s.undeclare()
    with lock:
        out({"type": "summary", "state_times": state_times})
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
