"""``cimloc report DIR... -o report.html``: one self-contained HTML report.

Every reproduced figure (Fig. 3b-e, 4a-c, 7, 8, 9, 10, 11, 12, and the banked-array study),
embedded as PNG (with --figure-format svg|pdf also written as vector files), and the
table of the paper's numbers beside ours, each gap explained.
DIR are sweep results folders (``cimloc sweep``) and/or localization runs
(``cimloc localize -o DIR``), searched a few levels deep.
"""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="write the HTML report (figures + paper-vs-ours table)",
        description=__doc__,
    )
    p.add_argument("inputs", nargs="+", type=Path, metavar="DIR", help="sweep folders and/or run folders")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("outputs/report.html"),
        help="the HTML file to write (default: %(default)s)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output file that cimloc did not write (a file cimloc wrote is replaced without it)",
    )
    p.add_argument("--title", default="cimloc: reproduction report", help="title of the report page")
    p.add_argument(
        "--figure-format",
        choices=["png", "svg", "pdf"],
        default="png",
        help="png: figures embedded in the page only; svg / pdf: also each drawn figure as a vector file in "
        "<out stem>_figures/ beside the page (default: %(default)s)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from cimloc.fileio import HTML_KIND
    from cimloc.outdirs import check_output_file
    from cimloc.studies.report import build_report

    # before reading the inputs and drawing the figures; a report cimloc wrote may be replaced
    check_output_file(args.out, overwrite=args.overwrite, kinds=(HTML_KIND,))
    fmt = None if args.figure_format == "png" else args.figure_format
    rep = build_report(args.inputs, args.out, title=args.title, figure_format=fmt)
    missing = ", ".join(rep.missing) or "none"
    print(f"report: {rep.n_figures} figures, {len(rep.claims)} claims -> {rep.path} (sections missing data: {missing})")
    return 0
