"""Shared bits of the fleet tests: free loopback ports, bounded waits, a NavState."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from navd.model.samples import NavState, NavStd


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: Callable[[], object], timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return bool(cond())


def state(t: float, speed: float = 2.0) -> NavState:
    return NavState(t=t, mode="navigating", filter="test", lat_deg=48.1, lon_deg=11.5, alt_m=520.0,
                    vel_enu_mps=[speed, 0.0, 0.0], speed_mps=speed, heading_deg=90.0, roll_deg=0.1,
                    pitch_deg=-0.2, distance_m=10.0, std=NavStd(position_m=1.5, velocity_mps=0.1, heading_deg=2.0))
