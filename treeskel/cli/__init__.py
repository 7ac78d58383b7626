"""The ``treeskel`` command line: one subcommand per module in this package.

Each command module exposes ``register(subparsers)``, which adds its parser and sets ``func`` to a
function taking the parsed namespace and returning an exit code. Other packages can add commands
through the ``treeskel.commands`` entry point group (the service adds ``keys`` that way, so the
library never imports the service).

Errors: a :class:`~treeskel.errors.TreeskelError` prints one line ``treeskel: error: ...`` to
stderr and exits with 2; the traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib.metadata import entry_points

from treeskel import __version__
from treeskel.errors import TreeskelError

BUILTIN_COMMANDS = ("info", "synth", "evaluate", "process", "train")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="treeskel",
        description="Turn a point cloud of a fruit tree into a skeleton graph, point labels and pruning candidates.",
    )
    parser.add_argument("--version", action="version", version=f"treeskel {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in BUILTIN_COMMANDS:
        importlib.import_module(f"treeskel.cli.{name}").register(sub)
    for ep in entry_points(group="treeskel.commands"):
        ep.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TreeskelError as err:
        if args.debug:
            raise
        print(f"treeskel: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("treeskel: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `treeskel info big.las | head` closed our stdout: not an error of ours. Point stdout at
        # /dev/null so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
