"""A Zenoh access-control table for a fleet: each car publishes only under ``navd/<its id>/``, viewers only read.

    python -m navd.fleet.acl car-1 car-2 --viewer viewer [--by cert_common_names] > acl.json5

Put the output under ``access_control`` of the router's Zenoh file (docs/fleet/router.json5).
Zenoh key expressions have no per-subject templates, so every car gets its own rule and
subject; a car is identified by its user name (``transport/auth/usrpwd``) or the common
name of its client certificate (mutual TLS), which must equal its vehicle id.

Rules (``default_permission: "deny"``, checked by the router on its links):

* car ``<id>``: may put/delete, declare queryables, reply and hold liveliness tokens on
  ``navd/<id>/**`` only (ingress); it may also receive queries on its own keys (egress);
* viewer: may subscribe, query and follow liveliness on ``navd/**`` and ``navd/@fleet`` (ingress) and
  receives samples, replies and tokens (egress), but may not put;
* everybody receives what they are allowed to ask for (egress of samples and replies).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

CAR_OUT = ["put", "delete", "declare_queryable", "reply", "liveliness_token"]
VIEW_IN = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
DELIVER = ["put", "delete", "reply", "query", "liveliness_token", "declare_subscriber", "declare_queryable",
           "declare_liveliness_subscriber", "liveliness_query"]
IDENTITIES = ("usernames", "cert_common_names")
READ_KEYS = ["navd/**", "navd/@fleet"]  # "@" chunks match no wildcard: the router's summary is named


def fleet_acl(cars: Sequence[str], viewers: Sequence[str] = (), *, by: str = "usernames") -> dict[str, Any]:
    """The ``access_control`` table (see the module doc)."""
    if by not in IDENTITIES:
        raise ValueError(f"by: one of {', '.join(IDENTITIES)}")
    rules: list[dict[str, Any]] = [
        {"id": "deliver", "messages": DELIVER, "flows": ["egress"], "permission": "allow", "key_exprs": READ_KEYS},
        {"id": "view", "messages": VIEW_IN, "flows": ["ingress"], "permission": "allow", "key_exprs": READ_KEYS},
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for car in cars:
        if not car or "/" in car or "*" in car:
            raise ValueError(f"vehicle id {car!r}: one key chunk without wildcards")
        rules.append({"id": f"car-{car}", "messages": CAR_OUT, "flows": ["ingress"], "permission": "allow",
                      "key_exprs": [f"navd/{car}/**"]})
        subjects.append({"id": f"car-{car}", by: [car]})
        policies.append({"rules": [f"car-{car}", "deliver"], "subjects": [f"car-{car}"]})
    if viewers:
        subjects.append({"id": "viewers", by: list(viewers)})
        policies.append({"rules": ["view", "deliver"], "subjects": ["viewers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m navd.fleet.acl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cars", nargs="+", help="vehicle ids")
    ap.add_argument("--viewer", action="append", default=[], help="read-only identity (repeatable)")
    ap.add_argument("--by", choices=IDENTITIES, default="usernames", help="how cars and viewers are identified")
    a = ap.parse_args(argv)
    json.dump(fleet_acl(a.cars, a.viewer, by=a.by), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
