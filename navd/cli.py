"""`navd` entry point.

Each sub-command lives in ``navd/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
taking the parsed arguments and returning the exit code.

Exit codes: 0 success, 2 bad usage or unreadable input (one-line reason on
stderr), 1 anything else.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from navd import __version__
from navd.config import ConfigError
from navd.errors import UsageError
from navd.schema import ValidationError

# Sub-command modules, in the order `navd --help` lists them.
COMMAND_MODULES = [
    "navd.commands.config_cmd",
    "navd.commands.evaluate_cmd",
    "navd.commands.import_cmd",
    "navd.commands.info_cmd",
    "navd.commands.run_cmd",
    "navd.commands.replay_cmd",
    "navd.commands.demo_cmd",
    "navd.commands.watch_cmd",
    "navd.commands.allan_cmd",
    "navd.commands.stats_cmd",
    "navd.commands.calibrate_cmd",
    "navd.commands.events_cmd",
]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="navd", description="navd: navigation daemon for cars with low-cost sensors")
    parser.add_argument("--version", action="version", version=f"navd {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        logging.basicConfig(
            level=logging.DEBUG if args.verbose else logging.INFO,
            format="%(levelname)s %(name)s: %(message)s",
            stream=sys.stderr,
        )
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        return int(args.func(args) or 0)
    except (UsageError, ConfigError, ValidationError) as e:
        print(f"navd: error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"navd: error: cannot read {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
