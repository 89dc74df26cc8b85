"""A tiny document model rendered twice: ``report.md`` (figures as sibling PNG files) and a
self-contained ``report.html`` (inline CSS, figures as base64 PNG, no external reference of any
kind), so both say exactly the same thing and the HTML opens anywhere without this tool."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Para:
    text: str
    warning: bool = False  # rendered loudly (bold "WARNING", highlighted box)


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]
    warning: bool = False


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Code:
    text: str
    summary: str = ""  # html: collapsible <details> with this summary


@dataclass(frozen=True)
class Image:
    filename: str  # PNG next to report.md
    png: bytes
    caption: str


Block = Heading | Para | Bullets | Table | Code | Image


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)

    def table(
        self, header: Sequence[str], rows: Sequence[Sequence[str]], caption: str = ""
    ) -> None:
        self.blocks.append(
            Table(tuple(map(str, header)), tuple(tuple(map(str, r)) for r in rows), caption)
        )


def _md_cell(x: str) -> str:
    return x.replace("|", "\\|").replace("\n", " ")


def to_markdown(doc: Document) -> str:
    out = [f"# {doc.title}", ""]
    for b in doc.blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            out += [(f"> **WARNING:** {b.text}" if b.warning else b.text), ""]
        elif isinstance(b, Bullets):
            prefix = "- **WARNING:** " if b.warning else "- "
            out += [prefix + item for item in b.items] + [""]
        elif isinstance(b, Table):
            if b.caption:
                out += [f"*{b.caption}*", ""]
            out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            out.append("|" + "|".join("---" for _ in b.header) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
            out.append("")
        elif isinstance(b, Code):
            if b.summary:
                out += [f"*{b.summary}*", ""]
            fence = "````" if "```" in b.text else "```"
            out += [fence, b.text.rstrip("\n"), fence, ""]
        elif isinstance(b, Image):
            out += [f"![{b.caption}]({b.filename})", "", f"*{b.caption}*", ""]
    return "\n".join(out).rstrip("\n") + "\n"


_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; max-width: 62em;
       margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.45; }
h1, h2, h3 { line-height: 1.2; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.92em; }
th, td { border-top: 1px solid #bbb; border-bottom: 1px solid #bbb; padding: 0.25em 0.6em;
         text-align: right; }
th:first-child, td:first-child { text-align: left; }
thead th { border-bottom: 2px solid #444; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: 0.3em; }
.warning { background: #fff1e0; border-left: 4px solid #d9822b; padding: 0.5em 0.8em; }
pre { background: #f6f6f6; padding: 0.7em; overflow-x: auto; font-size: 0.85em; }
figure { margin: 1em 0; } figure img { max-width: 100%; }
figcaption { font-style: italic; font-size: 0.92em; }
"""


def to_html(doc: Document) -> str:
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{e(doc.title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{e(doc.title)}</h1>",
    ]
    for b in doc.blocks:
        if isinstance(b, Heading):
            lv = min(max(b.level, 2), 6)
            out.append(f"<h{lv}>{e(b.text)}</h{lv}>")
        elif isinstance(b, Para):
            if b.warning:
                out.append(f'<p class="warning"><strong>WARNING:</strong> {e(b.text)}</p>')
            else:
                out.append(f"<p>{e(b.text)}</p>")
        elif isinstance(b, Bullets):
            cls = ' class="warning"' if b.warning else ""
            tag = "<strong>WARNING:</strong> " if b.warning else ""
            out.append(f"<ul{cls}>" + "".join(f"<li>{tag}{e(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            cap = f"<caption>{e(b.caption)}</caption>" if b.caption else ""
            head = "".join(f"<th>{e(h)}</th>" for h in b.header)
            body = "".join(
                "<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b.rows
            )
            out.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(b, Code):
            pre = f"<pre>{e(b.text)}</pre>"
            if b.summary:
                pre = f"<details><summary>{e(b.summary)}</summary>{pre}</details>"
            out.append(pre)
        elif isinstance(b, Image):
            data = base64.b64encode(b.png).decode("ascii")
            out.append(
                f'<figure><img alt="{e(b.caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{e(b.caption)}</figcaption></figure>"
            )
    out += ["</body>", "</html>", ""]
    return "\n".join(out)
