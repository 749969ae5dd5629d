"""A small self-contained HTML report writer: sections of text, tables and embedded figures.

Figures are embedded as base64 PNG ``data:`` URIs, so the one file opens anywhere (a browser, a
mail attachment, a CI artefact) with nothing beside it.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field

import pandas as pd

CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, sans-serif; margin: 2rem auto; max-width: 72rem;
       color: #1d232a; line-height: 1.45; padding: 0 1rem; }
h1 { border-bottom: 2px solid #2f6fad; padding-bottom: .3rem; }
h2 { margin-top: 2.2rem; color: #2f6fad; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .86rem; }
th, td { border: 1px solid #cdd5de; padding: .25rem .5rem; text-align: right; }
th { background: #eef3f8; }
td.l, th.l { text-align: left; }
figure { margin: 1rem 0; }
figure img { max-width: 100%; border: 1px solid #e2e7ec; }
figcaption { font-size: .85rem; color: #56606b; }
.pass { color: #1b7f3b; font-weight: 600; } .fail { color: #b3261e; font-weight: 600; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: .5rem .8rem; }
code { background: #f2f4f7; padding: 0 .2rem; }
"""


@dataclass
class Section:
    title: str
    parts: list[str] = field(default_factory=list)

    def text(self, text: str) -> Section:
        self.parts.append(f"<p>{html.escape(text)}</p>")
        return self

    def note(self, text: str) -> Section:
        self.parts.append(f'<p class="note">{html.escape(text)}</p>')
        return self

    def raw(self, fragment: str) -> Section:
        self.parts.append(fragment)
        return self

    def table(self, df: pd.DataFrame, *, floatfmt: str = "{:.4g}", max_rows: int = 200) -> Section:
        df = df.head(max_rows)
        head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
        rows = []
        for _, row in df.iterrows():
            cells = []
            for v in row:
                if isinstance(v, bool):
                    cls = "pass" if v else "fail"
                    cells.append(f'<td class="{cls}">{"yes" if v else "no"}</td>')
                elif isinstance(v, float):
                    cells.append(f"<td>{floatfmt.format(v)}</td>")
                else:
                    cells.append(f'<td class="l">{html.escape(str(v))}</td>')
            rows.append("<tr>" + "".join(cells) + "</tr>")
        self.parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>")
        return self

    def figure(self, png: bytes, caption: str) -> Section:
        b64 = base64.b64encode(png).decode()
        self.parts.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}">'
                          f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        return self


def render(title: str, sections: list[Section], *, subtitle: str = "") -> str:
    body = [f"<h1>{html.escape(title)}</h1>"]
    if subtitle:
        body.append(f"<p>{html.escape(subtitle)}</p>")
    toc = "".join(f'<li><a href="#s{i}">{html.escape(s.title)}</a></li>' for i, s in enumerate(sections))
    body.append(f"<ol>{toc}</ol>")
    for i, s in enumerate(sections):
        body.append(f'<h2 id="s{i}">{html.escape(s.title)}</h2>')
        body.extend(s.parts)
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
            f"</title><style>{CSS}</style></head><body>{''.join(body)}</body></html>")
