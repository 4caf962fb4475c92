"""Zenoh publishing of navd's outputs (architecture.md section 4, Zenoh).

Key expressions under ``navd/<vehicle>/``: ``state``, ``imu``, ``gnss``,
``odometry``, ``events``, ``diagnostics``.  Payloads are the JSON of
:mod:`navd.model.schema` with encoding ``application/json;<schema name>`` (e.g.
``application/json;navd.NavState``).  A queryable on ``navd/<vehicle>/state``
answers the latest state and one on ``navd/<vehicle>/diagnostics`` the latest
diagnostics; the liveliness token ``navd/<vehicle>/alive`` exists while the
daemon runs (it vanishes when the session closes or the process dies).

Defaults: peer mode listening on ``[publisher] listen`` (loopback), multicast
and gossip scouting off, timestamping on; a standard Zenoh JSON5 file
(``[zenoh] config_file`` or ``ZENOH_CONFIG``) and then the ``[zenoh]`` table are
merged over them leaf by leaf (:mod:`navd.fleet.zenoh_config`, docs/fleet.md).

Threads: ``put`` is called from the loop thread (it does not block: the
publishers use ``CongestionControl.DROP``).  Query callbacks run on Zenoh's
threads; they only read the latest payload bytes, which are replaced
atomically (one reference assignment), so no lock is needed.
"""

from __future__ import annotations

import logging
from typing import Any

from navd.config import Config, ConfigError
from navd.fleet.zenoh_config import daemon_layers, describe
from navd.model import topics
from navd.model.schema import encode, schema_name

log = logging.getLogger(__name__)

KEYS = ("state", "imu", "gnss", "odometry", "events", "diagnostics")

# MCAP topic -> key suffix under navd/<vehicle>/
TOPIC_KEYS = topics.ZENOH_KEYS


def zenoh_config(config: Config, *, mode: str | None = None, connect: list[str] | None = None) -> Any:
    """navd's Zenoh defaults < ``[zenoh] config_file`` or ``ZENOH_CONFIG`` < the ``[zenoh]`` table (navd.fleet.zenoh_config).

    Raises:
        ConfigError: a file, key or value that Zenoh rejects (named).
    """
    return daemon_layers(config, mode=mode, connect=connect).build()


class Publisher:
    """One Zenoh session for one vehicle; call :meth:`close` on every exit path."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.vehicle = config.vehicle.id
        self.prefix = f"navd/{self.vehicle}"
        self.session: Any = None
        self._pubs: dict[str, Any] = {}
        self._encodings: dict[str, Any] = {}
        self._token: Any = None
        self._queryables: list[Any] = []
        self._latest: dict[str, tuple[bytes, str]] = {}
        self.puts: dict[str, int] = {k: 0 for k in KEYS}
        self.errors = 0
        self.queries = 0

    def open(self) -> None:
        """Open the session and declare publishers, queryables and the token.

        Raises:
            ConfigError: bad ``[zenoh]`` options or an endpoint Zenoh cannot listen on.
        """
        import zenoh

        zenoh.init_log_from_env_or("error")
        layers = daemon_layers(self.config)
        zc = layers.build()
        log.info("%s", describe(layers))
        try:
            self.session = zenoh.open(zc)
        except Exception as e:
            raise ConfigError(f"[publisher] cannot open Zenoh session ({describe(layers)}): {e}") from None
        try:
            for k in KEYS:
                self._pubs[k] = self.session.declare_publisher(
                    f"{self.prefix}/{k}",
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.REAL_TIME if k == "state" else zenoh.Priority.DATA,
                    express=k in ("state", "imu"),
                )
            for k in ("state", "diagnostics"):
                self._queryables.append(
                    self.session.declare_queryable(f"{self.prefix}/{k}", self._make_query_cb(k), complete=True)
                )
            self._token = self.session.liveliness().declare_token(f"{self.prefix}/alive")
        except Exception:
            self.close()
            raise

    def _encoding(self, schema: str) -> Any:
        enc = self._encodings.get(schema)
        if enc is None:
            import zenoh

            enc = zenoh.Encoding.APPLICATION_JSON.with_schema(schema)
            self._encodings[schema] = enc
        return enc

    def _make_query_cb(self, key: str) -> Any:
        def on_query(query: Any) -> None:  # runs on a Zenoh thread
            self.queries += 1
            latest = self._latest.get(key)
            if latest is None:
                return  # no reply yet: the querier gets zero replies
            payload, schema = latest
            try:
                query.reply(f"{self.prefix}/{key}", payload, encoding=self._encoding(schema))
            except Exception as e:  # the querier went away; nothing to do
                log.debug("query reply failed: %s", e)

        return on_query

    def put(self, key: str, msg: Any, payload: bytes | None = None) -> None:
        """Publish a navd message on ``navd/<vehicle>/<key>`` (never raises)."""
        pub = self._pubs.get(key)
        if pub is None:
            return
        try:
            data = payload if payload is not None else encode(msg)
            schema = schema_name(msg)
            pub.put(data, encoding=self._encoding(schema))
            self.puts[key] += 1
            if key in ("state", "diagnostics"):
                self._latest[key] = (data, schema)
        except Exception as e:
            self.errors += 1
            if self.errors <= 3:
                log.warning("zenoh put on %s failed: %s", key, e)

    def put_topic(self, topic: str, msg: Any, payload: bytes | None = None) -> None:
        """Publish ``msg`` of an MCAP topic on its key (if it has one); ``payload``: its encode() bytes."""
        key = TOPIC_KEYS.get(topic)
        if key is not None:
            self.put(key, msg, payload)

    def stats(self) -> dict[str, Any]:
        return {"puts": dict(self.puts), "errors": self.errors, "queries": self.queries}

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self.session is None:
            return
        for obj in [self._token, *self._queryables, *self._pubs.values()]:
            if obj is None:
                continue
            try:
                obj.undeclare()
            except Exception as e:
                log.debug("undeclare failed: %s", e)
        self._token = None
        self._queryables.clear()
        self._pubs.clear()
        try:
            self.session.close()
        except Exception as e:
            log.warning("zenoh close failed: %s", e)
        self.session = None
