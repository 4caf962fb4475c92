"""Security at the router, with real Zenoh on loopback: mutual TLS, user/password, access control.

Certificates are made per test in tmp_path (navd.fleet.certs, the cryptography package); none is checked in.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import zenoh
from fleet_helpers import free_port, state, wait_for

from navd.config import ConfigError, from_dict
from navd.daemon.publisher import Publisher
from navd.fleet.acl import fleet_acl
from navd.fleet.router import SUMMARY_KEY, FleetRouter
from navd.fleet.zenoh_config import client_layers, router_layers
from navd.model.samples import encode

pytest.importorskip("cryptography")
from navd.fleet.certs import issue, make_ca, tls_connect, tls_listen  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def tls_car(vehicle: str, ep: str, tls: dict[str, Any]) -> Publisher:
    return Publisher(from_dict({"vehicle": {"id": vehicle}, "publisher": {"listen": []},
                                "zenoh": {"mode": "client", "connect": {"endpoints": [ep]},
                                          "transport": {"link": {"tls": tls}}}}))


def test_tls_car_reaches_the_router_and_a_car_from_another_ca_is_refused(tmp_path: Path) -> None:
    ca, other = make_ca(tmp_path, "fleet-ca"), make_ca(tmp_path, "other-ca")
    ep = f"tls/127.0.0.1:{free_port()}"
    router = FleetRouter(router_layers([ep], assignments=[
        "transport/link/tls=" + json.dumps(tls_listen(ca, issue(ca, tmp_path, "router"))),
        "access_control=" + json.dumps(fleet_acl(["car-1"], ["viewer"], by="cert_common_names"))]))
    router.open()
    good = tls_car("car-1", ep, tls_connect(ca, issue(ca, tmp_path, "car-1")))
    # trusts the router's CA, but its own certificate comes from another CA
    evil = tls_car("car-evil", ep, tls_connect(ca, issue(other, tmp_path, "car-evil")))
    # no client certificate at all
    bare = tls_car("car-bare", ep, {"root_ca_certificate": str(ca.cert)})
    try:
        good.open()
        good.put("state", state(1.0))
        assert wait_for(lambda: [v for v, _ in router.cache.latest("state")] == ["car-1"])
        # the certificate's common name is the identity: car-1 may not speak for car-2
        good.session.put("navd/car-2/diagnostics", b"{}")
        good.session.put("navd/car-1/diagnostics", b"{}")  # marker: same link, same priority
        assert wait_for(lambda: router.cache.latest("diagnostics"))
        assert [v for v, _ in router.cache.latest("diagnostics")] == ["car-1"]
        # navd watch passes TLS through a standard Zenoh file: a viewer with its own certificate
        vfile = tmp_path / "viewer.json5"
        vfile.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [ep]},
                                     "transport": {"link": {"tls": tls_connect(ca, issue(ca, tmp_path, "viewer"))}}}))
        out = subprocess.run([sys.executable, "-m", "navd", "watch", "--zenoh-config", str(vfile), "--duration", "1",
                              "--json"], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout.splitlines()[-1])["vehicles"]["car-1"]["state"]["t"] == 1.0
        with pytest.raises(ConfigError, match="cannot open Zenoh session"):
            evil.open()
        with pytest.raises(ConfigError, match="cannot open Zenoh session"):
            bare.open()
    finally:
        for p in (good, evil, bare):
            p.close()
        router.close()
    assert router.cache.vehicles() == ["car-1"]


def open_client(ep: str, user: str, password: str) -> Any:
    return zenoh.open(client_layers([ep], assignments=[f"transport/auth/usrpwd/user={user}",
                                                        f"transport/auth/usrpwd/password={password}"]).build())


def test_acl_car_publishes_only_its_own_keys_and_a_viewer_only_reads(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("car-1:pw-1\ncar-2:pw-2\nviewer:pw-v\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = FleetRouter(router_layers([ep], assignments=[
        f"transport/auth/usrpwd/dictionary_file={users}",
        "access_control=" + json.dumps(fleet_acl(["car-1", "car-2"], ["viewer"]))]))
    router.open()
    sessions: list[Any] = []
    try:
        with pytest.raises(zenoh.ZError):
            sessions.append(open_client(ep, "car-1", "wrong"))
        car1 = open_client(ep, "car-1", "pw-1")
        viewer = open_client(ep, "viewer", "pw-v")
        sessions += [car1, viewer]
        seen: list[str] = []
        viewer.declare_subscriber("navd/**", lambda s: seen.append(str(s.key_expr)))
        token = car1.liveliness().declare_token("navd/car-1/alive")
        assert wait_for(lambda: router.cache.vehicles() == ["car-1"])
        good = encode(state(1.0))
        car1.put("navd/car-1/state", good)
        assert wait_for(lambda: "navd/car-1/state" in seen)  # the viewer reads through the router
        # a car under another car's key, then a marker on its own key on the same link and priority
        car1.put("navd/car-2/state", encode(state(2.0)))
        car1.put("navd/car-1/state", encode(state(3.0)))
        assert wait_for(lambda: router.cache.summary(0)["cars"]["car-1"]["counts"]["state"] == 2)
        assert router.cache.vehicles() == ["car-1"]  # car-2 was never heard of
        # the viewer publishes, then queries (allowed) on the same link: the reply comes after the put
        viewer.put("navd/car-1/state", b'{"forged": true}')
        viewer.put("navd/viewer/state", b'{"forged": true}')
        replies = list(viewer.get(SUMMARY_KEY, timeout=3.0))
        doc = json.loads(replies[0].ok.payload.to_bytes())
        assert doc["cars"]["car-1"]["counts"]["state"] == 2 and sorted(doc["cars"]) == ["car-1"]
        assert dict(router.cache.latest("state"))["car-1"].data == encode(state(3.0))
        token.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.close()


def test_the_documented_router_example_uses_the_generated_acl() -> None:
    conf = zenoh.Config.from_file(str(ROOT / "docs" / "fleet" / "router.json5"))
    generated = zenoh.Config()
    generated.insert_json5("access_control", json.dumps(fleet_acl(["car-1", "car-2"], ["viewer"],
                                                                  by="cert_common_names")))
    assert conf.get_json("access_control") == generated.get_json("access_control")
