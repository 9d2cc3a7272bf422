"""Small HTML building blocks for the self-contained reports (no template engine needed)."""

from __future__ import annotations

import html

__all__ = ["page", "table"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:72rem;
margin:2rem auto;padding:0 1rem;color:#1b1b1b;line-height:1.45}
h1{font-size:1.7rem}
h2{font-size:1.3rem;border-bottom:1px solid #ddd;padding-bottom:.2rem;margin-top:2rem}
table{border-collapse:collapse;margin:.6rem 0;font-size:.92rem}
th,td{border:1px solid #ccc;padding:.25rem .55rem;text-align:right}
th{background:#f2f2f2}td.l,th.l{text-align:left}
.pass{color:#176b1f;font-weight:600}.fail{color:#a11;font-weight:600}
img{max-width:100%;height:auto;border:1px solid #eee}
.note{color:#555;font-size:.9rem}
"""


def table(header: list[str], rows: list[list], left: int = 1) -> str:
    """An HTML table; the first ``left`` columns are left-aligned, cells are escaped."""

    def cell(tag, i, v):
        cls = ' class="l"' if i < left else ""
        if isinstance(v, tuple):  # (text, css class)
            return f'<{tag}{cls}><span class="{v[1]}">{html.escape(str(v[0]))}</span></{tag}>'
        return f"<{tag}{cls}>{html.escape(str(v))}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def page(title: str, sections: list[tuple[str, str]], footer: str = "") -> str:
    """A complete HTML page; ``sections`` are (heading, inner HTML) pairs."""
    parts = [f"<h2>{html.escape(h)}</h2>\n{body}" for h, body in sections]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>\n" + "\n".join(parts) + f'\n<p class="note">{footer}</p>'
        "</body></html>\n"
    )
