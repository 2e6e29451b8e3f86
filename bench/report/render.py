"""The two renderers of a report document: Markdown (figures linked) and one self-contained HTML page."""

from __future__ import annotations

import html
import re
from pathlib import Path
from typing import Sequence

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Bullets, Details, Fig, Findings, Heading, Para, Section, Table


_CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.S)
_TAG_START = re.compile(r"<(?=[A-Za-z/!?])")   # what would open raw HTML: <tag, </tag, <!--, <?
_ENTITY = re.compile(r"&(?=#?\w+;)")          # and a character reference


def _md_text(text: str) -> str:
    """``text`` with whatever would start raw HTML escaped, outside code spans (which Markdown shows
    literally anyway): a configuration's description or a plugin's text cannot inject HTML into report.md."""
    def escape(part: str) -> str:
        return _TAG_START.sub("&lt;", _ENTITY.sub("&amp;", part))

    out, last = [], 0
    for m in _CODE_SPAN.finditer(text):
        out += [escape(text[last:m.start()]), m.group(0)]
        last = m.end()
    out.append(escape(text[last:]))
    return "".join(out)


def _md_inline(text: str) -> str:
    return _md_text(text).replace("|", "\\|")


def _md_table(t: Table) -> list[str]:
    align = t.numeric or [False] * len(t.header)
    lines = ["| " + " | ".join(_md_inline(h) for h in t.header) + " |",
             "|" + "|".join("---:" if a else "---" for a in align) + "|"]
    lines += ["| " + " | ".join(_md_inline(c) for c in row) + " |" for row in t.rows]
    return lines


def render_markdown(title: str, intro: list, sections: Sequence[Section], out_dir: Path) -> str:
    """The report as Markdown: the title and a one-line introduction, then the sections (the first is
    "Findings", each finding linked to the section that shows it), the contents after the findings."""
    titles = {s.anchor: s.title for s in sections}
    lines = [f"# {_md_text(title)}", ""]
    for block in intro:
        lines += [_md_text(block.text), ""] if isinstance(block, Para) else []
    contents = ["Contents: " + " · ".join(f"[{s.title}](#{_md_anchor(s.title)})" for s in sections), ""]
    if not sections or sections[0].anchor != "findings":
        lines += contents
    for n, s in enumerate(sections):
        lines += [f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, Para):
                lines += [_md_text(b.text), ""]
            elif isinstance(b, Heading):
                lines += [f"### {_md_text(b.text)}", ""]
            elif isinstance(b, Bullets):
                lines += [f"- {_md_text(item)}" for item in b.items] + [""]
            elif isinstance(b, Findings):
                lines += [f"- {_md_text(f.text)} ([{titles[f.section]}](#{_md_anchor(titles[f.section])}))"
                          for f in b.items] + [""]
            elif isinstance(b, Table):
                lines += _md_table(b) + [""]
            elif isinstance(b, Details):
                if b.path:
                    lines += [f"{_md_text(b.summary)}: [{b.path}]({b.path})", ""]
            elif isinstance(b, Fig):
                svg = b.saved.svg_path.relative_to(out_dir).as_posix()
                png = b.saved.png_path.relative_to(out_dir).as_posix()
                caption = _md_text(b.caption)
                lines += [f"![{caption}]({svg})", "", f"*{caption}* ([PNG]({png}))", ""]
        if n == 0 and s.anchor == "findings":
            lines += contents
    return "\n".join(lines).rstrip() + "\n"


def _md_anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def _html_inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1b1b1b;line-height:1.45}
.page{display:grid;grid-template-columns:15rem minmax(0,1fr);gap:1.5rem;max-width:1600px;margin:0 auto;padding:0 1.5rem}
nav.toc{position:sticky;top:0;align-self:start;max-height:100vh;overflow-y:auto;padding:1rem 0;font-size:.85rem}
nav.toc ul{list-style:none;padding-left:0;margin:0}nav.toc li{margin:.25rem 0}
nav.toc a{color:#1f4e8c;text-decoration:none}nav.toc a:hover{text-decoration:underline}
main{min-width:0;padding:.5rem 0 3rem}
@media (max-width:900px){.page{display:block}nav.toc{position:static;max-height:none}}
h1{font-size:1.5rem;margin:.6rem 0 .2rem}p.lead{margin:0 0 .6rem;color:#444}
h2{margin-top:2.2rem;border-bottom:1px solid #ccc;padding-bottom:.2rem}h3{margin-top:1.4rem}
#findings h2{margin-top:.6rem}#findings ul{background:#f4f8fc;border:1px solid #c9d9ea;border-radius:6px;padding:.6rem 1rem .6rem 2rem}
#findings li{margin:.3rem 0}
code{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:.92em;background:#f3f3f3;padding:0 .2em;border-radius:3px}
.table-wrap{overflow:auto;max-height:75vh;margin:.6rem 0;border:1px solid #d5d5d5}
table{border-collapse:separate;border-spacing:0;font-size:.8rem}
td:first-child code{white-space:nowrap}
th,td{border-right:1px solid #d5d5d5;border-bottom:1px solid #d5d5d5;padding:.25rem .45rem;vertical-align:top;background:#fff}
th{background:#f0f0f0;text-align:left;position:sticky;top:0;z-index:2;cursor:pointer;user-select:none}
th:first-child,td:first-child{position:sticky;left:0;z-index:1}th:first-child{z-index:3}
th[aria-sort=ascending]::after{content:" \\25B2"}th[aria-sort=descending]::after{content:" \\25BC"}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tr:nth-child(even) td{background:#fafafa}
details{margin:.6rem 0}summary{cursor:pointer;color:#1f4e8c}
figure{margin:1rem 0}
figure svg{display:block;max-width:100%;height:auto}
figcaption{font-size:.9rem;color:#444;margin-top:.3rem}
"""

# Click a column header to sort the table by it (numbers as numbers, "–" last); click again to reverse.
_SCRIPT = """
(function () {
  function value(cell) {
    var t = cell.textContent.trim();
    var v = parseFloat(t.replace(/[^0-9eE+\\-.]/g, ""));
    return (t === "" || t === "\\u2013" || isNaN(v) || !/^[-+0-9.]/.test(t)) ? null : v;
  }
  document.querySelectorAll("table").forEach(function (table) {
    var body = table.tBodies[0];
    if (!body) { return; }
    Array.prototype.forEach.call(table.querySelectorAll("thead th"), function (th, col) {
      th.addEventListener("click", function () {
        var down = th.getAttribute("aria-sort") === "ascending";
        table.querySelectorAll("thead th").forEach(function (o) { o.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", down ? "descending" : "ascending");
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = value(a.cells[col]), y = value(b.cells[col]), r;
          if (x !== null && y !== null) { r = x - y; }
          else if (x === null && y === null) { r = a.cells[col].textContent.localeCompare(b.cells[col].textContent); }
          else { return x === null ? 1 : -1; }
          return down ? -r : r;
        });
        rows.forEach(function (r) { body.appendChild(r); });
      });
    });
  });
})();
"""


def _html_table(t: Table) -> str:
    align = t.numeric or [False] * len(t.header)
    head = "".join(f'<th scope="col">{_html_inline(h)}</th>' for h in t.header)
    body = "".join("<tr>" + "".join(
        f'<td class="num">{_html_inline(c)}</td>' if a else f"<td>{_html_inline(c)}</td>"
        for c, a in zip(row, align)) + "</tr>" for row in t.rows)
    return f'<div class="table-wrap"><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def render_html(title: str, intro: list, sections: Sequence[Section]) -> str:
    """One self-contained page: a contents column that stays in view, the sections beside it; wide tables
    scroll in their own box (header row and first column stay put) and sort by a click on a header."""
    titles = {s.anchor: s.title for s in sections}
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
             '<div class="page">',
             '<nav class="toc" aria-label="Contents"><ul>'
             + "".join(f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in sections)
             + "</ul></nav>", "<main>", f"<h1>{html.escape(title)}</h1>"]
    for block in intro:
        if isinstance(block, Para):
            parts.append(f'<p class="lead">{_html_inline(block.text)}</p>')
    count = 0
    for s in sections:
        parts.append(f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, Para):
                parts.append(f"<p>{_html_inline(b.text)}</p>")
            elif isinstance(b, Heading):
                parts.append(f"<h3>{_html_inline(b.text)}</h3>")
            elif isinstance(b, Bullets):
                parts.append("<ul>" + "".join(f"<li>{_html_inline(i)}</li>" for i in b.items) + "</ul>")
            elif isinstance(b, Findings):
                parts.append("<ul>" + "".join(
                    f'<li>{_html_inline(f.text)} (<a href="#{f.section}">{html.escape(titles[f.section])}</a>)</li>'
                    for f in b.items) + "</ul>")
            elif isinstance(b, Table):
                parts.append(_html_table(b))
            elif isinstance(b, Details):
                link = f' (<a href="{html.escape(b.path)}">{html.escape(b.path)}</a>)' if b.path else ""
                parts.append(f"<details><summary>{_html_inline(b.summary)}</summary>{_html_table(b.table)}"
                             f"<p>The same columns as a file{link}.</p></details>" if b.path else
                             f"<details><summary>{_html_inline(b.summary)}</summary>{_html_table(b.table)}</details>")
            elif isinstance(b, Fig):
                count += 1
                svg = figs.inline_svg(b.saved.svg, f"fig{count}")
                parts.append(f'<figure class="figure" id="{html.escape(b.saved.name)}">{svg}'
                             f"<figcaption>{_html_inline(b.caption)}</figcaption></figure>")
        parts.append("</section>")
    parts += ["</main>", "</div>", f"<script>{_SCRIPT}</script>", "</body>", "</html>"]
    return "\n".join(parts) + "\n"
