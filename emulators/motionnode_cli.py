"""Command line of the MotionNode emulator: ``python -m emulators.motionnode --help``."""

from __future__ import annotations

import argparse
import sys
import time

from emulators.byte_faults import Faults
from emulators.motionnode import PROTOCOLS, Emulator
from firmware_interface import sdk


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m emulators.motionnode",
        description="Software MotionNode IMU: streams samples over a pty (stable symlink) or TCP "
        "(Motion Service ports) in the Motion SDK stream or the legacy direct-serial format, with fault injection.",
        epilog="Example: python -m emulators.motionnode --source drive --rate 100 --link /tmp/motionnode "
        "--flip 0.01   then read it with   navd / pyserial at /tmp/motionnode.",
    )
    p.add_argument("--source", default="static", help="drive (bundled real drive /imu), static (generated, thesis noise), "
                   "csv:PATH (drive CSV or neutral imu.csv), mcap:PATH  [static]")
    p.add_argument("--rate", type=float, default=100.0, help="sample rate in Hz, 50..1000 typical [100]")
    p.add_argument("--protocol", choices=PROTOCOLS, default="sdk", help="wire format [sdk]")
    p.add_argument("--format", dest="fmt", choices=sdk.FORMATS, default="sensor", help="SDK service format [sensor]")
    p.add_argument("--transport", choices=("pty", "tcp"), default="pty", help="pty or tcp (Motion Service) [pty]")
    p.add_argument("--link", help="stable path of the pty (symlink) [a temp dir]/motionnode")
    p.add_argument("--host", default="127.0.0.1", help="TCP bind address [127.0.0.1]")
    p.add_argument("--port", type=int, help="TCP port of the format (default: vendor port, e.g. 32078 sensor; 0 = any)")
    p.add_argument("--console-port", type=int, default=None, help="TCP Lua console port (vendor: 32075; default off)")
    p.add_argument("--gselect", type=int, default=8, choices=(2, 8), help="accelerometer range +/- g [8]")
    p.add_argument("--legacy-version", type=int, default=10, help="legacy firmware version: <6 15-byte, 6-9 16-byte, "
                   ">=10 21-byte packets [10]")
    p.add_argument("--legacy-inferred-channels", action="store_true",
                   help="legacy-serial: also fill magnetometer and gyro counts in the INFERRED layout "
                   "(without it only the documented accelerometer counts are sent)")
    p.add_argument("--autostart", action="store_true", help="legacy-serial: stream without waiting for the start command")
    p.add_argument("--flip", type=float, default=0.0, help="probability per byte of a flipped (replaced) byte")
    p.add_argument("--drop", type=float, default=0.0, help="probability per byte of a dropped byte")
    p.add_argument("--garbage", type=float, default=0.0, help="probability per frame of a garbage burst before it")
    p.add_argument("--garbage-max", type=int, default=64, help="longest garbage burst in bytes [64]")
    p.add_argument("--stall-every", type=float, default=0.0, help="stall every S seconds (0: never)")
    p.add_argument("--stall-s", type=float, default=0.5, help="stall length in seconds [0.5]")
    p.add_argument("--unplug-every", type=float, default=0.0, help="unplug every S seconds (0: never)")
    p.add_argument("--unplug-s", type=float, default=1.0, help="how long it stays unplugged [1.0]")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: run until Ctrl-C)")
    p.add_argument("--seed", type=int, default=1, help="seed for the generated source and the faults [1]")
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    try:
        emu = Emulator(
            a.source, a.rate, a.protocol,
            Faults(a.flip, a.drop, a.garbage, a.garbage_max, seed=a.seed),
            fmt=a.fmt, transport=a.transport, link=a.link, host=a.host, port=a.port, console_port=a.console_port,
            gselect=a.gselect, legacy_version=a.legacy_version, legacy_inferred_channels=a.legacy_inferred_channels,
            autostart=True if a.autostart else None, seed=a.seed,
        )
        url = emu.start()
    except (ValueError, OSError) as e:
        print(f"emulator: {e}", file=sys.stderr)
        return 2
    print(f"MotionNode emulator ({a.protocol}/{a.fmt}, {a.rate:g} Hz, source {emu.source.name}) at {url}", flush=True)
    if emu.console_port:
        print(f"console (Lua) at socket://{a.host}:{emu.console_port}", flush=True)
    t_start = time.monotonic()
    next_stall = t_start + a.stall_every if a.stall_every else float("inf")
    next_unplug = t_start + a.unplug_every if a.unplug_every else float("inf")
    replug_at = float("inf")
    try:
        while not a.duration or time.monotonic() - t_start < a.duration:
            now = time.monotonic()
            if now >= next_stall:
                emu.stall(a.stall_s)
                next_stall += a.stall_every
            if now >= next_unplug:
                emu.unplug()
                print("unplugged", flush=True)
                replug_at = now + a.unplug_s
                next_unplug += a.unplug_every
            if now >= replug_at:
                emu.replug()
                print("replugged", flush=True)
                replug_at = float("inf")
            time.sleep(0.02)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    print(" ".join(f"{k}={v}" for k, v in emu.stats().items()), flush=True)
    return 0
