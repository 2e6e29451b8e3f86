"""The two renderers of a report document: Markdown (figures linked) and one self-contained HTML page."""

from __future__ import annotations

import html
import re
from pathlib import Path
from typing import Sequence

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Bullets, Fig, Heading, Para, Section, Table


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
    lines = [f"# {_md_text(title)}", ""]
    for block in intro:
        lines += [_md_text(block.text), ""] if isinstance(block, Para) else []
    lines += ["Contents: " + " · ".join(f"[{s.title}](#{_md_anchor(s.title)})" for s in sections), ""]
    for s in sections:
        lines += [f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, Para):
                lines += [_md_text(b.text), ""]
            elif isinstance(b, Heading):
                lines += [f"### {_md_text(b.text)}", ""]
            elif isinstance(b, Bullets):
                lines += [f"- {_md_text(item)}" for item in b.items] + [""]
            elif isinstance(b, Table):
                lines += _md_table(b) + [""]
            elif isinstance(b, Fig):
                svg = b.saved.svg_path.relative_to(out_dir).as_posix()
                png = b.saved.png_path.relative_to(out_dir).as_posix()
                caption = _md_text(b.caption)
                lines += [f"![{caption}]({svg})", "", f"*{caption}* ([PNG]({png}))", ""]
    return "\n".join(lines).rstrip() + "\n"


def _md_anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def _html_inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1400px;padding:1rem 1.5rem;
color:#1b1b1b;line-height:1.45}
h1{font-size:1.6rem}h2{margin-top:2.2rem;border-bottom:1px solid #ccc;padding-bottom:.2rem}h3{margin-top:1.4rem}
code{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:.92em;background:#f3f3f3;padding:0 .2em;border-radius:3px}
.table-wrap{overflow-x:auto;margin:.6rem 0}
table{border-collapse:collapse;font-size:.8rem}
td:first-child code{white-space:nowrap}
th,td{border:1px solid #d5d5d5;padding:.25rem .45rem;vertical-align:top}
th{background:#f0f0f0;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tr:nth-child(even) td{background:#fafafa}
figure{margin:1rem 0}
figure svg{display:block;max-width:100%;height:auto}
figcaption{font-size:.9rem;color:#444;margin-top:.3rem}
nav ul{columns:2;padding-left:1.2rem}
"""


def render_html(title: str, intro: list, sections: Sequence[Section]) -> str:
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
             f"<h1>{html.escape(title)}</h1>"]
    for block in intro:
        if isinstance(block, Para):
            parts.append(f"<p>{_html_inline(block.text)}</p>")
    parts.append("<nav><ul>" + "".join(f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in sections)
                 + "</ul></nav>")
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
            elif isinstance(b, Table):
                align = b.numeric or [False] * len(b.header)
                head = "".join(f"<th>{_html_inline(h)}</th>" for h in b.header)
                body = "".join("<tr>" + "".join(
                    f'<td class="num">{_html_inline(c)}</td>' if a else f"<td>{_html_inline(c)}</td>"
                    for c, a in zip(row, align)) + "</tr>" for row in b.rows)
                parts.append(f'<div class="table-wrap"><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>')
            elif isinstance(b, Fig):
                count += 1
                svg = figs.inline_svg(b.saved.svg, f"fig{count}")
                parts.append(f'<figure class="figure" id="{html.escape(b.saved.name)}">{svg}'
                             f"<figcaption>{_html_inline(b.caption)}</figcaption></figure>")
        parts.append("</section>")
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"
