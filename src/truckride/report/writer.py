"""``write_report``: the report of a results folder, as HTML and Markdown.

It reads only files (:mod:`truckride.report.contract`); it runs no physics, so a report can be
rebuilt from a copied results folder.
"""
from __future__ import annotations

import html
from pathlib import Path

from truckride.errors import ParameterError
from truckride.report.contract import load_results
from truckride.report.document import CSS, Figure, Section, pre_html, pre_md, render_html, render_md
from truckride.report.sections import (conclusion, infeasible_warning, section_bands, section_designs,
                                       section_fronts, section_limits, section_margins, section_modes,
                                       section_parallel, section_problem, section_provenance, section_search)


def write_report(results_dir: str | Path, title: str | None = None) -> tuple[Path, Path]:
    """Write ``report.html`` (self-contained) and ``report.md`` for a results folder.

    Parameters
    ----------
    results_dir : str or Path
        A folder following the contract in this module's docstring.
    title : str, optional
        Default: the study's name.

    Returns
    -------
    (Path, Path)
        The HTML and Markdown paths. Figures are also written to ``figures/*.png``.
    """
    from truckride.runlock import write_bytes_atomic, write_text_atomic  # a kill never leaves half a report
    d = Path(results_dir)
    if not d.is_dir():
        raise ParameterError("results_dir", str(d), "must be an existing results folder")
    data = load_results(d)
    study = data["study"]
    title = title or f"truckride study: {study.get('name', d.name)}"
    sections, figures = _sections(data)
    fig_dir = d / "figures"
    fig_dir.mkdir(exist_ok=True)
    for f in figures:
        write_bytes_atomic(fig_dir / f"{f.name}.png", f.png)
    md, body = _page(data, title, sections)
    html_path = d / "report.html"
    md_path = d / "report.md"
    write_text_atomic(html_path, "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
                         "<meta name='viewport' content='width=device-width, initial-scale=1'>"
                         f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
                         + "\n".join(body) + "\n</body></html>\n")
    write_text_atomic(md_path, "\n".join(md).rstrip() + "\n")
    return html_path, md_path


def _sections(data) -> tuple[list[Section], list[Figure]]:
    """Every section the results folder has inputs for, in report order, and their figures."""
    from truckride.report.sections_uq import SECTIONS as UQ_SECTIONS   # present only where the study ran them
    from truckride.study import acceptance, changes
    from truckride.study.verification import report_section
    sections: list[Section] = []
    figures: list[Figure] = []
    for make in (section_problem, section_designs, changes.report_section, section_limits, section_fronts,
                 section_parallel, section_bands, acceptance.report_section, report_section, section_margins,
                 section_modes, *UQ_SECTIONS, section_search, section_provenance):
        out = make(data)
        if out is None:
            continue
        sec, figs = out if isinstance(out, tuple) else (out, [])
        sections.append(sec)
        figures += figs
    return sections, figures


def _page(data, title: str, sections: list[Section]) -> tuple[list[str], list[str]]:
    """Markdown lines and HTML body: title, warnings, description, conclusion, then the sections."""
    from truckride.study import acceptance
    from truckride.study.verification import report_flags
    study = data["study"]
    summary = conclusion(data)
    warning = infeasible_warning(data)
    warnings = acceptance.report_flags(data) + report_flags(data)
    desc = study.get("description", "")
    md = [f"# {title}", ""]
    if warning:
        md += ["> **No feasible design.** " + warning, ""]
    for w in warnings:   # one quote block each: consecutive quote lines would run together
        md += [f"> **Warning.** {w}", ""]
    if desc:
        md += [desc, ""]
    md += ["**Conclusion.** " + " ".join(summary), ""]
    body = [f"<h1>{html.escape(title)}</h1>"]
    if warning:
        body.append("<div class='infeasible'><p><b>No feasible design.</b> " + html.escape(warning) + "</p></div>")
    body += [f"<p class='warning'><b>Warning.</b> {html.escape(w)}</p>" for w in warnings]
    if desc:
        body.append(f"<p>{html.escape(desc)}</p>")
    box = "infeasible" if warning else "conclusion"
    body.append(f"<div class='{box}'><p><b>Conclusion.</b> " + html.escape(" ".join(summary))
                + "</p></div>")
    for sec in sections:
        md += [f"## {sec.title}", ""] + render_md(pre_md(sec.blocks), "figures")
        body += [f"<h2>{html.escape(sec.title)}</h2>"] + render_html(pre_html(sec.blocks))
    return md, body
