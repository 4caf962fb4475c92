"""One definition per message type: JSON Schema, JSON encoding and validation.

A message type is a frozen dataclass whose fields carry metadata made with
:func:`spec` (unit, bounds, allowed values, fixed length, description).  From
that single definition this module derives

* ``json_schema(cls)``: the JSON Schema (draft 2020-12) stored in MCAP and
  sent as the Zenoh schema name,
* ``to_dict`` / ``encode``: the JSON payload (NaN/inf are never written),
* ``from_dict`` / ``decode``: parsing with validation; a bad value raises
  :class:`ValidationError` naming the field and what was allowed.

Supported field types: ``float``, ``int``, ``str``, ``bool``, ``list[float]``
(optionally fixed length), ``list[int]``, ``dict[str, Any]`` (free-form
object), nested message dataclasses, and ``X | None`` of each.
"""

from __future__ import annotations

import dataclasses
import json
import json.encoder
import math
import types
import typing
from typing import Any, TypeVar, Union, get_args, get_origin

T = TypeVar("T")

_SCHEMA_NAME_ATTR = "__navd_schema_name__"


class ValidationError(ValueError):
    """A message failed validation; the text names the field and the rule."""


def spec(
    *,
    doc: str,
    unit: str | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    length: int | None = None,
    choices: tuple[str, ...] | None = None,
    default: Any = dataclasses.MISSING,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """Declare a message field with its documentation and constraints."""
    meta = {
        "doc": doc,
        "unit": unit,
        "minimum": minimum,
        "maximum": maximum,
        "length": length,
        "choices": choices,
    }
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def message(name: str) -> Any:
    """Class decorator: register the schema name (e.g. ``navd.ImuSample``)."""

    def wrap(cls: type[T]) -> type[T]:
        setattr(cls, _SCHEMA_NAME_ATTR, name)
        return cls

    return wrap


def schema_name(cls_or_obj: Any) -> str:
    cls = cls_or_obj if isinstance(cls_or_obj, type) else type(cls_or_obj)
    name = getattr(cls, _SCHEMA_NAME_ATTR, None)
    if name is None:
        raise TypeError(f"{cls.__name__} is not a navd message type")
    return str(name)


# --------------------------------------------------------------------------- types


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
        raise TypeError(f"unsupported union {tp}")
    return tp, False


_hints_cache: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    h = _hints_cache.get(cls)
    if h is None:
        h = typing.get_type_hints(cls)
        _hints_cache[cls] = h
    return h


def _field_schema(tp: Any, meta: dict[str, Any]) -> dict[str, Any]:
    base, optional = _unwrap_optional(tp)
    out: dict[str, Any]
    origin = get_origin(base)
    if base is float:
        out = {"type": "number"}
    elif base is bool:
        out = {"type": "boolean"}
    elif base is int:
        out = {"type": "integer"}
    elif base is str:
        out = {"type": "string"}
        if meta.get("choices"):
            out["enum"] = list(meta["choices"])
    elif origin is list:
        (item,) = get_args(base)
        item_type = {int: "integer", str: "string"}.get(item, "number")
        out = {"type": "array", "items": {"type": item_type}}
        if meta.get("length") is not None:
            out["minItems"] = out["maxItems"] = meta["length"]
    elif origin is dict:
        out = {"type": "object"}
    elif isinstance(base, type) and dataclasses.is_dataclass(base):
        out = json_schema(base, top=False)
    else:
        raise TypeError(f"unsupported field type {base}")
    if meta.get("minimum") is not None:
        out["minimum"] = meta["minimum"]
    if meta.get("maximum") is not None:
        out["maximum"] = meta["maximum"]
    desc = meta.get("doc", "")
    if meta.get("unit"):
        desc = f"{desc} [{meta['unit']}]"
    if desc:
        out["description"] = desc
    if optional:
        t = out.get("type")
        if isinstance(t, str):
            out["type"] = [t, "null"]
        if "enum" in out:
            out["enum"] = [*out["enum"], None]
    return out


def json_schema(cls: type, top: bool = True) -> dict[str, Any]:
    """The JSON Schema of a message type, derived from its dataclass fields."""
    hints = _hints(cls)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):
        props[f.name] = _field_schema(hints[f.name], dict(f.metadata))
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    out: dict[str, Any] = {
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": False,
    }
    if cls.__doc__:
        out["description"] = " ".join(cls.__doc__.split())
    if top:
        out = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": schema_name(cls),
            **out,
        }
    return out


def schema_bytes(cls: type) -> bytes:
    return json.dumps(json_schema(cls), separators=(",", ":"), sort_keys=True).encode()


# ------------------------------------------------------------------- validation


def _check_number(name: str, v: Any, meta: dict[str, Any], integer: bool) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValidationError(f"{name}: expected a number, got {v!r}")
    if integer:
        if isinstance(v, float):
            if not v.is_integer():
                raise ValidationError(f"{name}: expected an integer, got {v!r}")
            v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise ValidationError(f"{name}: must be finite, got {v!r}")
    lo, hi = meta.get("minimum"), meta.get("maximum")
    if lo is not None and v < lo:
        raise ValidationError(f"{name}: {v!r} is below the minimum {lo}")
    if hi is not None and v > hi:
        raise ValidationError(f"{name}: {v!r} is above the maximum {hi}")
    return v


_type_cache: dict[Any, tuple[Any, bool, Any, Any]] = {}


def _type_info(tp: Any) -> tuple[Any, bool, Any, Any]:
    """(base type, optional, origin, list item type), memoised: typing introspection is slow."""
    info = _type_cache.get(tp)
    if info is None:
        base, optional = _unwrap_optional(tp)
        origin = get_origin(base)
        item = get_args(base)[0] if origin is list else None
        info = (base, optional, origin, item)
        _type_cache[tp] = info
    return info


def _parse_value(name: str, tp: Any, meta: dict[str, Any], v: Any) -> Any:
    base, optional, origin, item = _type_info(tp)
    if v is None:
        if optional:
            return None
        raise ValidationError(f"{name}: required, got null")
    if base is float:
        return _check_number(name, v, meta, integer=False)
    if base is int:
        return _check_number(name, v, meta, integer=True)
    if base is bool:
        if not isinstance(v, bool):
            raise ValidationError(f"{name}: expected true/false, got {v!r}")
        return v
    if base is str:
        if not isinstance(v, str):
            raise ValidationError(f"{name}: expected a string, got {v!r}")
        choices = meta.get("choices")
        if choices and v not in choices:
            raise ValidationError(f"{name}: {v!r} is not one of {', '.join(choices)}")
        return v
    if origin is list:
        if isinstance(v, tuple):
            v = list(v)
        if hasattr(v, "tolist"):
            v = v.tolist()
        if not isinstance(v, list):
            raise ValidationError(f"{name}: expected a list, got {v!r}")
        n = meta.get("length")
        if n is not None and len(v) != n:
            raise ValidationError(f"{name}: expected {n} values, got {len(v)}")
        if item is str:
            for i, x in enumerate(v):
                if not isinstance(x, str):
                    raise ValidationError(f"{name}[{i}]: expected a string, got {x!r}")
            return list(v)
        item_meta = {"minimum": meta.get("minimum"), "maximum": meta.get("maximum")}
        return [
            _check_number(f"{name}[{i}]", x, item_meta, integer=item is int) for i, x in enumerate(v)
        ]
    if origin is dict:
        if not isinstance(v, dict):
            raise ValidationError(f"{name}: expected an object, got {v!r}")
        return dict(v)
    if isinstance(base, type) and dataclasses.is_dataclass(base):
        if isinstance(v, base):
            return v
        if not isinstance(v, dict):
            raise ValidationError(f"{name}: expected an object, got {v!r}")
        return _from_dict(base, v, prefix=f"{name}.")  # type: ignore[arg-type]
    raise TypeError(f"unsupported field type {base}")


_FieldInfo = tuple[str, Any, dict[str, Any], bool]
_fields_cache: dict[type, tuple[list[_FieldInfo], frozenset[str]]] = {}


def _field_infos(cls: type) -> tuple[list[_FieldInfo], frozenset[str]]:
    """(name, type, metadata, required) per field, computed once per class (reads are hot)."""
    cached = _fields_cache.get(cls)
    if cached is None:
        hints = _hints(cls)
        infos = [
            (
                f.name,
                hints[f.name],
                dict(f.metadata),
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
            )
            for f in dataclasses.fields(cls)
        ]
        cached = (infos, frozenset(i[0] for i in infos))
        _fields_cache[cls] = cached
    return cached


def _from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    if not isinstance(data, dict):
        raise ValidationError(f"{prefix or schema_name(cls)}: expected an object")
    infos, names = _field_infos(cls)
    if not names.issuperset(data):
        unknown = sorted(set(data) - names)
        raise ValidationError(f"{prefix}{unknown[0]}: unknown field")
    kwargs: dict[str, Any] = {}
    for fname, tp, meta, required in infos:
        if fname not in data:
            if required:
                raise ValidationError(f"{prefix}{fname}: required field missing")
            continue
        kwargs[fname] = _parse_value(prefix + fname, tp, meta, data[fname])
    return cls(**kwargs)


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build and validate a message from a JSON-like dict."""
    return _from_dict(cls, data)


def validate(obj: Any) -> None:
    """Validate a constructed message (raises ValidationError)."""
    from_dict(type(obj), to_dict(obj))


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}  # per message type, looked up once (a hot path: every write)
_SCALARS = (float, int, str, bool, type(None))


def _field_names(cls: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


def _plain(v: Any) -> Any:
    t = type(v)
    if t in _SCALARS:  # exact types first: most values of a message
        return v
    if t is list or t is tuple:
        for x in v:  # (a loop, not all(genexpr): most lists are three floats)
            if type(x) is not float:
                return [_plain(x) for x in v]
        return list(v)
    if t in _FIELD_NAMES or (dataclasses.is_dataclass(v) and not isinstance(v, type)):
        return to_dict(v)
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return v.tolist()
    return v


def to_dict(obj: Any) -> dict[str, Any]:
    """The message as a JSON-ready dict (nested messages become dicts)."""
    return {n: _plain(getattr(obj, n)) for n in _field_names(type(obj))}


# ---------------------------------------------------------------- fast encoding
#
# encode() runs for every recorded and published message (~300/s in the daemon).  Two costs of the
# generic path are avoided, with the same bytes (tests/test_schema_encode.py proves it):
# * json.dumps(..., separators=..., allow_nan=False) builds a JSONEncoder and its C encoder per call;
#   here one C encoder with exactly those settings is made once (no circular-reference bookkeeping:
#   a cyclic value recursed forever in _plain already, before json.dumps saw it);
# * to_dict's per-field _plain() calls: a function generated per message type takes each field as
#   it is when its type is already what json writes the same way (exact float/int/str/bool/None,
#   a list or dict of those, a nested message of the exact declared type) and falls back to
#   _plain() otherwise (numpy values, tuples, nested containers).  Nothing is copied: the dict is
#   only encoded, never handed out.

_c_make_encoder: Any = getattr(json.encoder, "c_make_encoder", None)
if _c_make_encoder is not None:
    _c_encoder: Any = _c_make_encoder(
        None, json.JSONEncoder().default, json.encoder.encode_basestring_ascii, None, ":", ",", False, False, False)
else:  # pragma: no cover - CPython always has the C accelerator
    _c_encoder = None
_SCALAR_SET = frozenset(_SCALARS)


def dumps_compact(obj: Any) -> bytes:
    """``json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()``, without building an
    encoder per call (ValueError on NaN/inf, TypeError on a value JSON cannot hold, as json.dumps)."""
    if _c_encoder is None or type(obj) is not dict:  # pragma: no cover - the C path covers dicts
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    return "".join(_c_encoder(obj, 0)).encode()


def _plain_list(v: Any) -> Any:
    return v if type(v) is list and _SCALAR_SET.issuperset(map(type, v)) else _plain(v)


def _plain_dict(v: Any) -> Any:
    return v if type(v) is dict and _SCALAR_SET.issuperset(map(type, v.values())) else _plain(v)


_ENCODE_DICT: dict[type, Any] = {}


def _encode_dict_fn(cls: type) -> Any:
    """The generated ``obj -> JSON-ready dict`` of one message type (memoised)."""
    fn = _ENCODE_DICT.get(cls)
    if fn is not None:
        return fn
    hints = _hints(cls)
    env: dict[str, Any] = {"_S": _SCALAR_SET, "_P": _plain, "_L": _plain_list, "_D": _plain_dict,
                           "_N": _nested_dict}
    lines = ["def _to_json_dict(o):"]
    items = []
    for k, f in enumerate(dataclasses.fields(cls)):
        base, _optional, origin, _item = _type_info(hints[f.name])
        v = f"_v{k}"
        lines.append(f"    {v} = o.{f.name}")
        if base in (float, int, str, bool):
            expr = f"{v} if {v}.__class__ in _S else _P({v})"
        elif origin is list:
            expr = f"_L({v})"
        elif origin is dict:
            expr = f"_D({v})"
        elif isinstance(base, type) and dataclasses.is_dataclass(base):
            env[f"_T{k}"] = base
            expr = f"_N({v}) if {v}.__class__ is _T{k} else _P({v})"
        else:
            expr = f"_P({v})"
        items.append(f"{f.name!r}: {expr}")
    lines.append("    return {" + ", ".join(items) + "}")
    exec("\n".join(lines), env)  # noqa: S102 - code made here from the dataclass's own field names
    fn = env["_to_json_dict"]
    _ENCODE_DICT[cls] = fn
    return fn


def _nested_dict(v: Any) -> Any:
    return _encode_dict_fn(type(v))(v)


def encode(obj: Any) -> bytes:
    """Compact JSON bytes; NaN or infinity is refused (it is not JSON).

    The same bytes as ``json.dumps(to_dict(obj), separators=(",", ":"), allow_nan=False).encode()``.
    """
    cls = type(obj)
    fn = _ENCODE_DICT.get(cls)
    if fn is None:
        if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
            return json.dumps(to_dict(obj), separators=(",", ":"), allow_nan=False).encode()
        fn = _encode_dict_fn(cls)
    return dumps_compact(fn(obj))


def decode(cls: type[T], data: bytes | str) -> T:
    """Parse JSON bytes into a validated message."""
    try:
        raw = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValidationError(f"{schema_name(cls)}: not JSON ({e})") from e
    return from_dict(cls, raw)
