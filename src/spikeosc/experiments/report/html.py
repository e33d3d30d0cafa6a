"""DIR/index.html from DIR/report.json, and nothing else: every number on the page is a number in
the JSON, printed with the format the JSON's table gives (or the rule in `fmt`). The page is
self-contained (inline CSS, figures as relative files beside it, no network). Each <img> records
whether it loaded in a data-loaded attribute (its naturalWidth, or "error"), which the headless
browser test reads back."""

from __future__ import annotations

import html
import math
import os
from pathlib import Path

from spikeosc.atomic import atomic_write

CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:1180px;margin:0 auto;
padding:0 18px 60px;color:#1c1c1c;line-height:1.45;background:#fff}
h1{font-size:1.6em;margin:22px 0 4px}h2{border-bottom:2px solid #d8dde6;padding-bottom:4px;margin-top:40px}
h3{font-size:1.02em;margin:18px 0 6px}
table{border-collapse:collapse;margin:6px 0 4px;font-size:.88em}
th,td{border:1px solid #cfd5de;padding:3px 7px;vertical-align:top;text-align:left}
th{background:#eef1f6}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
.note{color:#555;font-size:.84em;margin:2px 0 10px}
code,pre{background:#f4f5f7;border:1px solid #e1e4e8;border-radius:4px;padding:1px 5px;font-size:.86em}
pre{padding:8px 10px;white-space:pre-wrap;word-break:break-all}
figure{margin:14px 0 22px}figure img{max-width:100%;border:1px solid #e1e4e8}
figcaption{font-size:.88em;color:#333;margin-top:4px}
.status-failed,.status-unavailable{background:#fdecea;border:1px solid #f5c2c0;padding:8px 10px;border-radius:4px}
.ok{color:#1a7f37}.bad{color:#b42318;font-weight:bold}
blockquote{margin:4px 0;padding:2px 10px;border-left:3px solid #c9d1dc;color:#333;font-size:.9em}
.toc a{margin-right:14px}
"""


def fmt(v, spec: str = "") -> str:
    """A JSON value as page text: numbers by `spec` (a Python format spec) or at 3 significant
    digits, lists joined with ' / ', None as an em dash."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return " / ".join(fmt(x, spec) for x in v)
    if isinstance(v, int):
        return format(v, spec if spec in ("d", "g", ",") else "d")
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if spec == "d":
            return str(int(round(v)))
        if spec:
            return format(v, spec)
        if v == int(v) and abs(v) < 1e6:
            return str(int(v))
        if abs(v) >= 1000:
            return f"{v:,.0f}"
        return f"{v:.3g}"
    return str(v)


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _table(t: dict) -> str:
    cols, fmts = t["columns"], t.get("formats") or [""] * len(t["columns"])
    out = [f"<h3>{_e(t['title'])}</h3>", '<table class="data"><thead><tr>']
    out += [f"<th>{_e(c)}</th>" for c in cols]
    out.append("</tr></thead><tbody>")
    for row in t["rows"]:
        out.append("<tr>")
        for j, cell in enumerate(row):
            spec = fmts[j] if j < len(fmts) else ""
            cls = ' class="num"' if _is_num(cell) else ""
            out.append(f"<td{cls}>{_e(fmt(cell, spec))}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    if t.get("note"):
        out.append(f'<p class="note">{_e(t["note"])}</p>')
    return "".join(out)


def _comparisons(rows: list[dict], claims: dict, with_section: bool = False) -> str:
    if not rows:
        return ""
    head = ["result"] + (["section"] if with_section else []) + ["paper", "where in the paper", "ours", "note"]
    out = ['<table class="data cmp"><thead><tr>', *[f"<th>{h}</th>" for h in head], "</tr></thead><tbody>"]
    for c in rows:
        paper = c.get("paper_text") or (fmt(c["paper"]) + (f" {c['paper_unit']}" if c.get("paper_unit") else ""))
        ours = fmt(c["ours"]) + (f" {c['unit']}" if c.get("unit") and c["ours"] is not None else "")
        out.append("<tr>")
        out.append(f"<td>{_e(c['quantity'])}</td>")
        if with_section:
            out.append(f'<td><a href="#{_e(c["section"])}">{_e(c["section_title"])}</a></td>')
        out.append(f'<td class="num">{_e(paper)}</td><td>{_e(c["cite"])}</td>'
                   f'<td class="num">{_e(ours)}</td><td>{_e(c.get("note", ""))}</td></tr>')
    out.append("</tbody></table>")
    return "".join(out)


def _figure(f: dict) -> str:
    src = _e(f["file"])
    return (f'<figure><a href="{src}"><img src="{src}" alt="{_e(f["caption"])}" '
            "onload=\"this.setAttribute('data-loaded', this.naturalWidth)\" "
            "onerror=\"this.setAttribute('data-loaded', 'error')\"></a>"
            f'<figcaption>{_e(f["caption"])} <span class="note">({src})</span></figcaption></figure>')


def _section(name: str, s: dict, claims: dict) -> str:
    out = [f'<section id="{_e(name)}"><h2>{_e(s.get("title", name))}</h2>']
    status = s.get("status", "ok")
    if status != "ok":
        out.append(f'<p class="status-{_e(status)}"><b>This result is missing:</b> {_e(s.get("error", status))}</p>')
        if s.get("traceback"):
            out.append(f"<details><summary>traceback</summary><pre>{_e(s['traceback'])}</pre></details>")
    if s.get("warning"):
        out.append(f'<p class="status-failed"><b>Partly missing:</b> {_e(s["warning"])}</p>')
    if s.get("text"):
        out.append(f"<p>{_e(s['text'])}</p>")
    if s.get("comparisons"):
        out.append("<h3>The paper's numbers beside ours</h3>")
        out.append(_comparisons(s["comparisons"], claims))
    for t in s.get("tables", []):
        out.append(_table(t))
    for f in s.get("figures", []):
        out.append(_figure(f))
    if s.get("video"):
        v = _e(s["video"])
        out.append(f'<figure><video controls preload="metadata" width="960" src="{v}"></video>'
                   f'<figcaption>The drawing run replayed (<a href="{v}">{v}</a>): the robot and the shaken '
                   "surface, and a top view following the surface.</figcaption></figure>")
    if s.get("command"):
        out.append(f"<p>Regenerate this result:</p><pre>{_e(s['command'])}</pre>")
    if "wall_s" in s:
        out.append(f'<p class="note">stage wall time {_e(fmt(s["wall_s"], ".1f"))} s</p>')
    out.append("</section>")
    return "".join(out)


def render(report: dict) -> str:
    claims = report["paper_claims"]
    secs = report["sections"]
    m = report["machine"]
    order = [k for k in report.get("stages", secs) if k in secs]
    everything = []
    for k in order:
        for c in secs[k].get("comparisons", []):
            everything.append({**c, "section": k, "section_title": secs[k].get("title", k)})
    vers = ", ".join(f"{k} {v}" for k, v in m.get("versions", {}).items())
    git = m.get("git") or {}
    mrows = [["command", report["command"]], ["configuration", report["config"]["name"]],
             ["seeds", fmt(report["seeds"])],
             ["started / finished (UTC)", f"{report['started_utc']} / {report['finished_utc']}"],
             ["wall time", f"{fmt(report['wall_s'], '.0f')} s"],
             ["load average at start / end", f"{fmt(report.get('load_avg_start'), '.2f')} ; "
                                             f"{fmt(report.get('load_avg_end'), '.2f')}"],
             ["CPU", f"{m.get('cpu')} ({m.get('cores')} cores, {fmt(m.get('memory_gib'), '.1f')} GiB)"],
             ["platform", m.get("platform")], ["versions", vers],
             ["git commit", f"{git.get('commit', 'unknown')}"
                            + (f" ({git['modified_tracked_files']} modified tracked files)"
                               if git.get("modified_tracked_files") else "")]]
    stage_rows = [[secs[k].get("title", k), secs[k].get("status", "ok"), secs[k].get("wall_s")] for k in order]
    parts = [
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(report['title'])}</title><style>{CSS}</style></head><body>",
        f"<h1>{_e(report['title'])}</h1>",
        '<p class="note">Generated by spikeosc from report.json beside this page; every number here is in that '
        "file. Figures are the files beside it.</p>",
        '<p class="toc">' + "".join(f'<a href="#{_e(k)}">{_e(secs[k].get("title", k))}</a>' for k in order)
        + '<a href="#claims">The paper\'s claims</a></p>',
        "<h2 id=\"run\">This run</h2>",
        _table({"title": "Machine, versions, seeds and time", "columns": ["what", "value"], "rows": mrows}),
        _table({"title": "Stages", "columns": ["stage", "status", "wall time (s)"], "rows": stage_rows,
                "formats": ["", "", ".1f"]}),
        f'<p class="note"><b>Percentages of tracking error:</b> {_e(report["normalization"])}</p>',
        "<h2 id=\"summary\">Summary: the paper's numbers beside ours</h2>",
        _comparisons(everything, claims, with_section=True),
    ]
    parts += [_section(k, secs[k], claims) for k in order]
    parts.append('<section id="claims"><h2>The paper\'s claims, quoted</h2>')
    rows = [[cid, c["cite"], c.get("display") or fmt(c["value"]), c["quote"]]
            for cid, c in claims.items()]
    parts.append(_table({"title": "S. Menon, S. Fok, A. Neckar, O. Khatib, K. Boahen, BioRob 2014",
                         "columns": ["id", "where", "value", "quote"], "rows": rows}))
    parts.append("</section></body></html>\n")
    return "".join(parts)


def write_html(out: str | os.PathLike) -> Path:
    """Render DIR/report.json to DIR/index.html (atomically)."""
    out = Path(out)
    from spikeosc.experiments.report import ReportError, load_report

    report = load_report(out)
    try:
        text = render(report)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise ReportError(f"{out / 'report.json'} does not have the layout of a spikeosc report "
                          f"({type(exc).__name__}: {exc}); run `spikeosc reproduce` to make one") from None
    return atomic_write(out / "index.html", lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), ".html")
