"""The filter registry: the one list of filter names (config, CLI choices and docs read it).

:data:`FILTER_MODULES` declares every built-in filter and the module that
registers it on import (imported on first use, so listing the names costs no
numpy import; the config layer validates ``[engine] filter`` against it).  The
order is the evaluation's table order: the GNSS-only bar, the thesis'
level-road filters, then the 3-D INS.

A filter module calls ``register_filter(name, factory, params_type)`` at import
time; ``params_type`` is the frozen parameter dataclass the factory expects in
``FilterSetup.params`` (the config layer builds it, see
``navd.config.filter_params``).  A name registered at run time that is not
declared here (a plug-in, a test alias) is creatable through the API too.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from navd.estimation.base import FilterParams, FilterSetup, NavFilter

__all__ = [
    "FILTER_MODULES",
    "Registration",
    "create_filter",
    "filter_names",
    "filter_params_type",
    "register_filter",
    "unregister_filter",
]

FILTER_MODULES: dict[str, str] = {
    "baseline": "navd.estimation.filters.baseline",
    "lkf": "navd.estimation.filters.planar",
    "kpka": "navd.estimation.filters.planar",
    "ikf": "navd.estimation.filters.planar",
    "ekf": "navd.estimation.filters.planar",
    "aekf": "navd.estimation.filters.planar",
    "ukf": "navd.estimation.filters.planar_ukf",
    "pf": "navd.estimation.filters.pf",
    "ins": "navd.estimation.filters.ins",
    "ins-ukf": "navd.estimation.filters.ins",
}


@dataclass(frozen=True)
class Registration:
    """A registered filter: its factory and the parameter type it reads from ``FilterSetup.params``."""

    factory: Callable[[FilterSetup], NavFilter]
    params_type: type[FilterParams]


_REGISTRY: dict[str, Registration] = {}


def register_filter(name: str, factory: Callable[[FilterSetup], NavFilter], params_type: type[FilterParams]) -> None:
    """Register (or replace) the filter ``name``; ``factory(setup)`` reads ``setup.params`` of ``params_type``."""
    _REGISTRY[name] = Registration(factory, params_type)


def unregister_filter(name: str) -> None:
    """Remove a name registered at run time (declared names come back on next use)."""
    _REGISTRY.pop(name, None)


def filter_names() -> tuple[str, ...]:
    """Every filter name: the declared ones in table order, then names registered at run time."""
    return (*FILTER_MODULES, *(n for n in _REGISTRY if n not in FILTER_MODULES))


def _lookup(name: str) -> Registration:
    if name not in _REGISTRY:
        module = FILTER_MODULES.get(name)
        if module is not None:
            try:
                importlib.import_module(module)
            except ImportError as e:
                raise KeyError(f"filter {name!r} is not available ({e})") from None
    if name not in _REGISTRY:
        raise KeyError(f"unknown filter {name!r} (known: {', '.join(filter_names())})")
    return _REGISTRY[name]


def filter_params_type(name: str) -> type[FilterParams]:
    """The parameter dataclass filter ``name`` expects; KeyError naming the known filters if unknown."""
    return _lookup(name).params_type


def create_filter(name: str, setup: FilterSetup) -> NavFilter:
    """A new filter by name; KeyError naming the known filters if unknown."""
    return _lookup(name).factory(setup)
