"""The CLI's help: no numerical library imported to build it, plain text, every default shown.

Timings are in ``benchmarks/bench_cli.py``; here only what the help imports and says.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from cimloc.cli import HelpFormatter, build_parser, plain_text

HEAVY = ("numba", "pandas", "scipy", "dask", "distributed", "open3d", "matplotlib", "pyarrow")


def _walk(parser: argparse.ArgumentParser):
    """Every parser under ``parser`` (itself first), with its deferred parts built."""
    parser.complete()
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _walk(sub)


def test_parser_and_every_help_import_no_numerical_library():
    code = (
        "import argparse, json, sys\n"
        "from cimloc.cli import build_parser\n"
        "def walk(p):\n"
        "    p.complete()\n"
        "    yield p\n"
        "    for a in p._actions:\n"
        "        if isinstance(a, argparse._SubParsersAction):\n"
        "            for s in a.choices.values():\n"
        "                yield from walk(s)\n"
        "texts = {p.prog: p.format_help() for p in walk(build_parser())}\n"
        f"print(json.dumps({{'heavy': [m for m in {HEAVY!r} if m in sys.modules], 'n': len(texts)}}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["heavy"] == []
    assert got["n"] >= 15  # cimloc, its 9 commands, the sweep kinds


@pytest.mark.parametrize("argv", [["--help"], ["localize", "--help"], ["sweep", "--help"], ["sweep", "banks", "-h"]])
def test_help_as_run_imports_no_numerical_library(argv):
    r = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "cimloc", *argv], capture_output=True, text=True, check=True
    )
    imported = {line.split("|")[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")}
    assert "cimloc.cli" in imported
    top = {m.split(".")[0] for m in imported}
    assert not top & set(HEAVY), sorted(top & set(HEAVY))
    assert "usage: cimloc" in r.stdout


def test_no_markup_and_defaults_shown_in_every_help():
    for parser in _walk(build_parser()):
        text = parser.format_help()
        assert "`" not in text, parser.prog
        assert "::" not in text, parser.prog
        fmt = parser._get_formatter()
        for action in parser._actions:
            if not action.option_strings or not action.help or action.help is argparse.SUPPRESS:
                continue
            d = action.default
            if d is None or d is False or d is argparse.SUPPRESS:
                continue
            line = fmt._expand_help(action)
            assert "default" in line.lower(), (parser.prog, action.option_strings, line)


def test_every_option_has_help():
    for parser in _walk(build_parser()):
        for action in parser._actions:
            if action.option_strings and action.help is not argparse.SUPPRESS:
                assert action.help, (parser.prog, action.option_strings)


def test_default_is_appended_unless_the_help_says_it():
    p = argparse.ArgumentParser(formatter_class=HelpFormatter)
    p.add_argument("--a", type=int, default=3, help="a count")
    p.add_argument("--b", type=int, default=0, help="zero is a default too")
    p.add_argument("--c", default="x", help="letter (default: x, the first)")
    p.add_argument("--d", default=None, help="nothing")
    p.add_argument("--e", action="store_true", help="a flag")
    p.add_argument("--f", type=float, default=0.0, help="offset")
    text = " ".join(p.format_help().split())
    assert "a count (default: 3)" in text
    assert "zero is a default too --c" in text  # says "default" itself: nothing appended
    assert "(default: x, the first)" in text and "(default: x)" not in text
    assert "nothing --e" in text and "a flag --f" in text
    assert "offset (default: 0.0)" in text


def test_plain_text_removes_docstring_markup():
    doc = "``cimloc map``: see :func:`~cimloc.datasets.fuse_frames` and :mod:`cimloc.studies.spec`.\n\nExamples::\n"
    assert plain_text(doc) == "cimloc map: see fuse_frames and cimloc.studies.spec.\n\nExamples:\n"
    assert plain_text(":class:`the filter <cimloc.localize.filter.ParticleFilter>`") == "the filter"


def test_description_paragraphs_refilled_and_examples_kept():
    p = argparse.ArgumentParser(
        prog="x",
        formatter_class=HelpFormatter,
        description="A first\nparagraph   of ``words``.\n\nExamples::\n\n    x --a 1 \\\n        --b 2\n",
    )
    text = p.format_help()
    assert "A first paragraph of words." in text
    assert "Examples:\n\n    x --a 1 \\\n        --b 2" in text


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {o: a for a in parser._actions for o in a.option_strings}


def test_parser_choices_and_defaults_are_the_librarys():
    """The map and localize parsers show the library's own choices and defaults, read from their homes."""
    from cimloc.cim import modes
    from cimloc.datasets import layouts
    from cimloc.localize import config, pipeline, resampling

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    loc, mp = _options(sub["localize"]), _options(sub["map"])
    assert loc["--backend"].choices == list(pipeline.BACKENDS)
    assert loc["--cim-mode"].choices == mp["--cim-mode"].choices == list(modes.CIM_MODES)
    assert mp["--model"].choices == list(modes.MODELS)
    assert loc["--components"].default == modes.DEFAULT_COMPONENTS
    assert mp["--components"].default is None  # cimloc map sizes an HMGM by its surface (maps.init)
    assert (mp["--sigma-m"].default, mp["--alpha-m"].default, mp["--tile-m"].default) == (
        modes.PAPER_SIGMA_M,
        modes.PAPER_ALPHA_M,
        modes.BANK_TILE_M,
    )
    assert loc["--format"].choices == mp["--format"].choices == list(layouts.FOLDER_LAYOUTS)
    assert loc["--weighting"].choices == list(config.WEIGHTINGS)
    # the settings' resampling names (light) are the resamplers' (compiled) table
    assert loc["--resampler"].choices == list(config.RESAMPLING_METHODS) == list(resampling.RESAMPLERS)
    d = config.FilterConfig()
    assert (loc["--pixels"].default, loc["--weighting"].default, loc["--resampler"].default) == (
        d.pixels.per_frame,
        d.weighting.rule,
        d.resampling.method,
    )


def test_sweep_kinds_complete_only_when_chosen():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sweep = sub.choices["sweep"]
    assert not any(isinstance(a, argparse._SubParsersAction) for a in sweep._actions)
    args = parser.parse_args(["sweep", "kmeans-check", "--k", "1,2"])
    assert args.kind == "kmeans-check" and args.k == "1,2"
