"""navd watch as a fleet view: the pure model, the log form, and the in-place table on a real pty."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

from fleet_helpers import free_port, state, wait_for

from navd.config import from_dict
from navd.daemon.publisher import Publisher
from navd.fleet.router import FleetRouter
from navd.fleet.view import FleetView
from navd.fleet.zenoh_config import router_layers
from navd.model.samples import Diagnostics, Event


def test_view_rows_sorting_and_events_logged_once() -> None:
    v = FleetView()
    v.on_state("car-b", state(1.0, speed=10.0), now=100.0)
    v.on_state("car-a", state(1.0, speed=20.0), now=101.0)
    v.on_diag("car-a", Diagnostics(t=1.0, devices={"gnss": {"state": "ok", "lost": True}}), now=101.0)
    v.on_alive("car-a", True)
    v.on_alive("car-b", False)
    v.on_event("car-a", Event(t=1.0, kind="gnss.lost", detail="tunnel"), now=101.0)
    lines = v.render(103.0, sort="speed")
    assert lines[0] == "2 cars, 1 online, sorted by speed"
    assert lines[2].startswith("car-a") and " up " in lines[2] and "72.0" in lines[2] and "lost" in lines[2]
    assert lines[3].startswith("car-b") and " off " in lines[3] and "3.0" in lines[3]  # last seen 3 s ago
    assert lines[-2:] == ["latest events", "  car-a          gnss.lost: tunnel"]
    first = v.take_updates(103.0)
    assert [u["type"] for u in first] == ["presence", "presence", "state", "state", "event"]
    v.on_state("car-b", state(2.0), now=104.0)
    second = v.take_updates(104.0)
    assert [(u["type"], u["vehicle"]) for u in second] == [("state", "car-b")]  # no old events again
    assert [r["vehicle"] for r in v.records(104.0, "seen")] == ["car-a", "car-b"]


def car(vehicle: str, ep: str) -> Publisher:
    return Publisher(from_dict({"vehicle": {"id": vehicle}, "publisher": {"listen": []},
                                "zenoh": {"mode": "client", "connect": {"endpoints": [ep]}}}))


def test_watch_from_a_router_lists_offline_cars_logs_and_redraws_in_place() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = FleetRouter(router_layers([ep]))
    router.open()
    gone, live = car("car-gone", ep), car("car-live", ep)
    stop = threading.Event()
    th = None
    try:
        gone.open()
        gone.put("state", state(1.0))
        assert wait_for(lambda: router.cache.latest("state"))
        gone.close()  # went offline before the viewer started: only the router remembers it
        live.open()

        def feed() -> None:
            i = 0
            while not stop.wait(0.05):
                i += 1
                live.put("state", state(float(i), speed=5.0))
                if i % 10 == 0:
                    live.put("events", Event(t=float(i), kind="zvu.start", detail=f"stop {i}"))

        th = threading.Thread(target=feed)
        th.start()
        out = subprocess.run([sys.executable, "-m", "navd", "watch", "--connect", ep, "--duration", "2", "--json"],
                             capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        lines = [json.loads(x) for x in out.stdout.splitlines()]
        summary = lines[-1]["vehicles"]
        assert summary["car-gone"]["alive"] is False and summary["car-gone"]["state"]["t"] == 1.0
        assert summary["car-live"]["alive"] is True
        details = [u["detail"] for u in lines if u["type"] == "event"]
        assert details and len(details) == len(set(details))  # each event once
        # on a terminal: the table is redrawn in place, one row per car
        master, slave = os.openpty()
        p = subprocess.Popen([sys.executable, "-m", "navd", "watch", "--connect", ep, "--duration", "2",
                              "--interval", "0.3"], stdout=slave, stderr=subprocess.PIPE, close_fds=True)
        os.close(slave)
        screen = b""
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the pty
                break
            if not chunk:
                break
            screen += chunk
        p.wait(timeout=30)
        os.close(master)
    finally:
        stop.set()
        if th is not None:
            th.join()
        live.close()
        router.close()
    text = screen.decode(errors="replace")
    frames = text.split("\x1b[H")[1:]
    assert len(frames) >= 3, text
    last = frames[-1]
    assert "2 cars, 1 online" in last
    rows = [ln for ln in last.split("\n") if ln.startswith("car-")]
    assert len(rows) == 2 and "off" in rows[0] and " up " in rows[1]
    shown = [ln for ln in last.split("\n") if "zvu.start" in ln]
    assert shown and len(shown) == len(set(shown))
