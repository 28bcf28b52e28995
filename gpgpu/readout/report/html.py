"""The document as ONE self-contained HTML file: inline CSS, PNGs as data: URIs, no script and
nothing fetched, so the file can be mailed, attached to CI or opened offline."""

from __future__ import annotations

import base64
from html import escape

from gpgpu.readout.report.document import Document, Figure, Section, Table, Text, slug

CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1200px; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; } h3 { margin-top: 1.5em; }
nav ul { columns: 2; } p.note { color: #666; font-style: italic; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 12px; }
caption { text-align: left; font-weight: 600; padding: 0.3em 0; }
th, td { border: 1px solid #ddd; padding: 2px 6px; vertical-align: top; }
th { background: #f3f3f3; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
tr:nth-child(even) td { background: #fafafa; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { color: #555; font-size: 12px; }
div.wide { overflow-x: auto; }
"""


def render(doc: Document) -> str:
    body = [f"<h1>{escape(doc.title)}</h1>", _toc(doc)]
    body += [_section(s, 2) for s in doc.sections]
    # The empty data: icon stops the browser asking for /favicon.ico, which a file:// page lacks.
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{escape(doc.title)}</title>\n<link rel=\"icon\" href=\"data:,\">\n"
            f"<style>{CSS}</style>\n</head>\n<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def _toc(doc: Document) -> str:
    items = "".join(f'<li><a href="#{slug(s.title)}">{escape(s.title)}</a></li>' for s in doc.sections)
    return f"<nav><ul>{items}</ul></nav>"


def _section(section: Section, level: int) -> str:
    anchor = f' id="{slug(section.title)}"' if level == 2 else ""
    parts = [f"<section><h{level}{anchor}>{escape(section.title)}</h{level}>"]
    for block in section.blocks:
        parts.append(_block(block, level))
    parts.append("</section>")
    return "\n".join(parts)


def _block(block, level: int) -> str:
    if isinstance(block, Section):
        return _section(block, min(level + 1, 6))
    if isinstance(block, Text):
        return f'<p class="note">{escape(block.text)}</p>' if block.note else f"<p>{escape(block.text)}</p>"
    if isinstance(block, Table):
        return _table(block)
    if isinstance(block, Figure):
        data = base64.b64encode(block.png).decode("ascii")
        return (f'<figure><img src="data:image/png;base64,{data}" alt="{escape(block.caption)}">'
                f"<figcaption>{escape(block.caption)}</figcaption></figure>")
    raise TypeError(f"unknown report block {type(block).__name__}")


NUMERIC = ' class="n"'


def _table(table: Table) -> str:
    caption = f"<caption>{escape(table.caption)}</caption>" if table.caption else ""
    head = "".join(f"<th>{escape(str(h))}</th>" for h in table.headers)
    rows = []
    for row in table.rows:
        cells = "".join(f"<td{NUMERIC if i in table.numeric else ''}>{escape(_text(v))}</td>"
                        for i, v in enumerate(row))
        rows.append(f"<tr>{cells}</tr>")
    # The wrapper scrolls a wide table (long cell keys) instead of widening the whole page.
    return (f'<div class="wide"><table>{caption}<thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(rows)}</tbody></table></div>")


def _text(value) -> str:
    return "" if value is None else str(value)
