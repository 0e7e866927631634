"""The small Markdown subset study reports are written in, as one self-contained HTML page.

Headings (``#``), paragraphs, pipe tables (the header row, a rule row, body rows), ``**bold**``,
```code``` and images on a line of their own (``![alt](relative/path.png)``), embedded as base64
so the page stands alone.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path


def _inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


def markdown_to_html(md_text: str, base: Path, title: str) -> str:
    """Render the small markdown subset the report uses; images are embedded as base64."""
    out = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
           "table{border-collapse:collapse;font-size:12px;margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
           "td:first-child,th:first-child{text-align:left}img{max-width:100%}</style></head><body>"]
    table: list[list[str]] = []

    def flush_table() -> None:
        if not table:
            return
        out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in table[0]) + "</tr>")
        for row in table[2:]:
            out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>")
        out.append("</table>")
        table.clear()

    for line in md_text.splitlines():
        if line.startswith("|"):
            table.append([c.strip() for c in line.strip().strip("|").split("|")])
            continue
        flush_table()
        image = re.fullmatch(r"!\[(.*)\]\((.+)\)", line.strip())
        if image:
            path = base / image.group(2)
            if path.is_file():
                data = base64.b64encode(path.read_bytes()).decode()
                out.append(f"<p><img alt='{html.escape(image.group(1))}' src='data:image/png;base64,{data}'></p>")
            else:
                out.append(f"<p><i>missing image {html.escape(image.group(2))}</i></p>")
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    flush_table()
    out.append("</body></html>")
    return "\n".join(out)
