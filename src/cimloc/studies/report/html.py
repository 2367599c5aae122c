"""The report as one self-contained HTML file: figures embedded as base64 PNG data URIs.

No external resource is referenced (no stylesheet, font, script or image from outside),
so the file opens offline and can be mailed as it is.  A small inline script counts the
figures that the browser decoded and writes the count into ``data-figures-rendered`` on
the body, which the headless-browser test reads back.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html

import numpy as np
import pandas as pd

from cimloc.fileio import HTML_GENERATOR
from cimloc.studies.report.model import Claim, Section

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em} h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em} th,td{border:1px solid #ccc;padding:.25em .5em;
text-align:left;vertical-align:top} th{background:#f2f2f2}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.agrees{background:#e7f6e7} .gap{background:#fff3d6} .not-measured{background:#eee}
.computed{background:#e8f0fb} .calibrated{background:#f3e8fb}
.missing{color:#8a4b00;background:#fff7e6;border-left:4px solid #e0a040;padding:.4em .7em}
figure{margin:1em 0} figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555} .paper{font-style:italic;color:#444} .meta{color:#666;font-size:.85em}
nav a{margin-right:.8em}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var ok = 0, imgs = document.querySelectorAll('figure img');
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  document.body.setAttribute('data-figures-rendered', String(ok));
});
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def table_html(df: pd.DataFrame, caption: str = "", table_id: str = "") -> str:
    """A DataFrame as an HTML table (numbers right-aligned, 4 significant digits)."""
    tid = f' id="{_e(table_id)}"' if table_id else ""
    out = [f"<table{tid}>"]
    if caption:
        out.append(f"<caption>{_e(caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{_e(c)}</th>" for c in df.columns) + "</tr>")
    for _, row in df.iterrows():
        cells = []
        for v in row:
            num = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            cells.append(f'<td class="num">{_e(_fmt(v))}</td>' if num else f"<td>{_e(_fmt(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def claims_html(claims: list[Claim]) -> str:
    rows = [
        '<table id="paper-vs-ours">',
        "<tr><th>quantity</th><th>paper</th><th>ours</th><th>status</th><th>why they differ / agree</th></tr>",
    ]
    for c in claims:
        cls = c.status.replace(" ", "-")
        rows.append(
            f'<tr class="{_e(cls)}"><td>{_e(c.quantity)}</td><td>{_e(c.paper)}</td>'
            f"<td>{_e(c.ours)}</td><td>{_e(c.status)}</td><td>{_e(c.explanation)}</td></tr>"
        )
    rows.append("</table>")
    return "\n".join(rows)


def section_html(sec: Section) -> str:
    out = [f'<section id="{_e(sec.key)}">', f"<h2>{_e(sec.title)}</h2>"]
    if sec.paper:
        out.append(f'<p class="paper">Paper: {_e(sec.paper)}</p>')
    for m in sec.missing:
        out.append(f'<p class="missing">Missing data: {_e(m)}</p>')
    for f in sec.figures:
        b64 = base64.b64encode(f.png).decode("ascii")
        out.append(
            f'<figure><img alt="{_e(f.title)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{_e(f.title)}. {_e(f.caption)}</figcaption></figure>"
        )
    for caption, df in sec.tables:
        out.append(table_html(df, caption))
    for n in sec.notes:
        out.append(f"<p>{_e(n)}</p>")
    out.append("</section>")
    return "\n".join(out)


def render_page(
    title: str, claims: list[Claim], sections: list[Section], inputs: pd.DataFrame, meta: dict[str, str]
) -> str:
    """The whole page."""
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    nav = " ".join(f'<a href="#{_e(s.key)}">{_e(s.key)}</a>' for s in sections)
    meta_line = ", ".join(f"{_e(k)} {_e(v)}" for k, v in meta.items())
    body = [
        f"<h1>{_e(title)}</h1>",
        f'<p class="meta">Generated {now}; {meta_line}</p>',
        f'<nav><a href="#claims">claims</a> {nav}</nav>',
        '<section id="claims"><h2>The paper\'s numbers beside ours</h2>',
        claims_html(claims),
        "</section>",
    ]
    body += [section_html(s) for s in sections]
    body += ['<section id="inputs"><h2>Inputs</h2>', table_html(inputs, table_id="inputs-table"), "</section>"]
    n_fig = sum(len(s.figures) for s in sections)
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">{HTML_GENERATOR}'
        f'<meta name="viewport" content="width=device-width,initial-scale=1"><title>{_e(title)}</title>'
        f'<style>{_CSS}</style></head>\n<body data-figures="{n_fig}">\n'
        + "\n".join(body)
        + f"\n<script>{_SCRIPT}</script>\n</body></html>\n"
    )
