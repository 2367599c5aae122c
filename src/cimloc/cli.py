"""The ``cimloc`` command line: a thin layer over the library.

Each subcommand lives in its own module under :mod:`cimloc.commands` and defines
``register(subparsers)``; modules are discovered automatically, so adding a command is
adding a file.  Errors become one line on stderr, never a traceback, and the exit status
says what happened (:data:`EXIT_CODES`): bad input or an output that cannot be written
(any :class:`~cimloc.errors.CimlocError`, or an ``OSError`` naming a file) is 2, a sweep
with failed cells 3, a sweep left without workers 4, and SIGINT (Ctrl-C) or SIGTERM end
the run cleanly (temporary outputs removed) with 130 or 143.

Building the parser imports no numerical library (numba, SciPy, pandas, Dask, Open3D,
Matplotlib): a command module imports those inside its ``run``, so ``cimloc --help``
answers at once.

``-v`` / ``-q`` set the level of cimloc's loggers (warning by default; ``-v`` info, ``-vv``
debug, ``-q`` errors only and no progress bars); Python warnings go through :mod:`logging`.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import re
import signal
import sys
import textwrap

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


log = logging.getLogger("cimloc")

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]*?)(?:\s*<[^>]*>)?`")


def plain_text(text: str) -> str:
    """Docstring markup as plain text: ``x`` and :func:`~a.b.c` become x and c, "Examples::" "Examples:"."""
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text)
    text = text.replace("``", "").replace("`", "")
    return re.sub(r"::(\s*\n)", r":\1", text)


class HelpFormatter(argparse.HelpFormatter):
    """Help as plain text (docstring markup removed), paragraphs refilled, indented blocks kept, defaults shown.

    An option's default is appended as "(default: ...)" unless its help already says what the
    default is, or the default is None / False (nothing given, a flag off).
    """

    def _fill_text(self, text, width, indent):
        out = []
        for para in re.split(r"\n\s*\n", plain_text(text).strip("\n")):
            if para[:1].isspace():  # an example or a list: as written
                out.append("\n".join(indent + line for line in para.splitlines()))
            else:
                words = " ".join(para.split())
                out.append(textwrap.fill(words, width, initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(out)

    def _get_help_string(self, action):
        text = plain_text(action.help or "")
        d = action.default
        shown = "%(default)" in text or "default" in text.lower()
        if not shown and not (d is None or d is False or d is argparse.SUPPRESS):
            if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
                text += " (default: %(default)s)"
        return text


class _SubParsersAction(argparse._SubParsersAction):
    """Subcommands whose parsers finish building (:meth:`_Parser.defer`) only when they are chosen."""

    def __call__(self, parser, namespace, values, option_string=None):
        chosen = self._name_parser_map.get(values[0])
        if isinstance(chosen, _Parser):
            chosen.complete()
        super().__call__(parser, namespace, values, option_string)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self._deferred: list = []

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("action", _SubParsersAction)
        kwargs.setdefault("parser_class", type(self))
        return super().add_subparsers(**kwargs)

    def defer(self, build) -> None:
        """Run ``build()`` (adding arguments or subcommands) only once this parser is chosen.

        For parts that need a heavier import (the sweep kinds), so that ``cimloc --help``
        and the other commands do not pay for it.
        """
        self._deferred.append(build)

    def complete(self, recursive: bool = False) -> None:
        """Run the deferred builds (of the subcommands too with ``recursive``, as for the help tests)."""
        while self._deferred:
            self._deferred.pop(0)()
        if recursive:
            for action in self._actions:
                if isinstance(action, argparse._SubParsersAction):
                    for sub in action.choices.values():
                        if isinstance(sub, _Parser):
                            sub.complete(recursive=True)

    def parse_known_args(self, args=None, namespace=None):
        if getattr(self, "config_spec", None) is None:
            return super().parse_known_args(args, namespace)
        from cimloc.runconfig import parse_known_args  # --config FILE.toml: its values under the flags

        return parse_known_args(self, super().parse_known_args, args, namespace)

    def error(self, message: str):  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def configure_logging(verbose: int = 0, quiet: int = 0) -> int:
    """Send cimloc's log records and Python's warnings to stderr at the level ``-v``/``-q`` give.

    Returns the level.  Calling it again (``main`` run twice in one process) replaces the
    handler instead of adding a second one.
    """
    level = min(max(logging.WARNING + 10 * (quiet - verbose), logging.DEBUG), logging.CRITICAL)
    logging.captureWarnings(True)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("cimloc: %(levelname)s: %(message)s"))
    handler.set_name("cimloc-cli")
    for name in ("cimloc", "py.warnings"):
        lg = logging.getLogger(name)
        for h in [h for h in lg.handlers if h.get_name() == "cimloc-cli"]:
            lg.removeHandler(h)
        lg.addHandler(handler)
        lg.setLevel(level)
    if quiet:
        os.environ["CIMLOC_NO_PROGRESS"] = "1"  # inherited by worker processes too
    return level


def build_parser() -> argparse.ArgumentParser:
    import cimloc.commands as commands

    parser = _Parser(
        prog="cimloc", description="Probabilistic localization on floating-gate compute-in-memory inverter arrays."
    )
    parser.add_argument("--version", action="version", version=f"cimloc {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log messages: -v info, -vv debug (default: warnings)"
    )
    parser.add_argument(
        "-q", "--quiet", action="count", default=0, help="errors only, and no progress bars (default: warnings)"
    )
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
        configure_logging(args.verbose, args.quiet)
        log.debug("cimloc %s: %s", args.command, {k: v for k, v in vars(args).items() if k != "func"})
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        name = f"cimloc {args.command}"
        rc = args.func(args)
    except BaseException as exc:  # noqa: BLE001 (every ending becomes one line and an exit status)
        return _report(name, exc)
    finally:
        if not _signalled:  # after a signal ours stay: a late second one then ends the process with 128 + N too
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
