"""navd.config: defaults, the documented default file, errors naming the key."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from navd import config
from navd.cli import main
from navd.config import Config, ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_default_file_parses_to_the_defaults() -> None:
    text = config.render_default()
    assert config.loads(text) == Config()
    # Every key is documented with a comment line right above it.
    lines = text.splitlines()
    for i, ln in enumerate(lines):
        if "=" in ln and not ln.startswith("#"):
            assert lines[i - 1].startswith("# "), ln


def test_shipped_systemd_toml_is_current() -> None:
    shipped = (ROOT / "systemd" / "navd.toml").read_text()
    assert shipped == config.render_default(), "regenerate: navd config --print-default > systemd/navd.toml"


def test_every_section_and_key_is_in_the_default_file() -> None:
    data = tomllib.loads(config.render_default())
    for f in dataclasses.fields(Config):
        if f.name == "zenoh":
            continue
        section = getattr(Config(), f.name)
        assert set(data[f.name]) == {k.name for k in dataclasses.fields(section)}


def test_partial_file_keeps_other_defaults(tmp_path: Path) -> None:
    p = tmp_path / "navd.toml"
    p.write_text('[imu]\nmounting_rpy_deg = [180, -6.79, 185.35]\n[engine]\nfilter = "ukf"\n[zenoh]\nmode = "client"\n')
    cfg = config.load(p)
    assert cfg.imu.mounting_rpy_deg == [180.0, -6.79, 185.35]
    assert cfg.engine.filter == "ukf"
    assert cfg.zenoh == {"mode": "client"}
    assert cfg.gnss == Config().gnss
    assert config.from_dict(cfg.to_dict()) == cfg  # the JSON stored in MCAP loads back


@pytest.mark.parametrize(
    "text,expected",
    [
        ("[imu]\nbaudrate = 1\n", "[imu] baudrate: unknown key"),
        ("[imuu]\n", "[imuu]: unknown section"),
        ('[engine]\nfilter = "kalman"\n', "[engine] filter: 'kalman' is not one of"),
        ("[imu]\nrate_hz = 0\n", "[imu] rate_hz: 0.0 is below the minimum 1"),
        ("[imu]\nmounting_rpy_deg = [1, 2]\n", "[imu] mounting_rpy_deg: expected 3 values"),
        ('[gnss]\nbaud = "fast"\n', "[gnss] baud: expected a number"),
        ("[imu\n", "not valid TOML"),
        ("imu = 3\n", "[imu] must be a table"),
    ],
)
def test_errors_name_the_key(text: str, expected: str) -> None:
    with pytest.raises(ConfigError) as e:
        config.loads(text)
    msg = str(e.value)
    assert expected in msg and "\n" not in msg


def test_bad_value_lists_the_allowed_values() -> None:
    with pytest.raises(ConfigError, match=r"allowed: one of zstd, lz4, none"):
        config.loads('[recording]\ncompression = "gzip"\n')
    with pytest.raises(ConfigError, match=r"allowed: float >= 1"):
        config.loads("[imu]\nrate_hz = 0.5\n")


def test_cli_print_default_and_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--print-default"]) == 0
    out = capsys.readouterr().out
    p = tmp_path / "d.toml"
    p.write_text(out)
    assert main(["config", "--check", str(p)]) == 0
    assert "ok" in capsys.readouterr().out
