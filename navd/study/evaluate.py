"""The GPS-outage study: run filters on a recording with GNSS masked, score them against /reference.

How a filter is driven (the same Engine the daemon runs):

1. The recording's /imu, /gnss/fix and /odometry/wheel samples are sorted by
   sample time and pushed into ``Engine(config, filter)``; after every
   ``step_s`` of sensor time (0.02 s) the engine is advanced to that time.
2. The *main run* sees all GNSS.  Just before each outage starts (at the last
   step boundary before the outage start) the main engine is deep-copied and
   the copy continues alone with the fixes inside [start, end] removed, until
   the outage ends.  Every outage is therefore scored alone, after exactly the
   GNSS history a fresh run with only that outage would have had: because the
   engine is deterministic, the copy's outputs are bit-identical to such a
   fresh run (the test suite checks this), at a fraction of the cost.  The
   main run over the same window gives the "with GNSS" figures.
3. NavStates are converted to local ENU about the first reference sample and
   scored with :mod:`navd.analysis.metrics`.

Filters run in separate processes (``jobs``); every filter's result depends
only on its inputs, so the numbers do not depend on ``jobs``.

Modules: :mod:`navd.study.study_inputs` (reading a recording, the outage plan),
:mod:`navd.study.study_runs` (driving the Engine, forking, processes) and
:mod:`navd.study.study_tables` (tables, goals, JSON).  This module is their
one public surface.
"""

from __future__ import annotations

from navd.study.study_inputs import Inputs, load_inputs, navigation_start, plan_for, reference_track
from navd.study.study_runs import (
    MAIN_TAIL_S,
    NOT_NAVIGATING,
    STEP_S,
    Case,
    EngineFactory,
    FilterResult,
    ProgressBar,
    ProgressFn,
    SolutionArrays,
    Study,
    run_filter,
    run_study,
)
from navd.study.study_tables import (
    format_plan,
    format_tables,
    goals_check,
    group_title,
    headline_rows,
    summary_rows,
    to_json,
)

__all__ = [
    "MAIN_TAIL_S", "NOT_NAVIGATING", "STEP_S", "Case", "EngineFactory", "FilterResult", "Inputs", "ProgressBar",
    "ProgressFn", "SolutionArrays", "Study", "format_plan", "format_tables", "goals_check", "group_title",
    "headline_rows", "load_inputs", "navigation_start", "plan_for", "reference_track", "run_filter", "run_study",
    "summary_rows", "to_json",
]
