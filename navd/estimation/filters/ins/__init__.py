"""3-D strapdown GNSS/INS: WGS-84 NED mechanisation + 24-state error-state filter.

Registers the filters ``ins`` (EKF) and ``ins-ukf`` (same model, covariance
propagated with sigma points) with :mod:`navd.estimation.base`.  See docs/ins.md.
"""

from __future__ import annotations

from navd.estimation.base import FilterSetup, NavFilter, register_filter
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.ukf import InsUkfFilter

__all__ = ["InsFilter", "InsParams", "InsUkfFilter"]


def _make_ins(setup: FilterSetup) -> NavFilter:
    return InsFilter(setup)


def _make_ins_ukf(setup: FilterSetup) -> NavFilter:
    return InsUkfFilter(setup)


register_filter("ins", _make_ins, InsParams)
register_filter("ins-ukf", _make_ins_ukf, InsParams)
