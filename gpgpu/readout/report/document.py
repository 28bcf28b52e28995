"""The report as a small document tree (sections of text, tables and figures), built once and
rendered twice: to one self-contained HTML file and to Markdown beside its PNG files. Keeping one
tree is what makes the two say the same thing."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Text:
    text: str
    note: bool = False  # a caveat or an absence ("no verified cells"), styled quieter


@dataclass
class Table:
    headers: list[str]
    rows: list[list[Any]]
    caption: str = ""
    numeric: tuple[int, ...] = ()  # column indexes to right-align


@dataclass
class Figure:
    name: str  # file name of the PNG beside the Markdown
    png: bytes
    caption: str


@dataclass
class Section:
    title: str
    blocks: list[Text | Table | Figure | Section] = field(default_factory=list)

    def add(self, *blocks) -> Section:
        self.blocks.extend(b for b in blocks if b is not None)
        return self


@dataclass
class Document:
    title: str
    sections: list[Section] = field(default_factory=list)

    def figures(self) -> list[Figure]:
        out: list[Figure] = []

        def walk(blocks):
            for b in blocks:
                if isinstance(b, Figure):
                    out.append(b)
                elif isinstance(b, Section):
                    walk(b.blocks)

        walk(self.sections)
        return out


def slug(text: str) -> str:
    """A file- and anchor-safe name: `opencl:pocl:cpu` -> `opencl-pocl-cpu`."""
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "x"
