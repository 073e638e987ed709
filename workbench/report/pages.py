"""The report's pages as HTML: the badges of verdicts, the tables drawn from the JSON
documents (every key shown: a metric added later appears by itself), Table 3 beside the
shipped fit, the comparison, an executed notebook's page and the front page.
"""

from __future__ import annotations

import html
import json
from importlib import resources
from pathlib import Path

from workbench.report.math_text import plain_math, plain_reason

__all__ = ["FIT_LABEL", "compare_html", "index_html", "notebook_html", "shipped_fit", "table3_html"]

#: Badge class of each verdict word: derivations (holds, holds-if, fails, not-established),
#: claims checked on numbers (true, FALSE), constraints (ok, VIOLATED). Others are grey.
_BADGES = {"holds": "pass", "true": "pass", "ok": "pass", "holds-if": "cond",
           "fails": "fail", "false": "fail", "violated": "fail", "diverged": "fail",
           "not-established": "open"}
_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72em; margin: 1.5em auto;
       padding: 0 1em; line-height: 1.45; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.8em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f2f2f2; text-align: left; } td.num { text-align: right;
     font-variant-numeric: tabular-nums; white-space: nowrap; }
table.wide { display: block; overflow-x: auto; }
.badge { display: inline-block; padding: 0 0.45em; border-radius: 0.6em; font-size: 0.85em;
         font-weight: 600; white-space: nowrap; color: #fff; background: #777; }
.badge.pass { background: #2e7d32; } .badge.cond { background: #1565c0; }
.badge.fail { background: #c62828; } .badge.open { background: #b26a00; }
.note { background: #fff4d6; border-left: 4px solid #b26a00; padding: 0.4em 0.8em; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto;
         border: 1px solid #ddd; } figcaption { font-size: 0.92em; color: #444; }
nav a { margin-right: 0.8em; } code { font-size: 0.92em; }
"""


def _badge(word: str) -> str:
    """A verdict word as a coloured badge (the word itself is the text: no colour only)."""
    kind = _BADGES.get(str(word).lower(), "other")
    return f'<span class="badge {kind}">{html.escape(str(word))}</span>'


def _value(value, scale: float = 1.0) -> tuple[str, bool]:
    """A table cell of any JSON value: its HTML and whether it is a number."""
    if value is None:
        return "—", False
    if isinstance(value, bool):
        return _badge("ok" if value else "VIOLATED"), False
    if isinstance(value, int | float):
        return f"{value * scale:.4g}", True
    if isinstance(value, list | tuple):
        return html.escape(", ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                     for v in value)), False
    if isinstance(value, dict):
        return html.escape("; ".join(f"{k} = {v}" for k, v in value.items())), False
    return html.escape(str(value)), False


def _html_table(head: list[str], rows: list[list[tuple[str, bool]]],
                wide: bool = False) -> str:
    """``head`` (HTML) and rows of (HTML, numeric) cells as an HTML table."""
    cells = "\n".join("<tr>" + "".join(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>"
                                       for c, num in row) + "</tr>" for row in rows)
    heads = "".join(f"<th>{h}</th>" for h in head)
    thead = f"<thead><tr>{heads}</tr></thead>" if any(head) else ""
    return (f'<table{" class=wide" if wide else ""}>{thead}'
            f"<tbody>\n{cells}\n</tbody></table>")


def _flat(row: dict, skip=()) -> dict:
    """Nested dicts of a JSON row as one level: ``{"metrics": {"a": 1}}`` → ``{"a": 1}``
    (a name that would repeat keeps its parent: ``metrics.a``)."""
    out = {}
    for key, value in row.items():
        if key in skip:
            continue
        if isinstance(value, dict):
            for sub, v in _flat(value).items():
                plain = sub == key or (sub not in out and sub not in row)
                out[sub if plain else f"{key}.{sub}"] = v
        else:
            out[key] = value
    return out


def _columns(rows: list[dict]) -> list[str]:
    """Every key of ``rows`` in order of first appearance: unknown keys are shown too."""
    return list(dict.fromkeys(k for row in rows for k in row))


def _label(controller: str) -> str:
    from workbench.controllers.registry import CONTROLLERS
    return CONTROLLERS[controller].label if controller in CONTROLLERS else controller


def _road_label(road: str) -> str:
    from workbench.explore.scenarios import ROAD_LABELS
    return ROAD_LABELS.get(road, road)


def _generic_table(rows: list[dict], known: dict[str, tuple[str, float]]) -> str:
    """Rows of flat JSON dicts as a table: ``known`` keys with their header and scale, the
    others under their own names (a metric added later shows up by itself)."""
    names = {"controller": _label, "road": _road_label}
    head, body = [], []
    columns = _columns(rows)
    for key in columns:
        header, _ = known.get(key, (f"<code>{html.escape(key)}</code>", 1.0))
        head.append(header)
    for row in rows:
        cells = []
        for key in columns:
            value = row.get(key)
            if key in names and isinstance(value, str):
                cells.append((html.escape(names[key](value)), False))
            elif key == "gap_percent" and isinstance(value, float):
                cells.append((f"{value:+.1f}", True))
            else:
                cells.append(_value(value, known.get(key, ("", 1.0))[1]))
        body.append(cells)
    return _html_table(head, body, wide=len(columns) > 7)


def shipped_fit() -> dict | None:
    """The shipped result of ``workbench calibrate`` (``gain_fit.json``, its provenance
    inside), or None if the package has none."""

    from workbench.paper.gain_fit import CACHED_RESULT
    try:
        text = (resources.files("workbench.paper") / CACHED_RESULT).read_text(encoding="utf-8")
        return json.loads(text)
    except (OSError, ValueError):
        return None


#: The label of the fitted column: what it is, and what it is not.
FIT_LABEL = "fit (not the paper's parameters)"


def _fit_note(fit: dict) -> str:
    """Where the fitted column comes from: the best point, its provenance, staleness."""
    from workbench.paper.gain_fit import source_hash
    prov = fit.get("provenance", {})
    best = fit["best"]
    p = best["parameters"]
    shown = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                      for k, v in p.items())
    stale = prov.get("source_hash") != source_hash()
    commit = prov.get("git_commit") or "no git commit"
    if prov.get("git_dirty"):
        commit += " (with uncommitted changes)"
    return (
        f"<p>Fit columns: {html.escape(FIT_LABEL)} — the best point of the Table 2 inverse "
        "problem (<code>workbench calibrate</code>), a fit to the paper's four controlled "
        "cells, not the paper's parameters (Table 2 is missing); the workbench's defaults "
        f"stay the stand-ins. Parameters: {html.escape(shown)}; squared relative gap "
        f"{_value(best['objective'])[0]} (stand-ins {_value(fit['defaults']['objective'])[0]}); "
        f"{fit['evaluations']} parameter sets. Passive and the other laws do not depend on "
        "these parameters (—). Provenance of the shipped result: "
        f"<code>{html.escape(str(prov.get('command', 'unknown')))}</code>, workbench "
        f"{html.escape(str(prov.get('workbench_version', '?')))}, commit "
        f"{html.escape(commit)}, {html.escape(str(prov.get('date', '?')))}, source hash "
        f"<code>{html.escape(str(prov.get('source_hash', 'none'))[:12])}</code>"
        + (f" — {_badge('STALE')}: the calibrate and simulation sources changed since this "
           "fit was made (rerun <code>workbench calibrate --out</code>)" if stale else "")
        + ".</p>")


def table3_html(doc: dict, fit: dict | bool | None = None) -> str:
    """Table 3 (``Table3.to_dict()``) as HTML: the cells, the reductions, the findings.

    ``fit``: a ``calibrate`` result (default: the shipped one, :func:`shipped_fit`; False:
    none) — its best point's cells and gaps are two columns beside the stand-ins', labelled
    :data:`FIT_LABEL`, with the result's provenance under the table."""
    from workbench.sim.metrics import COMFORT_KEYS
    known = {"controller": ("Controller", 1.0), "road": ("Road", 1.0),
             "paper": ("Paper: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "workbench": ("Workbench, stand-ins: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "gap_percent": ("Gap [%]", 1.0),
             "fit": (f"Workbench, {html.escape(FIT_LABEL)}: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "fit_gap_percent": (f"Gap of the {html.escape(FIT_LABEL)} [%]", 1.0),
             "paper_percent": ("Paper: reduction [%]", 1.0),
             "workbench_percent": ("Workbench: reduction [%]", 1.0),
             # The comfort metrics with their units, as the CLI and compare_html show them.
             **{k: (f"{html.escape(h)} [{html.escape(u)}]", 1.0)
                for k, (h, u) in COMFORT_KEYS.items()},
             **_COMFORT_HEADERS}
    fit = shipped_fit() if fit is None else (fit or None)
    rows = []
    for cell in doc["cells"]:
        row = _flat(cell)
        if fit is not None:
            key = f"{cell.get('controller')}/{cell.get('road')}"
            value = fit["best"]["table3"].get(key)
            gap = fit["best"].get("gaps_percent", fit["best"]["gaps"]).get(key)
            ordered = {}
            for k, v in row.items():
                ordered[k] = v
                if k == "gap_percent":
                    ordered["fit"] = value
                    ordered["fit_gap_percent"] = None if gap is None else round(gap, 1)
            ordered.setdefault("fit", value)
            ordered.setdefault("fit_gap_percent", None if gap is None else round(gap, 1))
            row = ordered
        rows.append(row)
    parts = [_generic_table(rows, known)]
    if fit is not None:
        parts.append(_fit_note(fit))
    if doc.get("reductions"):
        parts += ["<p>Reduction against passive, 100·(passive − controlled)/passive:</p>",
                  _generic_table([_flat(r) for r in doc["reductions"]], known)]
    return "\n".join(parts)


#: Headers of the comfort label and of ISO 2631-1's test of the basic method (6.3.3).
_COMFORT_HEADERS = {
    "comfort": ("comfort (ISO 2631-1 Annex C)", 1.0),
    "basic_method_sufficient": ("weighted RMS rates it (ISO 2631-1 6.3.3)", 1.0),
    "mtvv_ratio": ("MTVV/a<sub>w</sub> [1] (limit 1.5)", 1.0),
    "vdv_ratio": ("VDV/(a<sub>w</sub>·T<sup>¼</sup>) [1] (limit 1.75)", 1.0)}


def _comfort_check_cells(check: dict | None) -> dict:
    """A row's ``comfort_check`` as cells: the verdict in words (a bool would show as the
    constraints' ok/VIOLATED), the two ratios as numbers."""
    if not check:
        return {}
    sufficient = check.get("basic_method_sufficient")
    words = {True: "yes", False: "no: transient, band withheld", None: None}
    return {"basic_method_sufficient": words.get(sufficient, sufficient),
            **{k: v for k, v in check.items() if k != "basic_method_sufficient"}}


def compare_html(doc: dict) -> str:
    """The comparison (``Comparison.to_dict()``) as HTML: every (controller, road) row with
    every metric it carries, the constraints of Eq. 4, and the delay margins."""
    from workbench.explore.compare import METRICS, UNIT_SCALE
    from workbench.sim.metrics import COMFORT_KEYS
    known = {"controller": ("Controller", 1.0), "road": ("Road", 1.0),
             **{k: (f"{html.escape(h)} [{html.escape(u)}]", UNIT_SCALE.get(u, 1.0))
                for k, (h, u) in {**METRICS, **COMFORT_KEYS}.items()},
             "tire_load": ("Eq. 4a tyre load", 1.0),
             "suspension_travel": ("Eq. 4b travel", 1.0),
             **_COMFORT_HEADERS}
    rows = []
    for c in doc["controllers"]:
        for road in doc["roads"]:
            row = c["roads"][road]
            flat = {"controller": c["controller"], "road": road, **row.get("metrics", {}),
                    **row.get("constraints", {}),
                    **_flat(row, skip=("metrics", "constraints", "parameters",
                                       "diverged_at", "comfort_check")),
                    **_comfort_check_cells(row.get("comfort_check"))}
            if not flat.get("diverged"):
                flat.pop("diverged", None)
            rows.append(flat)
    margin_known = {"controller": ("Controller", 1.0), "delay_margin": ("delay margin [s]", 1.0),
                    "crossing_frequency": ("at [rad/s]", 1.0),
                    "stable_below": ("no failure found below [s]", 1.0),
                    "method": ("method", 1.0), "reason": ("reason", 1.0),
                    "why_simulated": ("why simulated", 1.0)}
    margins = [{"controller": c["controller"],
                **_flat({k: v for k, v in c.items() if k not in ("controller", "label", "roads")})}
               for c in doc["controllers"]]
    return "\n".join([_generic_table(rows, known),
                      f"<p>Delay margins (τ = {doc.get('tau', 0.01):g} s in the runs above; "
                      "margins of a controller that knows the delay):</p>",
                      _generic_table(margins, margin_known)])


def notebook_html(notebook, title: str) -> str:
    """The executed notebook as a page titled ``title`` with a link back to the index."""
    import logging

    from nbconvert import HTMLExporter

    # nbconvert's lab template writes no alt text for output images, puts a placeholder
    # in and warns once per notebook; the alt text is set below instead, so exactly that
    # message is dropped while the page is exported.
    def alt_warning(record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Alternative text is missing")

    exporter = HTMLExporter()
    exporter.log.addFilter(alt_warning)
    try:
        body, _ = exporter.from_notebook_node(notebook, resources={"metadata": {"name": title}})
    finally:
        exporter.log.removeFilter(alt_warning)
    parts = body.split('alt="No description has been provided for this image"')
    body = parts[0] + "".join(f'alt="Figure {i} of the notebook: {html.escape(title)}"{rest}'
                              for i, rest in enumerate(parts[1:], 1))
    back = ('<nav style="font-family: sans-serif; margin: 0.6em 1em;">'
            '<a href="index.html">← Verification report (index)</a></nav>')
    at = body.find("<main>")
    at = at + len("<main>") if at >= 0 else body.find(">", body.find("<body")) + 1
    end = body.rfind("</main>")
    end = end if end >= 0 else body.rfind("</body>")
    return body[:at] + back + body[at:end] + back + body[end:]


def _counts(words: list[str]) -> str:
    counts: dict[str, int] = {}
    for w in words:
        counts[w] = counts.get(w, 0) + 1
    return " ".join(f"{n} {_badge(w)}" for w, n in counts.items())


def index_html(sections: dict) -> str:
    """The front page: provenance, verdicts, tables, figures, notebooks, files."""
    e = html.escape
    prov = _html_table(["", ""], [[(f"<b>{e(k)}</b>", False), (e(v), False)]
                                  for k, v in sections["provenance"].items()])
    derived = sections["derived"]["checks"]
    findings = sections["frequency"]["findings"]
    orderings = sections["table3"]["orderings"]  # Table3.orderings(): decided there once
    checks = _html_table(
        ["id", "Eq.", "verdict", "condition", "reason"],
        [[(f"<code>{e(c['id'])}</code>", False), (e(", ".join(c["equations"])), False),
          (_badge(c["verdict"]), False), (plain_math(c.get("condition")), False),
          (plain_reason(c.get("detail")), False)] for c in derived])
    claims = _html_table(
        ["controller", "claim of Section 3.1", "verdict", "numbers (exact responses)"],
        [[(e(_label(f["controller"])), False), (e(f["claim"]), False),
          (_badge("true" if f["holds"] else "FALSE"), False), (e(f["detail"]), False)]
         for f in findings])
    margins = _html_table(
        ["controller", "delay margin [s]", "crossing [rad/s]"],
        [[(e(_label(n)), False), _value(m["delay_margin"]), _value(m["crossing_frequency"])]
         for n, m in sections["frequency"]["margins"].items()])
    table3_findings = "\n".join(
        f"<li>{_badge(orderings.get(road, 'other'))} {e(text)}</li>"
        for road, text in zip(orderings, sections["table3"]["findings"], strict=False))
    baseline_findings = "\n".join(f"<li>{e(f)}</li>" for f in sections["compare_findings"])
    figures = "\n".join(
        f'<figure id="{e(Path(f).stem)}"><a href="{e(f)}"><img src="{e(f)}" alt="{e(cap)}">'
        f"</a><figcaption><b>{e(title)}</b> {e(cap)}</figcaption></figure>"
        for f, title, cap in sections["figures"])
    notebooks = "\n".join(f'<li><a href="{e(f)}">{e(t)}</a></li>'
                          for f, t in sections["notebooks"])
    files = _html_table(["file", "contents", "size"],
                        [[(f'<a href="{e(f)}">{e(f)}</a>', False), (e(what), False),
                          (f"{size / 1024:.1f} KiB", True)]
                         for f, what, size in sections["files"]])
    short = sections["short"]
    banner = ('<p class="note"><b>Short mode.</b> 2 s horizons and coarse grids, for the '
              "tests: the numbers below are not the paper's scenarios. Run <code>workbench "
              "reproduce</code> without <code>--short</code> for the study.</p>"
              if short else "")
    words = [c["verdict"] for c in derived]
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Verification report: Yao et al. 2019, recomputed by the suspension workbench</title>
<style>{_STYLE}</style>
</head><body>
<h1>Verification report: adaptive suspension control with time-delay compensation</h1>
<p>Yao J., Zhang M., Zhao Z., Li X., "Adaptive control of a nonlinear suspension with
time-delay compensation", <i>Journal of Vibroengineering</i> 21(3), 2019 — every number and
figure below recomputed by the suspension workbench; the paper's values appear only as
the reference they are compared with.</p>
{banner}
<nav><a href="#verdicts">Verdicts</a><a href="#table3">Table 3</a>
<a href="#compare">Baselines</a><a href="#figures">Figures</a>
<a href="#notebooks">Notebooks</a><a href="#files">Data files</a></nav>
<h2 id="provenance">What produced this report</h2>
{prov}
<h2 id="verdicts">Verdicts</h2>
<ul>
<li>Symbolic verification of Section 2 (Eqs. 1–19), {len(derived)} checks: {_counts(words)}</li>
<li>Claims of Section 3.1 on the frequency responses, {len(findings)} claims:
{_counts(["true" if f["holds"] else "FALSE" for f in findings])}</li>
<li>Table 3, the paper's ordering (with compensation &lt; without &lt; passive):
{_counts(list(orderings.values()))}</li>
</ul>
<h3>Table 3: the ordering</h3>
<ul>
{table3_findings}
</ul>
<h3>Symbolic verification (Eqs. 1–19)</h3>
<p>holds: proven for all admissible values; holds-if: under the stated condition;
fails: false; not-established: does not follow from what precedes it. The statements in
LaTeX: <a href="02_derivations.html">the derivations notebook</a>; as JSON:
<a href="derive.json">derive.json</a>.</p>
{checks}
<h3>Section 3.1: the frequency-domain claims</h3>
<p>Loops linearised at rest (θ̂ frozen at θ̂(0), adaptation off), exact delay; "similar"
read as within ±3 dB.</p>
{claims}
<h3>Delay margins</h3>
<p>Exact: imaginary-axis crossings of the characteristic function of the loop linearised
at rest; τ is both the actuator delay and the compensation window.</p>
{margins}
<h3>Baselines</h3>
<ul>
{baseline_findings}
</ul>
<h2 id="table3">Table 3: RMS sprung-mass acceleration</h2>
{table3_html(sections["table3"])}
<h2 id="compare">Every controller compared</h2>
<p>The paper's three cases, skyhook, LQR and LQR with a state predictor on the paper's
car with τ = 0.01 s (<code>workbench compare</code>); mm for travel, N for tyre load.</p>
{compare_html(sections["compare"])}
<h2 id="figures">Figures</h2>
{figures}
<h2 id="notebooks">Executed notebooks</h2>
<p>Every step with its code and output, executed for this report.</p>
<ul>
{notebooks}
</ul>
<h2 id="files">Data files</h2>
{files}
</body></html>
"""
