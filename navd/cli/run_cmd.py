"""`navd run --config PATH`: the daemon (what systemd starts)."""

from __future__ import annotations

import argparse
import asyncio
import logging
from typing import Any

from navd import config as cfgmod


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("run", help="run the navigation daemon (systemd: Type=notify)")
    p.add_argument("--config", metavar="PATH", default=str(cfgmod.DEFAULT_PATH),
                   help=f"configuration file (default {cfgmod.DEFAULT_PATH}; missing default file = defaults)")
    p.add_argument("--record-dir", metavar="DIR", help="override [recording] dir")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from navd.daemon.service import Daemon

    path = Path(args.config)
    if path == cfgmod.DEFAULT_PATH and not path.exists():
        logging.getLogger("navd").warning("%s does not exist: running with the defaults", path)
        config = cfgmod.Config()
    else:
        config = cfgmod.load(path)
    if not getattr(args, "verbose", False):
        logging.getLogger().setLevel(config.logging.level.upper())
    daemon = Daemon(config, record_dir=args.record_dir)
    return asyncio.run(daemon.run())
