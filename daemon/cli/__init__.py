"""The ``shotcrete`` command: one subcommand module per core, each thin (parse, call, print).

Every subcommand takes ``--config DIR``. Errors a user can act on are one line on stderr and a
non-zero exit; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from daemon import __version__

# Each module defines register(subparsers); its parsers set ``func(args) -> int``. Keyed by the
# top-level command(s) each registers, so that one command imports only its own module (the
# others pull in open3d, matplotlib, FastAPI: seconds of start-up a `kin fk` filter need not pay).
COMMANDS = {"config": "daemon.cli.config_cmd", "kin": "daemon.cli.kin", "sim": "daemon.cli.sim",
            "scan": "daemon.cli.scan", "plan": "daemon.cli.plan", "thickness": "daemon.cli.plan",
            "serve": "daemon.cli.serve"}


def _modules(argv: list[str]) -> list[str]:
    """The modules to register for ``argv``: the named command's, or all (for the overview help,
    or an unknown command that argparse then reports with the list of the known ones)."""
    first = next((a for a in argv if not a.startswith("-")), None)
    if first in COMMANDS:
        return [COMMANDS[first]]
    return list(dict.fromkeys(COMMANDS.values()))


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser for ``argv`` (None: every command)."""
    parser = argparse.ArgumentParser(
        prog="shotcrete",
        description="Automatic tunnel shotcrete boom: scan, plan, solve and drive.",
    )
    parser.add_argument("--version", action="version", version=f"shotcrete {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _modules(argv or []):
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("shotcrete: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
