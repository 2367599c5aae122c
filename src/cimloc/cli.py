"""The ``cimloc`` command line: a thin layer over the library.

Each subcommand lives in its own module under :mod:`cimloc.commands` and defines
``register(subparsers)``; modules are discovered automatically, so adding a command is
adding a file.  Errors become one line on stderr, never a traceback, and the exit status
says what happened (:data:`EXIT_CODES`): bad input or an output that cannot be written
(any :class:`~cimloc.errors.CimlocError`, or an ``OSError`` naming a file) is 2, a sweep
with failed cells 3, a sweep left without workers 4, and SIGINT (Ctrl-C) or SIGTERM end
the run cleanly (temporary outputs removed) with 130 or 143.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys

from cimloc import __version__
from cimloc.errors import CimlocError

#: Exit statuses of ``cimloc`` (an error's ``exit_code`` attribute overrides the 2 of bad input).
EXIT_CODES = {
    0: "success",
    2: "bad input, or an output that cannot be written (one line on stderr names the file and the reason)",
    3: "a sweep finished with some cells failed (the finished cells are saved; a re-run retries the rest)",
    4: "a sweep had no Dask workers for longer than --worker-timeout (finished cells are saved)",
    130: "interrupted by SIGINT (Ctrl-C)",
    143: "terminated by SIGTERM",
}

_signalled: list[int] = []


def _on_signal(signum, frame):  # first signal: unwind cleanly; a second one: leave at once
    if _signalled:
        os._exit(128 + _signalled[0])
    _signalled.append(signum)
    raise KeyboardInterrupt


def _install_signal_handlers() -> dict:
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread (main() called from a worker thread): keep Python's
            break
    return old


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
    _signalled.clear()
    previous = _install_signal_handlers()
    words = sys.argv[1:] if argv is None else argv
    name = f"cimloc {words[0]}" if words and not words[0].startswith("-") else "cimloc"
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        name = f"cimloc {args.command}"
        rc = args.func(args)
    except BaseException as exc:  # noqa: BLE001 (every ending becomes one line and an exit status)
        return _report(name, exc)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return int(rc or 0)


def _report(name: str, exc: BaseException) -> int:
    """Print the one line for ``exc`` and return the exit status (re-raise what is not ours)."""
    if _signalled or isinstance(exc, KeyboardInterrupt):
        # after a signal anything may surface (numba's SystemError, Dask's CancelledError): all mean the signal
        sig = _signalled[0] if _signalled else signal.SIGINT
        print(
            f"{name}: {'interrupted' if sig == signal.SIGINT else 'terminated'} ({signal.Signals(sig).name})",
            file=sys.stderr,
        )
        return 128 + int(sig)
    if isinstance(exc, CimlocError):
        print(f"{name}: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))
    if isinstance(exc, OSError) and (exc.filename is not None or exc.strerror):
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"{name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    if isinstance(exc, MemoryError):
        print(
            f"{name}: error: out of memory; ask for less (fewer particles, pixels, components or frames)",
            file=sys.stderr,
        )
        return 2
    raise exc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
