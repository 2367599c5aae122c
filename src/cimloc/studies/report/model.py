"""The report's content model: figures, sections and the paper-vs-ours claims."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from cimloc.errors import InputError


@dataclass
class Figure:
    """One embedded figure: a PNG and its caption."""

    title: str
    png: bytes
    caption: str = ""


@dataclass
class Section:
    """One section of the report (usually one figure of the paper).

    ``missing`` lists what the inputs lacked for this section; the page says so instead
    of leaving the section out silently.
    """

    key: str
    title: str
    paper: str = ""
    figures: list[Figure] = field(default_factory=list)
    tables: list[tuple[str, pd.DataFrame]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


@dataclass
class Claim:
    """One row of the paper-vs-ours table."""

    quantity: str
    paper: str
    ours: str
    status: str  # "agrees" (computed, within tolerance), "computed", "calibrated" (an input), "gap", "not measured"
    explanation: str


#: Vector formats a report's figures can be written in besides the embedded PNG.
VECTOR_FORMATS = ("svg", "pdf")
_vector: dict = {"format": None, "store": None}


def figure_png(fig, dpi: int = 110) -> bytes:
    """Render a matplotlib figure to PNG bytes and close it.

    Inside :func:`vector_figures` the figure is also rendered in the vector format, kept
    under its PNG bytes.
    """
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    png = buf.getvalue()
    if _vector["format"] is not None:
        vec = io.BytesIO()
        fig.savefig(vec, format=_vector["format"], bbox_inches="tight")
        _vector["store"][png] = vec.getvalue()
    plt.close(fig)
    return png


@contextlib.contextmanager
def vector_figures(fmt: str | None) -> Iterator[dict]:
    """While open, :func:`figure_png` also renders each figure as ``fmt`` (``svg``/``pdf``; ``None``: off).

    Yields the store ``{png bytes: vector bytes}``.
    """
    if fmt is not None and fmt not in VECTOR_FORMATS:
        raise InputError(f"{fmt!r}; expected one of {list(VECTOR_FORMATS)}", field="--figure-format")
    store: dict = {}
    _vector.update(format=fmt, store=store)
    try:
        yield store
    finally:
        _vector.update(format=None, store=None)


def write_vector_figures(folder: Path, sections: list[Section], store: dict, fmt: str) -> list[Path]:
    """Write the vector form of every figure in ``store`` as ``folder/<section>-<n>.<fmt>`` (atomically)."""
    from cimloc.outdirs import atomic_dir

    written = []
    with atomic_dir(folder) as tmp:
        for sec in sections:
            for n, f in enumerate(sec.figures, start=1):
                if f.png in store:
                    name = f"{sec.key}-{n}.{fmt}"
                    (tmp / name).write_bytes(store[f.png])
                    written.append(folder / name)
    return written


def missing_sweep(kind: str, example: str) -> str:
    """What a section says when no ``kind`` sweep is among the report's inputs, with the command that makes one."""
    return f"no {kind} sweep among the inputs (run `{example}` and pass its folder)"


def sweep_section(
    inputs, kind: str, example: str, key: str, title: str, paper: str = ""
) -> tuple[Section, pd.DataFrame | None]:
    """A section drawn from the ``kind`` sweep's rows of ``inputs`` (:class:`~cimloc.studies.report.inputs.Inputs`).

    Returns ``(section, rows)``; with no such sweep among the inputs, ``rows`` is ``None``
    and the section says so, with ``example``, the command that makes one (:func:`missing_sweep`).
    """
    sec = Section(key, title, paper=paper)
    df = inputs.kind(kind)
    if df.empty:
        sec.missing.append(missing_sweep(kind, example))
        return sec, None
    return sec, df
