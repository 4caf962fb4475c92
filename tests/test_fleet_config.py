"""Zenoh configuration layers: navd defaults < Zenoh JSON5 file (config_file / ZENOH_CONFIG) < [zenoh] < flags."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fleet_helpers import free_port, wait_for

from navd.config import ConfigError, from_dict
from navd.fleet.router import FleetRouter
from navd.fleet.zenoh_config import client_layers, daemon_layers, parse_assignments, router_layers

FILE = """{
  // a standard Zenoh JSON5 file: comments, trailing commas
  mode: "client",
  connect: { endpoints: ["tcp/127.0.0.1:7999"], },
  transport: { link: { tx: { lease: 3000 } } },
}
"""


def test_layers_order_and_only_the_keys_a_file_sets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = tmp_path / "zenoh.json5"
    f.write_text(FILE)
    monkeypatch.setenv("ZENOH_CONFIG", str(f))
    cfg = from_dict({"publisher": {"listen": ["tcp/127.0.0.1:7001"]},
                     "zenoh": {"transport": {"link": {"tx": {"lease": 4000}}}}})
    m = daemon_layers(cfg).merged()
    assert m["mode"] == ("client", f"file {f}")
    assert m["connect/endpoints"][0] == ["tcp/127.0.0.1:7999"]
    assert m["transport/link/tx/lease"] == (4000, "[zenoh]")  # the table wins over the file
    assert m["scouting/multicast/enabled"] == (False, "navd defaults")  # the file is silent: navd's default stays
    assert "listen/endpoints" not in m  # a client does not listen
    assert not [k for k in m if k.startswith(("connect/timeout_ms", "connect/retry", "connect/exit"))]  # fails fast
    # [zenoh] config_file wins over ZENOH_CONFIG; the flags win over everything
    other = tmp_path / "peer.json5"
    other.write_text('{mode: "peer"}')
    assert daemon_layers(from_dict({"zenoh": {"config_file": str(other)}})).mode() == "peer"
    assert daemon_layers(cfg, mode="router").mode() == "router"
    zc = client_layers(["tcp/127.0.0.1:7002"], assignments=["transport/link/tx/lease=5000"]).build()
    assert json.loads(zc.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7002"]
    assert zc.get_json("transport/link/tx/lease") == "5000"
    monkeypatch.delenv("ZENOH_CONFIG")
    # no file: the defaults, with quick reconnect of a peer (a table Zenoh leaves null, set whole)
    zc = daemon_layers(from_dict({"publisher": {"connect": ["tcp/127.0.0.1:7003"]},
                                  "zenoh": {"connect": {"retry": {"period_max_ms": 3000}}}})).build()
    assert json.loads(zc.get_json("connect/retry")) == {"period_init_ms": 100, "period_max_ms": 3000,
                                                        "period_increase_factor": 1.5}
    assert json.loads(zc.get_json("mode")) == "peer"
    assert json.loads(router_layers().build().get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_errors_name_the_layer_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text('{ scouting: { multicast: { enabld: false } } }')
    with pytest.raises(ConfigError, match=r"Zenoh config file .*bad.json5"):
        daemon_layers(from_dict({"zenoh": {"config_file": str(bad)}})).build()
    with pytest.raises(ConfigError, match="not found"):
        daemon_layers(from_dict({"zenoh": {"config_file": str(tmp_path / "missing.json5")}})).build()
    with pytest.raises(ConfigError, match="config_file"):
        from_dict({"zenoh": {"config_file": 5}})
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_assignments(["mode"])
    assert parse_assignments(["mode=client", "a.b=[1]"]) == [("mode", "client"), ("a/b", [1])]
    with pytest.raises(ConfigError, match=r"command line.*mode"):
        client_layers(assignments=["mode=pear"]).build()


def test_navd_run_with_zenoh_config_env_is_a_client_of_the_router(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = FleetRouter(router_layers([ep]))
    router.open()
    zfile = tmp_path / "car.json5"
    zfile.write_text(f'{{ mode: "client", connect: {{ endpoints: ["{ep}"] }} }}\n')
    conf = tmp_path / "navd.toml"
    conf.write_text(f'[vehicle]\nid = "env-car"\n[imu]\ndriver = "none"\n[gnss]\ndriver = "none"\n'
                    f'[recording]\nenabled = false\ndir = "{tmp_path}"\n[publisher]\ndiagnostics_period_s = 0.2\n')
    env = {**os.environ, "ZENOH_CONFIG": str(zfile)}
    p = subprocess.Popen([sys.executable, "-m", "navd", "run", "--config", str(conf)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        joined = wait_for(lambda: "env-car" in router.cache.vehicles() and router.cache.meta("env-car", 0)["online"],
                          timeout=20)
        diag = wait_for(lambda: router.cache.latest("diagnostics"), timeout=10)
        p.terminate()
        _, err = p.communicate(timeout=15)
        left = wait_for(lambda: router.cache.meta("env-car", 0)["online"] is False, timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
        router.close()
    assert joined, err
    assert diag and left
    assert f"zenoh client listen=[] connect=['{ep}'] from navd defaults < file {zfile}" in err


def test_every_documented_zenoh_file_is_valid() -> None:
    import zenoh

    files = sorted((Path(__file__).resolve().parents[1] / "docs" / "fleet").glob("*.json5"))
    assert len(files) >= 6
    for f in files:
        zenoh.Config.from_file(str(f))  # raises on an unknown key or a bad value
        assert daemon_layers(from_dict({"zenoh": {"config_file": str(f)}})).merged()
