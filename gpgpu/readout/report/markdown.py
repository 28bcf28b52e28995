"""The document as Markdown (GitHub-flavoured pipe tables), with each figure referenced as a PNG
file written beside the .md file."""

from __future__ import annotations

from gpgpu.readout.report.document import Document, Figure, Section, Table, Text


def render(doc: Document) -> str:
    out = [f"# {_inline(doc.title)}", ""]
    for section in doc.sections:
        out += _section(section, 2)
    return "\n".join(out).rstrip() + "\n"


def _section(section: Section, level: int) -> list[str]:
    lines = [f"{'#' * level} {_inline(section.title)}", ""]
    for block in section.blocks:
        lines += _block(block, level)
    return lines


def _block(block, level: int) -> list[str]:
    if isinstance(block, Section):
        return _section(block, min(level + 1, 6))
    if isinstance(block, Text):
        return [f"_{_inline(block.text)}_" if block.note else _inline(block.text), ""]
    if isinstance(block, Table):
        return _table(block)
    if isinstance(block, Figure):
        return [f"![{_inline(block.caption)}]({block.name})", "", f"_{_inline(block.caption)}_", ""]
    raise TypeError(f"unknown report block {type(block).__name__}")


def _table(table: Table) -> list[str]:
    lines = [f"**{_inline(table.caption)}**", ""] if table.caption else []
    headers = [_cell(h) or " " for h in table.headers]
    rule = ["---:" if i in table.numeric else "---" for i in range(len(headers))]
    lines += [_row(headers), _row(rule)]
    lines += [_row([_cell(v) for v in row]) for row in table.rows]
    return lines + [""]


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _cell(value) -> str:
    # A pipe would end the cell and a newline the row.
    return "" if value is None else _inline(str(value)).replace("|", "\\|").replace("\n", " ")


def _inline(text: str) -> str:
    # Underscores and asterisks in slugs and keys (items_per_thread) must not turn into emphasis.
    return text.replace("\\", "\\\\").replace("_", "\\_").replace("*", "\\*")
