"""The ``cimloc`` command line: a thin layer over the library.

Each subcommand lives in its own module under :mod:`cimloc.commands` and defines
``register(subparsers)``; modules are discovered automatically, so adding a command is
adding a file.  Bad input (any :class:`~cimloc.errors.CimlocError`) becomes one line on
stderr and exit status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from cimloc import __version__
from cimloc.errors import CimlocError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    import cimloc.commands as commands

    parser = _Parser(
        prog="cimloc", description="Probabilistic localization on floating-gate compute-in-memory inverter arrays."
    )
    parser.add_argument("--version", action="version", version=f"cimloc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"cimloc.commands.{info.name}")
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        rc = args.func(args)
    except CimlocError as exc:
        print(f"cimloc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cimloc {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
