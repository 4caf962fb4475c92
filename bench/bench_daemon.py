"""Benchmark: the daemon on the emulated devices at 100 Hz IMU, recording and publishing.

    .venv/bin/python bench/bench_daemon.py --minutes 10

The emulators (IMU + NMEA over ptys, playing the bundled drive) run in this
process; ``navd run`` runs in its own process, so the figures are the daemon's
alone.  It publishes every IMU sample (``[publisher] publish_imu = true``) and
records everything.  Printed:

* CPU % of one core of the daemon process (utime+stime over wall time, after a
  10 s warm-up), and its resident memory (VmRSS) at the end;
* IMU-sample-to-Zenoh-publish latency p50/p99: measured inside the daemon from
  the moment the driver hands the sample over (arrival of its bytes) to the
  return of ``put`` (Diagnostics ``engine.publisher.imu_latency``, read with a
  Zenoh query), and end to end from that arrival to a separate subscriber
  process's callback (same host monotonic clock).

Goals (issue 4): p99 < 2 ms, CPU < 10 % of one core here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def family(pid: int) -> list[int]:
    """The daemon and its child processes (the event detector)."""
    out = [pid]
    with contextlib.suppress(OSError):
        out += [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return out


def cpu_family_s(pid: int) -> float:
    return sum(cpu_s(p) for p in family(pid))


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def pct(v: list[float], q: float) -> float:
    s = sorted(v)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="run length (default 10; the reported figure)")
    ap.add_argument("--rate", type=float, default=100.0, help="IMU rate [Hz]")
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--no-events", action="store_true", help="without the live vehicle-event detector")
    ap.add_argument("--profile", metavar="OUT.prof",
                    help="run the daemon under cProfile (its main thread: asyncio loop, drivers, engine) and "
                         "print its top functions; the CPU figure then includes the profiler's overhead")
    a = ap.parse_args()

    import zenoh

    from emulators import motionnode as emulator
    from emulators import nmea as nmea_emulator
    from navd.data import bundled_drive_path
    from navd.recording.reader import open_recording

    drive = bundled_drive_path()
    stored = open_recording(drive).config_dict() or {}
    tmp = Path(tempfile.mkdtemp(prefix="navd-bench-"))
    imu = emulator.Emulator(f"mcap:{drive}", rate_hz=a.rate, protocol="sdk", link=tmp / "imu", autostart=False)
    gnss = nmea_emulator.Emulator(source=drive, link=tmp / "gnss", start_at_s=2.6)
    imu_url, gnss_url = str(imu.start()), gnss.start()
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cfg = tmp / "navd.toml"
    mount = stored.get("imu", {}).get("mounting_rpy_deg", [0.0, 0.0, 0.0])
    lever = stored.get("gnss", {}).get("antenna_lever_arm_m", [0.0, 0.0, 0.0])
    cfg.write_text(
        f'[vehicle]\nid = "bench"\n'
        f'[imu]\nurl = "{imu_url}"\nprotocol = "sdk"\nrate_hz = {a.rate}\nmounting_rpy_deg = {json.dumps(mount)}\n'
        f'[gnss]\nurl = "{gnss_url}"\nantenna_lever_arm_m = {json.dumps(lever)}\n'
        f'[recording]\nenabled = {"false" if a.no_record else "true"}\ndir = "{tmp / "rec"}"\n'
        f'[publisher]\nlisten = ["{ep}"]\npublish_imu = true\n'
        f'[events]\nenabled = {"false" if a.no_events else "true"}\n'
        f'[calibration]\nstate_dir = "{tmp / "state"}"\n'  # its own saved calibration, not ~/.local/state/navd
    )
    log = (tmp / "daemon.log").open("wb")  # noqa: SIM115 (closed once the daemon has exited)
    prof = ["-m", "cProfile", "-o", a.profile] if a.profile else []
    d = subprocess.Popen([sys.executable, *prof, "-m", "navd", "run", "--config", str(cfg)], stderr=log)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = None
    for _ in range(100):
        try:
            session = zenoh.open(conf)
            break
        except Exception:
            time.sleep(0.1)
    assert session is not None, "daemon did not come up"
    lat_e2e: list[float] = []
    lock = threading.Lock()
    diag: dict[str, object] = {}

    def on_imu(s: zenoh.Sample) -> None:
        now = time.monotonic()
        t = json.loads(s.payload.to_bytes())["t"]
        with lock:
            lat_e2e.append(now - t)

    sub = session.declare_subscriber("navd/bench/imu", on_imu)
    try:
        time.sleep(10.0)  # warm-up: imports, alignment
        with lock:
            lat_e2e.clear()
        c0, w0 = cpu_s(d.pid), time.monotonic()
        f0 = cpu_family_s(d.pid)
        end = w0 + a.minutes * 60.0
        while time.monotonic() < end:
            time.sleep(min(5.0, max(0.0, end - time.monotonic())))
        c1, w1 = cpu_s(d.pid), time.monotonic()
        f1 = cpu_family_s(d.pid)
        rss = rss_mb(d.pid)
        rss_children = [rss_mb(p) for p in family(d.pid)[1:]]
        for r in session.get("navd/bench/diagnostics", timeout=2.0):
            if r.ok:
                diag = json.loads(r.ok.payload.to_bytes())
    finally:
        sub.undeclare()
        session.close()
        d.terminate()
        d.wait(10)
        log.close()
        imu.stop()
        gnss.stop()
    print(f"  daemon log         : {tmp / 'daemon.log'}")
    eng = diag.get("engine") or {}
    assert isinstance(eng, dict)
    internal = (eng.get("publisher") or {}).get("imu_latency", {})
    with lock:
        e2e = list(lat_e2e)
    print(f"navd daemon benchmark: {a.minutes:g} min at {a.rate:g} Hz IMU, recording {'off' if a.no_record else 'on'}, "
          f"publishing every IMU sample, event detector {'off' if a.no_events else 'on'}")
    print(f"  CPU                : {100.0 * (c1 - c0) / (w1 - w0):.1f} % of one core (goal < 10 %); "
          f"with the event-detector child process: {100.0 * (f1 - f0) / (w1 - w0):.1f} %")
    print(f"  RSS after run      : {rss:.0f} MB" + (f" (+ child {', '.join(f'{r:.0f}' for r in rss_children)} MB)"
                                                    if rss_children else ""))
    print(f"  IMU arrival -> put : p50 {internal.get('p50_us', float('nan')):.0f} us, "
          f"p99 {internal.get('p99_us', float('nan')):.0f} us, max {internal.get('max_us', float('nan')):.0f} us "
          f"(n={internal.get('n', 0)}; goal p99 < 2000 us)")
    print(f"  sample t -> remote subscriber callback: p50 {pct(e2e, 0.5) * 1e6:.0f} us, "
          f"p99 {pct(e2e, 0.99) * 1e6:.0f} us (n={len(e2e)}; includes the serial transport and the decoder's "
          "plausibility look-ahead of 2 samples)")
    hub = (eng.get("hub") or {}).get("subscribers", {})
    if a.profile:
        import pstats

        print(f"  profile of the daemon's main thread ({a.profile}), top 25 by own time:")
        pstats.Stats(a.profile, stream=sys.stdout).sort_stats("tottime").print_stats(25)
    if not e2e or not internal.get("n"):  # a figure of an idle daemon is no figure: say so and fail
        print(f"  FAILED: the daemon published no IMU sample; see {tmp / 'daemon.log'}")
        return 1
    drops = {k: v.get("dropped") for k, v in hub.items()} if isinstance(hub, dict) else {}
    loops = eng.get("loops", {})
    print(f"  queue drops        : {drops}; loop overruns: "
          f"{ {k: v.get('overruns') for k, v in loops.items()} if isinstance(loops, dict) else loops}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
