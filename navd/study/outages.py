"""Planning of simulated GPS outages for `navd evaluate`.

Two families of windows:

* ``kf-gins``: the KF-GINS paper's method (Niu et al. 2025): outages every
  180 s once the filter has converged, and the same again with the starts
  shifted by 60 s and 120 s to get more outages.  The union of the three
  shifts is one start every 60 s from the convergence time to the end of the
  drive.
* ``sliding``: the thesis' sliding starts (seed-brief section 7, Table 6.2):
  outages starting 5, 6, 10, 15, 20 and 21 s into the drive, to show how the
  time the filter had GNSS before the outage matters.

Both are counted from the *navigation start*: the first time the filters can
navigate.  Without a magnetometer the heading comes from the GNSS course, so
that is the first time the reference speed exceeds the engine's
``[alignment] heading_min_speed_mps``; at standstill the heading is
unobservable and an outage there would test the alignment, not the filters.

Times here are seconds on the navd timeline; ``rel_s`` helpers convert to
seconds since the start of the recording, which is what users type and read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

KFGINS_PERIOD_S = 180.0
KFGINS_SHIFTS_S = (0.0, 60.0, 120.0)
THESIS_SLIDING_OFFSETS_S = (5.0, 6.0, 10.0, 15.0, 20.0, 21.0)
DEFAULT_LENGTHS_S = (10.0, 30.0, 60.0)
DEFAULT_CONVERGENCE_S = 60.0  # GNSS-aided driving before the first outage
MOVING_SPEED_MPS = 1.0


@dataclass(frozen=True, order=True)
class Outage:
    """One simulated GNSS outage [start_s, end_s] on the navd timeline."""

    start_s: float
    end_s: float
    group: str = "kf-gins"  # "kf-gins" | "sliding" | "custom"

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s

    def contains(self, t_s: float) -> bool:
        return self.start_s <= t_s <= self.end_s


def motion_span(t_s: np.ndarray, speed_mps: np.ndarray, threshold_mps: float = MOVING_SPEED_MPS) -> tuple[float, float] | None:
    """First and last time the reference speed exceeds ``threshold_mps`` (None if it never does)."""
    t_s = np.asarray(t_s, dtype=float)
    moving = np.asarray(speed_mps, dtype=float) > threshold_mps
    if not moving.any():
        return None
    idx = np.flatnonzero(moving)
    return float(t_s[idx[0]]), float(t_s[idx[-1]])


def kfgins_starts(
    t_converged_s: float,
    t_end_s: float,
    length_s: float,
    period_s: float = KFGINS_PERIOD_S,
    shifts_s: Sequence[float] = KFGINS_SHIFTS_S,
) -> list[float]:
    """Outage starts of the KF-GINS method: every ``period_s`` from convergence, for each shift."""
    starts: set[float] = set()
    for shift in shifts_s:
        s = t_converged_s + shift
        while s + length_s <= t_end_s + 1e-9:
            starts.add(round(s, 6))
            s += period_s
    return sorted(starts)


def plan(
    t_start_s: float,
    t_end_s: float,
    nav_start_s: float | None,
    lengths_s: Sequence[float] = DEFAULT_LENGTHS_S,
    starts_rel_s: Sequence[float] | None = None,
    convergence_s: float = DEFAULT_CONVERGENCE_S,
    sliding: bool = True,
) -> list[Outage]:
    """The outage set for one recording.

    ``t_start_s``/``t_end_s``: span with reference and GNSS (navd timeline).
    ``nav_start_s``: navigation start (None: ``t_start_s``).  ``starts_rel_s``: explicit
    starts in seconds since ``t_start_s`` (then no automatic windows); windows
    that do not fit before ``t_end_s`` are dropped.  Automatic mode: the
    KF-GINS windows for every length, the first start ``convergence_s`` after
    the navigation start rounded up to a whole 10 s of recording time, plus
    (``sliding``) the thesis' sliding starts with the longest length.
    """
    if any(length <= 0 for length in lengths_s):
        raise ValueError("outage lengths must be > 0 s")
    out: set[Outage] = set()
    if starts_rel_s is not None:
        for rel in starts_rel_s:
            for length in lengths_s:
                s = t_start_s + rel
                if s >= t_start_s and s + length <= t_end_s + 1e-9:
                    out.add(Outage(s, s + length, "custom"))
        return sorted(out)
    nav_start = nav_start_s if nav_start_s is not None else t_start_s
    conv_rel = math.ceil((nav_start + convergence_s - t_start_s) / 10.0 - 1e-9) * 10.0
    for length in lengths_s:
        for s in kfgins_starts(t_start_s + conv_rel, t_end_s, length):
            out.add(Outage(s, s + length, "kf-gins"))
    if sliding and lengths_s:
        length = max(lengths_s)
        for off in THESIS_SLIDING_OFFSETS_S:
            s = nav_start + off
            if s + length <= t_end_s + 1e-9:
                out.add(Outage(s, s + length, "sliding"))
    return sorted(out)


def parse_starts(text: str) -> list[float] | None:
    """``auto`` -> None, else comma-separated seconds since the recording start."""
    text = text.strip()
    if text == "auto":
        return None
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--outage-starts: expected 'auto' or seconds like 120,180 (got {text!r})") from None
    if not vals or any(not math.isfinite(v) or v < 0 for v in vals):
        raise ValueError(f"--outage-starts: expected 'auto' or non-negative seconds (got {text!r})")
    return vals


def masked(t_s: float, outages: Sequence[Outage]) -> bool:
    """True if a GNSS fix at ``t_s`` falls in one of the outages."""
    return any(o.contains(t_s) for o in outages)
