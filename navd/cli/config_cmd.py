"""`navd config`: print the default configuration or check a file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from navd import config


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("config", help="print the default configuration or check a file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--print-default", action="store_true", help="write the documented default TOML to stdout")
    g.add_argument("--check", metavar="PATH", help="validate a configuration file")
    g.add_argument("--print-resolved", metavar="PATH", help="print the resolved configuration of a file as JSON")
    g.add_argument("--markdown", action="store_true", help="print the key reference as Markdown")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.print_default:
        sys.stdout.write(config.render_default())
    elif args.markdown:
        sys.stdout.write(config.reference_markdown())
    elif args.check:
        config.load(args.check)
        print(f"{args.check}: ok")
    else:
        print(config.load(args.print_resolved).to_json())
    return 0
