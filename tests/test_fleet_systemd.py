"""The router drop-in for navd.service: valid addresses, and the unit with it still lints clean."""

from __future__ import annotations

import ipaddress
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DROPIN = ROOT / "systemd" / "navd.service.d" / "router.conf.example"
ANALYZE = shutil.which("systemd-analyze")


def test_dropin_allows_router_addresses_and_names_a_zenoh_file() -> None:
    lines = [ln.strip() for ln in DROPIN.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0] == "[Service]"
    allowed = [ln.split("=", 1)[1] for ln in lines if ln.startswith("IPAddressAllow=")]
    assert allowed and all(ipaddress.ip_network(a, strict=False) for a in allowed)
    assert "Environment=ZENOH_CONFIG=/etc/navd/zenoh.json5" in lines
    assert "navd.service.d/router.conf.example" in (ROOT / "systemd" / "navd.service").read_text()


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed")
def test_unit_with_the_dropin_verifies_clean(tmp_path: Path) -> None:
    navd = Path(sys.executable).with_name("navd")
    unit = (ROOT / "systemd" / "navd.service").read_text().replace("/opt/navd/venv/bin/navd", str(navd))
    service = [ln for ln in DROPIN.read_text().splitlines() if ln and not ln.startswith(("#", "["))]
    unit = unit.replace("[Install]", "\n".join(service) + "\n\n[Install]")
    out = tmp_path / "navd.service"
    out.write_text(unit)
    assert ANALYZE is not None
    p = subprocess.run([ANALYZE, "verify", str(out)], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert p.returncode == 0 and p.stderr.strip() == "" and p.stdout.strip() == "", p.stderr + p.stdout
