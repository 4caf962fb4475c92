"""A faster ``__init__`` for frozen, slotted dataclasses (the messages made for every sample).

The ``__init__`` that ``dataclass(frozen=True)`` writes sets each field with
``object.__setattr__(self, name, value)`` (the class's own ``__setattr__`` refuses);
calling the slot's member descriptor (``Cls.field.__set__``) does the same store in
about a third of the time.  :func:`fast_frozen_init` rewrites the method with those
calls: the same parameters, defaults and default factories, the same values stored,
``__post_init__`` still called.  The class stays frozen (assignment still raises
``FrozenInstanceError``); ``tests/test_schema_messages.py`` checks the two constructions agree.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_HAS_FACTORY = object()  # the default of a field with a default_factory (as dataclasses does it)


def fast_frozen_init(cls: type[T]) -> type[T]:
    """Class decorator (below ``@dataclass(frozen=True, slots=True)``): the faster ``__init__``."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__}: fast_frozen_init is for frozen, slotted dataclasses")
    fields = [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    if any(f._field_type is not dataclasses._FIELD or f.kw_only for f in fields):  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__name__}: InitVar / ClassVar / keyword-only fields are not supported")
    ns: dict[str, Any] = {"_HAS_FACTORY": _HAS_FACTORY}
    args, body = [], []
    for f in fields:
        setter = f"_set_{f.name}"
        ns[setter] = getattr(cls, f.name).__set__
        if f.default is not dataclasses.MISSING:
            ns[f"_dflt_{f.name}"] = f.default
            args.append(f"{f.name}=_dflt_{f.name}")
            body.append(f"    {setter}(self, {f.name})")
        elif f.default_factory is not dataclasses.MISSING:
            ns[f"_fact_{f.name}"] = f.default_factory
            args.append(f"{f.name}=_HAS_FACTORY")
            body.append(f"    {setter}(self, _fact_{f.name}() if {f.name} is _HAS_FACTORY else {f.name})")
        else:
            args.append(f.name)
            body.append(f"    {setter}(self, {f.name})")
    # fields with init=False and a default are set as dataclasses' own __init__ sets them
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.init:
            continue
        setter = f"_set_{f.name}"
        ns[setter] = getattr(cls, f.name).__set__
        if f.default is not dataclasses.MISSING:
            ns[f"_dflt_{f.name}"] = f.default
            body.append(f"    {setter}(self, _dflt_{f.name})")
        elif f.default_factory is not dataclasses.MISSING:
            ns[f"_fact_{f.name}"] = f.default_factory
            body.append(f"    {setter}(self, _fact_{f.name}())")
    if hasattr(cls, "__post_init__"):
        body.append("    self.__post_init__()")
    src = f"def __init__(self, {', '.join(args)}):\n" + ("\n".join(body) or "    pass") + "\n"
    exec(src, ns)  # noqa: S102 - generated from the field names only, as dataclasses does
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls._dataclass_init = cls.__init__  # type: ignore[attr-defined]  # the reference (tests)
    cls.__init__ = init  # type: ignore[method-assign]
    return cls
