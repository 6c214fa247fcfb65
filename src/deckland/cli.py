"""The ``deckland`` command line: the one place that parses arguments and sets exit codes.

Each subcommand lives in its own module ``deckland.commands.<name>`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``; modules are
discovered, so adding a command touches no other file. Library code raises; this module turns
``ValueError``/``TypeError``/``OSError`` into a one-line message and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

import deckland.commands
from deckland import __version__


def command_modules() -> list[str]:
    """Names of the subcommand modules under ``deckland.commands`` (``_private`` ones skipped)."""
    return sorted(
        m.name
        for m in pkgutil.iter_modules(deckland.commands.__path__)
        if not m.ispkg and not m.name.startswith("_")
    )


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="deckland",
        description=(
            "Land a multirotor on a moving vehicle by image-based visual servoing "
            "(Keipour et al., Sensors 2022), with an embedded pixel-rendering simulator."
        ),
    )
    parser.add_argument("--version", action="version", version=f"deckland {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)"
    )
    names = command_modules()
    if names:
        sub = parser.add_subparsers(dest="command", metavar="COMMAND")
        for name in names:
            module = importlib.import_module(f"deckland.commands.{name}")
            module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    level = logging.WARNING - 10 * min(int(args.verbose), 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return int(func(args))
    except (ValueError, TypeError, OSError) as exc:
        print(f"deckland {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
