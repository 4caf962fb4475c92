"""The engine's modes: one Enum and one transition table.

The table is read top to bottom; the first row whose guard holds is the next
mode, from whatever mode the engine is in (a hard filter reset, say, goes from
``navigating`` straight back to ``aligning``).  The guards read one
:class:`ModeInputs` snapshot, so a mode is a function of named conditions and
nothing else.  ``Mode`` values are the strings NavState.mode carries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum


class Mode(StrEnum):
    WARMING = "warming"  # sensor warm-up or no level yet: no solution
    ALIGNING = "aligning"  # levelled and warm, waiting for GNSS admission and a heading
    NAVIGATING = "navigating"  # the filter runs with GNSS
    ZVU = "zvu"  # standstill: zero-velocity / zero-rate updates hold the state
    OUTAGE = "outage"  # no accepted GNSS for [fusion] gnss_timeout_s: dead reckoning
    DEGRADED = "degraded"  # an outage longer than [fusion] degraded_after_s


@dataclass(frozen=True, slots=True)
class ModeInputs:
    filter_running: bool
    warming: bool  # within [alignment] warmup_s of the first IMU sample
    leveled: bool
    warm_done: bool  # the warm-up detector settled (or is off)
    stationary: bool
    gnss_lost: bool  # no accepted GNSS for gnss_timeout_s
    gnss_age_s: float  # since the last accepted GNSS
    degraded_after_s: float


Guard = Callable[[ModeInputs], bool]

TRANSITIONS: tuple[tuple[Mode, Guard, str], ...] = (
    (Mode.WARMING, lambda c: not c.filter_running and (c.warming or not c.leveled or not c.warm_done),
     "no filter yet, and warming up or not levelled"),
    (Mode.ALIGNING, lambda c: not c.filter_running, "no filter yet, waiting for GNSS and a heading"),
    (Mode.ZVU, lambda c: c.stationary, "standstill"),
    (Mode.DEGRADED, lambda c: c.gnss_lost and c.gnss_age_s > c.degraded_after_s, "a long GNSS outage"),
    (Mode.OUTAGE, lambda c: c.gnss_lost, "GNSS lost"),
    (Mode.NAVIGATING, lambda c: True, "the filter runs with GNSS"),
)


def next_mode(c: ModeInputs) -> Mode:
    for mode, guard, _why in TRANSITIONS:
        if guard(c):
            return mode
    raise AssertionError("the last row always holds")  # pragma: no cover
