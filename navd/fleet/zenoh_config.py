"""Zenoh session configuration, built the Zenoh way, for the daemon, the router, the clients and the simulator.

Layers, lowest first; a later layer wins key by key (leaf by leaf, lists whole):

1. navd's defaults for the role: ``mode`` (daemon: ``peer``, router: ``router``,
   watch/client/fleet-sim: ``client``), multicast and gossip scouting off, timestamping on,
   quick reconnects, and for the daemon ``[publisher] listen`` / ``[publisher] connect``.
2. A standard Zenoh JSON5 configuration file: the explicit one (``[zenoh] config_file``,
   ``navd router --config``, ``--zenoh-config``), else the file named by ``ZENOH_CONFIG``.
   Only the keys the file sets count: each is compared with Zenoh's own default, so a file
   that says nothing about scouting keeps navd's "scouting off".
3. The ``[zenoh]`` table of navd.toml (any Zenoh key, as TOML) / ``zenoh_options`` of the client.
4. Command-line flags: ``--mode``, ``--listen``, ``--connect``, ``--zenoh KEY=VALUE``.

Every key is checked by Zenoh (``Config.insert_json5``); an error names the layer and the key.
A ``client`` never listens, so the daemon's default listen endpoint is dropped in client mode.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from navd.config import ConfigError

ENV_VAR = "ZENOH_CONFIG"
MODES = ("peer", "client", "router")

# A peer retries its connect endpoints in the background: reconnect quickly after a router
# restart (measured 0.35 s, ecosystem-notes).  A client cannot open without a router at all.
_RECONNECT: list[tuple[str, Any]] = [
    ("connect/timeout_ms", -1),
    ("connect/exit_on_failure", False),
    ("connect/retry", {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 1.5}),
]


def flatten(value: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Nested tables to ``("a/b/c", leaf)`` pairs (lists and empty tables are leaves)."""
    if isinstance(value, Mapping) and value:
        out: list[tuple[str, Any]] = []
        for k, v in value.items():
            out += flatten(v, f"{prefix}/{k}" if prefix else str(k))
        return out
    return [(prefix, value)] if prefix else []


def _get(tree: Any, path: str) -> Any:
    for part in path.split("/"):
        tree = tree.get(part) if isinstance(tree, dict) else None
    return tree


def _diff(default: Any, given: Any, prefix: str, out: list[tuple[str, Any]]) -> None:
    if isinstance(default, dict) and isinstance(given, dict):
        for k, v in given.items():
            _diff(default.get(k), v, f"{prefix}/{k}" if prefix else k, out)
    elif default != given:
        out.append((prefix, given))


def file_keys(path: str | Path) -> list[tuple[str, Any]]:
    """The keys a standard Zenoh JSON5 file sets (those that differ from Zenoh's defaults).

    Raises:
        ConfigError: the file is unreadable or Zenoh rejects it.
    """
    import zenoh

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"Zenoh config file {p}: not found")
    try:
        given = json.loads(str(zenoh.Config.from_file(str(p))))
    except Exception as e:  # zenoh.ZError: bad JSON5, unknown key, bad value
        raise ConfigError(f"Zenoh config file {p}: {e}") from None
    out: list[tuple[str, Any]] = []
    _diff(json.loads(str(zenoh.Config())), given, "", out)
    # a per-mode table (listen/endpoints {router: [...]}) cannot be set leaf by leaf: set its parent whole
    fixed: dict[str, Any] = {}
    probe = zenoh.Config()
    for key, value in out:
        try:
            probe.insert_json5(key, json.dumps(value))
            fixed[key] = value
        except Exception:
            parent = key.rsplit("/", 1)[0]
            fixed[parent] = _get(given, parent)
    return list(fixed.items())


def where(source: str, key: str) -> str:
    """How an error names a key: ``[zenoh] a.b.c`` for the navd.toml table, else ``<layer>: a/b/c``."""
    if source == "[zenoh]":
        return f"[zenoh] {key.replace('/', '.')}"
    return f"Zenoh config ({source or 'navd'}) {key}"


def _subtree(pairs: Mapping[str, Any], parent: str) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in pairs.items():
        if key.startswith(parent + "/"):
            node = tree
            *path, leaf = key[len(parent) + 1:].split("/")
            for part in path:
                node = node.setdefault(part, {})
            node[leaf] = value
    return tree


def insert_all(zc: Any, pairs: Mapping[str, Any], source: Mapping[str, str] | None = None) -> None:
    """Insert ``path -> value`` pairs; a key under a table Zenoh leaves null (``connect/retry``)
    is inserted through its nearest parent that accepts the whole table.

    Raises:
        ConfigError: a key or value Zenoh rejects (named, with its layer).
    """
    done: set[str] = set()
    for key, value in pairs.items():
        if key in done:
            continue
        try:
            zc.insert_json5(key, json.dumps(value))
            continue
        except Exception as e:  # zenoh.ZError: unknown key, bad variant, ...
            first = e
        parent = key
        while "/" in parent:
            parent = parent.rsplit("/", 1)[0]
            try:
                zc.insert_json5(parent, json.dumps(_subtree(pairs, parent)))
                done.update(k for k in pairs if k.startswith(parent + "/"))
                break
            except Exception:
                continue
        else:
            raise ConfigError(f"{where(source.get(key, '') if source else '', key)}: {first}") from None


# A router forwarding "drop" traffic waits up to 20 ms (Zenoh's default: 1 ms) for room in a full
# link queue before dropping: on a CPU-starved host (bench/fleet_load.py at load 10 on 2 cores)
# the 1 ms default lost 0.25-2 % of the states, 20 ms lost none.  Cars keep Zenoh's default, so a
# put from the daemon's loop never blocks longer than 1 ms.
ROUTER_TUNING: list[tuple[str, Any]] = [("transport/link/tx/queue/congestion_control/drop/wait_before_drop", 20000)]


def parse_assignments(items: Iterable[str]) -> list[tuple[str, Any]]:
    """``--zenoh KEY=VALUE`` flags: VALUE is JSON (``true``, ``5``, ``["tls/h:7447"]``) or a bare string.

    Raises:
        ConfigError: an item without ``=``.
    """
    out = []
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--zenoh {item!r}: expected KEY=VALUE (e.g. transport/auth/usrpwd/user=car-1)")
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out.append((key.strip().strip("/").replace(".", "/"), value))
    return out


@dataclass
class Layers:
    """The configuration layers of one session, lowest first (see the module doc)."""

    role: str  # "daemon", "router" or "client" (watch, NavClient, fleet-sim)
    defaults: list[tuple[str, Any]] = field(default_factory=list)
    file: str | None = None
    table: list[tuple[str, Any]] = field(default_factory=list)
    flags: list[tuple[str, Any]] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)

    def merged(self) -> dict[str, tuple[Any, str]]:
        """key -> (value, layer name), the later layer winning; raises ConfigError on a bad file."""
        out: dict[str, tuple[Any, str]] = {}
        file_pairs = file_keys(self.file) if self.file else []
        for name, pairs in (("navd defaults", self.defaults), (f"file {self.file}", file_pairs),
                            ("[zenoh]", self.table), ("command line", self.flags)):
            for key, value in [kv for k, v in pairs for kv in flatten(v, k)]:
                # a whole table replaces its leaves set by a lower layer (and a leaf its table)
                for old in [k for k in out if k.startswith(key + "/") or key.startswith(k + "/")]:
                    del out[old]
                out[key] = (value, name)
        mode, src = out.get("mode", ("peer", ""))
        if mode not in MODES:
            raise ConfigError(f"{where(src, 'mode')}: {mode!r} is not one of {', '.join(MODES)}")
        if mode == "client":
            # a client does not listen, and must fail fast when no router answers (else open() blocks)
            drop = ["listen/endpoints", *(k for k, _ in _RECONNECT)]
            for key in [k for k, (_, src) in out.items() if src == "navd defaults"]:
                if any(key == d or key.startswith(d + "/") for d in drop):
                    del out[key]
        self.sources = [n for n in ("navd defaults", f"file {self.file}", "[zenoh]", "command line")
                        if any(src == n for _, src in out.values())]
        return out

    def build(self) -> Any:
        """The ``zenoh.Config``; raises ConfigError naming the layer and key Zenoh rejects."""
        import zenoh

        merged = self.merged()
        zc = zenoh.Config()
        insert_all(zc, {k: v for k, (v, _) in merged.items()}, {k: src for k, (_, src) in merged.items()})
        return zc

    def mode(self) -> str:
        return str(self.merged().get("mode", ("peer", ""))[0])


def chosen_file(explicit: str | None) -> str | None:
    """The explicit file if given, else ``$ZENOH_CONFIG`` (empty = none)."""
    return explicit or os.environ.get(ENV_VAR) or None


def base_defaults(mode: str) -> list[tuple[str, Any]]:
    return [("mode", mode), ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False),
            ("timestamping/enabled", True)]


def endpoint_flags(listen: Sequence[str] | None = None, connect: Sequence[str] | None = None,
                   mode: str | None = None, assignments: Iterable[str] = ()) -> list[tuple[str, Any]]:
    """Command-line layer: only what was given."""
    flags: list[tuple[str, Any]] = []
    if mode:
        flags.append(("mode", mode))
    if listen:
        flags.append(("listen/endpoints", list(listen)))
    if connect:
        flags.append(("connect/endpoints", list(connect)))
    return flags + parse_assignments(assignments)


def daemon_layers(config: Any, *, mode: str | None = None, connect: list[str] | None = None) -> Layers:
    """``navd run``: navd defaults + [publisher] + file ([zenoh] config_file or ZENOH_CONFIG) + [zenoh] table."""
    pub = config.publisher
    table = dict(config.zenoh)
    explicit = table.pop("config_file", None)
    if explicit is not None and not isinstance(explicit, str):
        raise ConfigError("[zenoh] config_file: expected a path (string)")
    eps = list(connect) if connect is not None else list(pub.connect)
    defaults = base_defaults("peer") + [("listen/endpoints", list(pub.listen)), ("connect/endpoints", eps)]
    defaults += _RECONNECT
    flags = [("mode", mode)] if mode else []
    return Layers("daemon", defaults, chosen_file(explicit), flatten(table), flags)


def client_layers(connect: Sequence[str] | None = None, *, options: Mapping[str, Any] | None = None,
                  config_file: str | None = None, mode: str | None = None,
                  assignments: Iterable[str] = (), default_connect: Sequence[str] = ()) -> Layers:
    """A viewer / NavClient / simulated car: client of a daemon or a router.

    ``default_connect`` is used only when neither the file nor the flags name endpoints.
    """
    defaults = base_defaults("client") + [("connect/endpoints", list(default_connect))]
    return Layers("client", defaults, chosen_file(config_file), flatten(dict(options or {})),
                  endpoint_flags(None, connect, mode, assignments))


def router_layers(listen: Sequence[str] | None = None, connect: Sequence[str] | None = None, *,
                  config_file: str | None = None, assignments: Iterable[str] = (),
                  default_listen: Sequence[str] = ("tcp/127.0.0.1:7447",)) -> Layers:
    """``navd router``: router mode listening on loopback unless the file or ``--listen`` says otherwise."""
    defaults = base_defaults("router") + [("listen/endpoints", list(default_listen))] + ROUTER_TUNING
    return Layers("router", defaults, chosen_file(config_file), [], endpoint_flags(listen, connect, None, assignments))


def describe(layers: Layers) -> str:
    """One log line: the mode, the endpoints and which layers contributed."""
    m = {k: v for k, (v, _) in layers.merged().items()}
    listen = m.get("listen/endpoints", _subtree(m, "listen/endpoints") or [])
    connect = m.get("connect/endpoints", _subtree(m, "connect/endpoints") or [])
    return (f"zenoh {m.get('mode', 'peer')} listen={listen} connect={connect} "
            f"from {' < '.join(layers.sources)}")
