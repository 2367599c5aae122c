"""Run configuration files: ``--config FILE.toml`` in, the resolved ``config.toml`` beside the results out.

A configuration file holds a command's options by their long flag names (``cim-mode =
"banked"``; ``cim_mode`` is accepted too), with TOML's types: strings, integers, floats,
booleans (``kld = true`` for a flag).  Flags given on the command line override the file,
and the file overrides the defaults.  A key the command does not know, or a value of the
wrong type or outside the choices, stops the command with one line naming the file and the
key (exit status 2).

After a successful run the command writes the fully resolved settings (flags, file and
defaults together; paths made absolute) as ``config.toml`` into its output, with the
versions of the libraries the numbers depend on in a ``[versions]`` table, so that::

    cimloc localize --config runs/a/config.toml -o runs/b

gives the same numbers as the run that wrote it.  Reading a file written by other versions
logs a warning (the numbers may differ), nothing more.

The module is imported when a parser is built, so it imports nothing heavy.
"""

from __future__ import annotations

import argparse
import importlib.metadata as metadata
import logging
import math
import os
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cimloc.errors import InputError

log = logging.getLogger(__name__)

#: Distributions whose versions a written config records (the first installed name of each entry).
KEY_DEPENDENCIES: dict[str, tuple[str, ...]] = {
    "cimloc": ("cimloc",),
    "numpy": ("numpy",),
    "numba": ("numba",),
    "scipy": ("scipy",),
    "open3d": ("open3d-cpu", "open3d"),
}
#: Keys of a config file that are not options.
RESERVED = ("command", "kind", "versions")


class ConfigError(InputError):
    """A configuration file that cannot be read, or holds an unknown key or a value of the wrong type."""


@dataclass
class ConfigSpec:
    """How one command reads and writes its configuration.

    Attributes
    ----------
    command, kind : str
        ``"localize"``; and for a sweep, its kind (both recorded in the file and checked on reading).
    output : callable
        ``output(args) -> Path`` of the ``config.toml`` to write after a successful run.
    resolve : dict
        Option name -> ``fn(args)``, the value to record for an option left at None whose
        default is resolved later (a sweep's results folder).
    paths : tuple of str
        Options taking a string that may name a file or folder (``localize --dataset``:
        a folder or ``synthetic``): recorded as absolute paths when they name one that exists.
        Options of type ``Path`` always are.
    """

    command: str
    output: Callable[[argparse.Namespace], Path]
    kind: str | None = None
    resolve: dict[str, Callable[[argparse.Namespace], Any]] = field(default_factory=dict)
    paths: tuple[str, ...] = ()


def add_config_option(
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace], int],
    spec: ConfigSpec,
) -> None:
    """Give ``parser`` the ``--config FILE.toml`` option and make ``run`` write the resolved config after success.

    Call it last in a command's ``register``: the options the file may set are the
    parser's options at parse time.
    """
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="read the options from this TOML file (keys are the long option names; flags given here "
        "override it); the resolved settings are written as config.toml beside the results",
    )
    parser.config_spec = spec
    parser.set_defaults(func=_Recorded(run, parser, spec))


class _Recorded:
    """``run(args)``, then the resolved config written where ``spec.output`` says (after success only)."""

    def __init__(self, run, parser, spec: ConfigSpec):
        self.run, self.parser, self.spec = run, parser, spec
        self.__doc__ = getattr(run, "__doc__", None)

    def __call__(self, args: argparse.Namespace) -> int:
        # resolved before the run, so that after it only one small atomic write is left to do
        path = Path(self.spec.output(args))
        text = config_text(path, resolved_settings(self.parser, args, self.spec), self.spec)
        rc = self.run(args)
        if not rc:
            log.info("wrote %s", _write(path, text))
        return rc


# --------------------------------------------------------------------------- the parser's options


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Option name (the first long flag without ``--``) -> action, for every option a file may set."""
    out = {}
    for a in parser._actions:
        if a.dest in (argparse.SUPPRESS, "help", "config", "version") or not a.option_strings:
            continue
        if isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            continue
        longs = [s for s in a.option_strings if s.startswith("--")]
        out[(longs or a.option_strings)[0].lstrip("-")] = a
    return out


def _is_flag(action: argparse.Action) -> bool:
    return isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction))


def _coerce(path: Path, key: str, action: argparse.Action, value: Any) -> Any:
    """The file's ``value`` for ``action`` as the parser's default would be; ConfigError when it cannot be."""

    def bad(expected: str):
        return ConfigError(f"{value!r} ({type(value).__name__}); expected {expected}", path=path, field=key)

    if _is_flag(action) or isinstance(action, argparse._CountAction):
        kind = bool if _is_flag(action) else int
        if type(value) is not kind:
            raise bad("true or false" if kind is bool else "an integer")
        return value
    if action.nargs not in (None, argparse.OPTIONAL):
        if not isinstance(value, list):
            raise bad(f"a list (the option takes {action.nargs} values)")
        if isinstance(action.nargs, int) and len(value) != action.nargs:
            raise bad(f"a list of {action.nargs} values")
        return [_scalar(path, key, action, v) for v in value]
    return _scalar(path, key, action, value)


def _scalar(path: Path, key: str, action: argparse.Action, value: Any) -> Any:
    def bad(expected: str):
        return ConfigError(f"{value!r} ({type(value).__name__}); expected {expected}", path=path, field=key)

    t = action.type
    if t is int:
        if type(value) is not int:
            raise bad("an integer")
    elif t is float:
        if type(value) not in (int, float):
            raise bad("a number")
        value = float(value)
    elif isinstance(value, (bool, int, float, list, dict)) or not isinstance(value, str):
        raise bad("a string")
    elif t is not None:
        try:
            value = t(value)
        except (TypeError, ValueError, argparse.ArgumentTypeError) as exc:
            raise bad(f"a value the option accepts ({exc})") from None
    if action.choices is not None and value not in action.choices:
        raise bad(f"one of {', '.join(map(str, action.choices))}")
    return value


# --------------------------------------------------------------------------- reading


def read_config(path: str | os.PathLike, parser: argparse.ArgumentParser, spec: ConfigSpec) -> dict[str, Any]:
    """The file's options as ``{dest: value}`` for ``parser``, checked (ConfigError naming the key otherwise)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("configuration file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot be read: {exc}", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", path=path) from None
    if "kind" in data and spec.kind is None:
        raise ConfigError("unknown key (only sweep files have a kind)", path=path, field="kind")
    for key, want, what in (("command", spec.command, "cimloc"), ("kind", spec.kind, "cimloc sweep")):
        got = data.get(key)
        if got is not None and got != want:
            raise ConfigError(f"this file is for {what} {got}, not {what} {want}", path=path, field=key)
    _check_versions(path, data.get("versions"))
    options = _options(parser)
    out = {}
    for key, value in data.items():
        if key in RESERVED:
            continue
        name = key.replace("_", "-")
        action = options.get(name) or options.get(key)
        if action is None:
            raise ConfigError(
                f"unknown key for cimloc {_title(spec)}; known: {', '.join(sorted(options))}", path=path, field=key
            )
        if action.dest in out:
            raise ConfigError("given twice (with - and with _)", path=path, field=key)
        out[action.dest] = _coerce(path, key, action, value)
    return out


def _check_versions(path: Path, versions) -> None:
    if versions is None:
        return
    if not isinstance(versions, dict):
        raise ConfigError("expected a table of distribution = version", path=path, field="versions")
    now = dependency_versions()
    differ = [f"{k} {v} (now {now[k]})" for k, v in versions.items() if k in now and now[k] != v]
    if differ:
        log.warning("%s was written with other versions: %s; the numbers may differ", path, ", ".join(differ))


def parse_known_args(parser: argparse.ArgumentParser, parse, args, namespace):
    """``parse(args, namespace)`` with the ``--config`` file's values as defaults (flags still win).

    A first pass (every option optional) finds ``--config``; its values become the parser's
    defaults, options the file gives stop being required, and the second pass parses for real.
    """
    spec: ConfigSpec = parser.config_spec
    required = [a for a in parser._actions if a.required]
    for a in required:
        a.required = False
    try:
        first, _ = parse(args, None)
    finally:
        for a in required:
            a.required = True
    path = getattr(first, "config", None)
    if path is not None:
        try:
            values = read_config(path, parser, spec)
        except ConfigError as exc:
            parser.error(str(exc))
        parser.set_defaults(**values)
        for a in required:
            if a.dest in values:
                a.required = False
    return parse(args, namespace)


# --------------------------------------------------------------------------- writing


def dependency_versions() -> dict[str, str]:
    """Installed versions of :data:`KEY_DEPENDENCIES` (``"not installed"`` for a missing one)."""
    out = {}
    for key, names in KEY_DEPENDENCIES.items():
        for name in names:
            try:
                out[key] = metadata.version(name)
                break
            except metadata.PackageNotFoundError:
                continue
        else:
            out[key] = "not installed"
    if out["cimloc"] == "not installed":  # run from a source tree
        from cimloc import __version__

        out["cimloc"] = __version__
    return out


def resolved_settings(parser: argparse.ArgumentParser, args: argparse.Namespace, spec: ConfigSpec) -> dict[str, Any]:
    """Every option of ``parser`` as the run used it, by option name; None (unset) left out, paths absolute."""
    out: dict[str, Any] = {}
    for name, action in _options(parser).items():
        value = getattr(args, action.dest, None)
        if value is None and name in spec.resolve:
            value = spec.resolve[name](args)
        if value is None:
            continue
        if isinstance(value, Path) or (name in spec.paths and isinstance(value, str) and os.path.exists(value)):
            value = str(Path(value).resolve())
        elif isinstance(value, tuple):
            value = list(value)
        out[name] = value
    return out


def config_text(path: str | os.PathLike, settings: dict[str, Any], spec: ConfigSpec) -> str:
    """The TOML text of ``settings`` (from :func:`resolved_settings`) with the command, kind and versions."""
    head = {"command": spec.command, **({"kind": spec.kind} if spec.kind else {})}
    return (
        f"# cimloc {_title(spec)}: the resolved settings of the run whose results are beside this file.\n"
        f"# Re-run it with: cimloc {_title(spec)} --config {path} (flags given there override the file).\n"
        + dumps({**head, **settings, "versions": dependency_versions()})
    )


def write_config(path: str | os.PathLike, settings: dict[str, Any], spec: ConfigSpec) -> Path:
    """Write :func:`config_text` to ``path`` atomically."""
    return _write(Path(path), config_text(path, settings, spec))


def _write(path: Path, text: str) -> Path:
    from cimloc.fileio import write_text
    from cimloc.outdirs import MARKER, add_file

    if (path.parent / MARKER).is_file():  # a cimloc output folder: the file is listed as cimloc's own
        return add_file(path.parent, path.name, text)
    return write_text(path, text)


def _title(spec: ConfigSpec) -> str:
    return f"{spec.command} {spec.kind}" if spec.kind else spec.command


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _string(s: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters (DEL too) escaped."""
    return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if c < " " or c == "\x7f" else c) for c in s) + '"'


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest round-trip form: '0.01', '1e-05', '2.0'
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    raise TypeError(f"{where}: {type(v).__name__} cannot be written to TOML")


def dumps(data: dict[str, Any]) -> str:
    """TOML text of ``data``: top-level keys of str/int/float/bool/list values, then one table per dict value.

    Tables may nest; ``tomllib.loads(dumps(d)) == d`` for such data.
    """
    lines: list[str] = []
    _table(data, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(data: dict[str, Any], prefix: list[str], lines: list[str]) -> None:
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    if prefix and (any(not isinstance(v, dict) for v in data.values()) or not tables):
        lines += ["", "[" + ".".join(_key(p) for p in prefix) + "]"]
    for k, v in data.items():
        if not isinstance(v, dict):
            lines.append(f"{_key(k)} = {_value(v, '.'.join([*prefix, k]))}")
    for k, v in tables.items():
        _table(v, [*prefix, k], lines)
