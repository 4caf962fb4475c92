"""Run ``ins`` through the Engine (``evaluate.run_filter``) and keep the engine's InsFilter for inspection."""

from __future__ import annotations

import numpy as np

from navd.estimation.filters.ins import filter as filter_mod
from navd.estimation.filters.ins.filter import InsFilter
from navd.study import evaluate


def run_ins(inp: evaluate.Inputs) -> tuple[InsFilter, evaluate.FilterResult]:
    """The filter the engine built (the last InsFilter made: the first only checked the name) and the result."""
    created: list[InsFilter] = []
    real_init = filter_mod.InsFilter.__init__

    def spy(self: InsFilter, *args: object, **kw: object) -> None:
        real_init(self, *args, **kw)  # type: ignore[arg-type]
        created.append(self)

    filter_mod.InsFilter.__init__ = spy  # type: ignore[method-assign]
    try:
        r = evaluate.run_filter("ins", inp, [])
    finally:
        filter_mod.InsFilter.__init__ = real_init  # type: ignore[method-assign]
    assert r.error is None and r.main is not None and np.all(np.isfinite(r.main.en_m))
    return created[-1], r
