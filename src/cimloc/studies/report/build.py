"""Building the report page: every section, the claims table, written atomically (:func:`build_report`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cimloc
from cimloc.fileio import write_text
from cimloc.studies.provenance import git_revision
from cimloc.studies.report import chip as _chip
from cimloc.studies.report import claims as _claims
from cimloc.studies.report import evaluation as _evaluation
from cimloc.studies.report import html as _html
from cimloc.studies.report import pipeline, run_figures, sweep_figures
from cimloc.studies.report.inputs import Inputs, discover
from cimloc.studies.report.model import Claim, Section, vector_figures, write_vector_figures


@dataclass
class Report:
    """What :func:`build_report` wrote."""

    path: Path
    sections: list[Section]
    claims: list[Claim]

    @property
    def n_figures(self) -> int:
        return sum(len(s.figures) for s in self.sections)

    @property
    def missing(self) -> dict[str, list[str]]:
        return {s.key: s.missing for s in self.sections if s.missing}


def build_sections(inputs: Inputs) -> list[Section]:
    """Every section of the report, in the paper's order."""
    fig4a, *run_figs = run_figures.run_figure_sections(inputs)
    sections = [
        pipeline.device_section(),
        fig4a,
        pipeline.maps_section(inputs),
        sweep_figures.components_section(inputs),
        *run_figs,
        *pipeline.localization_sections(inputs),
        sweep_figures.precision_section(inputs),
        sweep_figures.variability_section(inputs),
        _chip.chip_section(inputs),
        sweep_figures.banks_section(inputs),
        _evaluation.weighting_section(inputs),
    ]
    known = ("precision", "variability", "components", "banks", "weighting")
    return sections + sweep_figures.other_sweeps_sections(inputs, known)


def build_report(
    paths: list[str | os.PathLike],
    out: str | os.PathLike,
    title: str = "cimloc: reproduction report",
    figure_format: str | None = None,
) -> Report:
    """Build the HTML report from the folders ``paths`` into the file ``out``.

    ``figure_format`` ``"svg"`` or ``"pdf"`` also writes every figure drawn for the report
    as a vector file into the folder ``<out stem>_figures`` beside it (figures that come
    as PNG files, such as the runs' own plots, stay PNG only).
    """
    inputs = discover(paths)
    with vector_figures(figure_format) as vectors:
        sections = build_sections(inputs)
    chip = _chip.chip_numbers(inputs)
    claims = _claims.build_claims(inputs, chip)
    page = _html.render_page(
        title,
        claims,
        sections,
        sweep_figures.inputs_table(inputs),
        {"cimloc": cimloc.__version__, "git": git_revision()[:12]},
    )
    if figure_format is not None:
        write_vector_figures(Path(out).with_name(Path(out).stem + "_figures"), sections, vectors, figure_format)
    write_text(out, page)
    return Report(Path(out), sections, claims)
