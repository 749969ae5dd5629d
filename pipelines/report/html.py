"""A small self-contained HTML report writer: sections of text, tables and embedded figures.

Tables go through pandas' ``Styler``: units in the headers (from the column names' unit suffixes,
``force_n`` -> "force [N]"), a sensible precision per column, booleans as yes/no coloured by what
they mean (``good=False`` for columns where "yes" is the bad answer), and every table inside a box
that scrolls sideways when it is wider than the page. Figures are embedded as base64 PNG ``data:``
URIs or inline SVG, so the one file opens anywhere (a browser, a mail attachment, a CI artefact)
with nothing beside it and no network.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from workbench.pipelines.figures.png import Drawing, render_all

CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, sans-serif; margin: 2rem auto; max-width: 80rem;
       color: #1d232a; line-height: 1.45; padding: 0 1rem; }
h1 { border-bottom: 2px solid #2f6fad; padding-bottom: .3rem; overflow-wrap: anywhere; }
h2 { margin-top: 2.2rem; color: #2f6fad; }
h3 { margin-bottom: .3rem; }
p, li, figcaption, pre { overflow-wrap: anywhere; }
.tbl { overflow-x: auto; max-width: 100%; margin: .6rem 0 1rem; }
table { border-collapse: collapse; font-size: .84rem; }
th, td { border: 1px solid #cdd5de; padding: .2rem .45rem; text-align: right; white-space: nowrap; }
th { background: #eef3f8; text-align: center; }
td.l, th.l { text-align: left; }
figure { margin: 1rem 0; }
figure img, figure svg { max-width: 100%; height: auto; border: 1px solid #e2e7ec; }
figcaption { font-size: .85rem; color: #56606b; }
figure.zoom svg { display: block; width: 100%; max-width: 60rem; cursor: zoom-in; touch-action: none; }
.good { color: #1b7f3b; font-weight: 600; } .bad { color: #b3261e; font-weight: 600; }
td.good { background: #e9f6ec; } td.bad { background: #fbe9e7; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: .5rem .8rem; }
.verdict { font-size: 1.1rem; padding: .5rem .8rem; border-radius: 4px; }
.verdict.good { background: #e9f6ec; } .verdict.bad { background: #fbe9e7; }
details { margin: .8rem 0; } summary { cursor: pointer; color: #2f6fad; }
pre { background: #f2f4f7; padding: .5rem; max-width: 100%; overflow-x: auto; white-space: pre-wrap; }
code { background: #f2f4f7; padding: 0 .2rem; }
"""

#: Unit suffixes of column names (longest first): suffix -> unit shown in the header.
UNIT_SUFFIXES = (
    ("_n_per_m", "N/m"), ("_rad_s", "rad/s"), ("_duty_per_n", "duty/N"), ("_n_per_duty", "N/duty"),
    ("_n_s", "N s"), ("_s2", "s²"), ("_pct", "%"), ("_percent", "%"), ("_db", "dB"), ("_deg", "deg"),
    ("_pa", "Pa"), ("_j", "J"), ("_n", "N"), ("_s", "s"), ("_m", "m"),
)


def header(name: str, units: Mapping[str, str] | None = None) -> str:
    """``force_n`` -> ``force [N]``; an explicit unit in ``units`` wins; other names unchanged."""
    if units and name in units:
        u = units[name]
        return f"{name.replace('_', ' ')} [{u}]" if u else name.replace("_", " ")
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix) and len(name) > len(suffix):
            return f"{name[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return name.replace("_", " ")


def number(v: object, digits: int = 4) -> str:
    """A number with ``digits`` significant digits (no 14-digit floats); NaN and None as a dash."""
    if v is None:
        return "–"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "–"
        if math.isinf(f):
            return "∞" if f > 0 else "−∞"
        if f != 0 and (abs(f) >= 1e6 or abs(f) < 1e-3):
            return f"{f:.{digits - 1}e}"
        return f"{f:.{digits}g}" if abs(f) < 10 ** digits else f"{f:.0f}"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {number(x, digits)}" for k, x in v.items())
    return str(v)


def styled_table(df: pd.DataFrame, *, units: Mapping[str, str] | None = None, digits: int = 4,
                 good: Mapping[str, bool] | None = None, max_rows: int = 400) -> str:
    """The HTML of ``df`` through ``pandas.io.formats.style.Styler`` in a sideways-scrolling box.

    Boolean columns read yes/no, green when the value is the good one (``good[col]``, default
    True) and red otherwise. Numbers get ``digits`` significant digits; dicts print as
    ``k = v`` lists."""
    good = dict(good or {})
    df = df.head(max_rows).reset_index(drop=True)
    bool_cols = [c for c in df.columns if pd.api.types.is_bool_dtype(df[c]) or
                 (df[c].dtype == object and len(df[c]) and all(isinstance(x, bool | np.bool_ | None) for x in df[c])
                  and any(isinstance(x, bool | np.bool_) for x in df[c]))]
    text_cols = [c for c in df.columns if c not in bool_cols and not pd.api.types.is_numeric_dtype(df[c])]
    shown = df.rename(columns={c: header(str(c), units) for c in df.columns})
    names = dict(zip(df.columns, shown.columns, strict=True))

    classes = pd.DataFrame("", index=shown.index, columns=shown.columns)
    for c in bool_cols:
        want = good.get(c, True)
        classes[names[c]] = ["" if x is None else ("good" if bool(x) == want else "bad") for x in df[c]]
    for c in text_cols:
        classes[names[c]] = "l"
    st = shown.style.format(lambda v: html.escape(number(v, digits)), na_rep="–").hide(axis="index")
    st = st.set_td_classes(classes)
    return f'<div class="tbl">{st.to_html()}</div>'


@dataclass
class Section:
    title: str
    parts: list[str | _Figure] = field(default_factory=list)
    anchor: str = ""

    def text(self, text: str) -> Section:
        self.parts.append(f"<p>{html.escape(text)}</p>")
        return self

    def note(self, text: str) -> Section:
        self.parts.append(f'<p class="note">{html.escape(text)}</p>')
        return self

    def heading(self, text: str) -> Section:
        self.parts.append(f"<h3>{html.escape(text)}</h3>")
        return self

    def raw(self, fragment: str) -> Section:
        self.parts.append(fragment)
        return self

    def table(self, df: pd.DataFrame, *, units: Mapping[str, str] | None = None, digits: int = 4,
              good: Mapping[str, bool] | None = None, max_rows: int = 400) -> Section:
        self.parts.append(styled_table(df, units=units, digits=digits, good=good, max_rows=max_rows))
        return self

    def details(self, summary: str, inner: str) -> Section:
        """``inner`` HTML behind a ``<details>`` disclosure (closed until clicked)."""
        self.parts.append(f"<details><summary>{html.escape(summary)}</summary>{inner}</details>")
        return self

    def svg_figure(self, svg: str | Drawing, caption: str, *, fig_id: str = "") -> Section:
        """An inline SVG figure (a long trace): the wheel zooms, a drag pans, a double click resets.
        A :class:`Drawing` (``kind="svg"``) is drawn by :func:`render` with every other one."""
        self.parts.append(_Figure(svg, caption, fig_id, zoom=True) if isinstance(svg, Drawing)
                          else _svg_figure(svg, caption, fig_id))
        return self

    def figure(self, png: bytes | Drawing, caption: str, *, fig_id: str = "") -> Section:
        """A PNG figure; a :class:`Drawing` is drawn by :func:`render` with every other one."""
        self.parts.append(_Figure(png, caption, fig_id, zoom=False) if isinstance(png, Drawing)
                          else _png_figure(png, caption, fig_id))
        return self


@dataclass
class _Figure:
    """A figure of a section not drawn yet (its place in the section's parts)."""

    drawing: Drawing
    caption: str
    fig_id: str
    zoom: bool

    def html(self, drawn: bytes | str) -> str:
        if self.zoom:
            return _svg_figure(drawn if isinstance(drawn, str) else drawn.decode(), self.caption, self.fig_id)
        return _png_figure(drawn if isinstance(drawn, bytes) else drawn.encode(), self.caption, self.fig_id)


def _svg_figure(svg: str, caption: str, fig_id: str) -> str:
    ident = f' id="{html.escape(fig_id)}"' if fig_id else ""
    return (f'<figure{ident} class="fig zoom">{svg}<figcaption>{html.escape(caption)} '
            "(wheel: zoom, drag: pan, double click: reset)</figcaption></figure>")


def _png_figure(png: bytes, caption: str, fig_id: str) -> str:
    b64 = base64.b64encode(png).decode()
    ident = f' id="{html.escape(fig_id)}"' if fig_id else ""
    return (f'<figure{ident} class="fig"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>')


#: Zoom and pan of the inline SVG figures through their viewBox (no library, no network).
ZOOM_JS = """
document.querySelectorAll('figure.zoom svg').forEach(function (svg) {
  var vb0 = svg.viewBox.baseVal, home = [vb0.x, vb0.y, vb0.width, vb0.height], drag = null;
  function set(v) { svg.setAttribute('viewBox', v.join(' ')); }
  function cur() { var b = svg.viewBox.baseVal; return [b.x, b.y, b.width, b.height]; }
  function at(ev) { var r = svg.getBoundingClientRect(), v = cur();
    return [v[0] + (ev.clientX - r.left) / r.width * v[2], v[1] + (ev.clientY - r.top) / r.height * v[3]]; }
  svg.addEventListener('wheel', function (ev) {
    ev.preventDefault();
    var k = ev.deltaY < 0 ? 0.8 : 1.25, p = at(ev), v = cur();
    var w = Math.min(home[2], v[2] * k), h = Math.min(home[3], v[3] * k);
    set([p[0] - (p[0] - v[0]) * w / v[2], p[1] - (p[1] - v[1]) * h / v[3], w, h]);
  }, {passive: false});
  svg.addEventListener('pointerdown', function (ev) { drag = [ev.clientX, ev.clientY, cur()]; });
  window.addEventListener('pointerup', function () { drag = null; });
  svg.addEventListener('pointermove', function (ev) {
    if (!drag) return;
    var r = svg.getBoundingClientRect(), v = drag[2];
    set([v[0] - (ev.clientX - drag[0]) / r.width * v[2], v[1] - (ev.clientY - drag[1]) / r.height * v[3], v[2], v[3]]);
  });
  svg.addEventListener('dblclick', function () { set(home); });
});
"""


def render(title: str, sections: list[Section], *, subtitle: str = "") -> str:
    """The page; the figures given as drawings are drawn here, side by side (:func:`render_all`)."""
    pending = [p for s in sections for p in s.parts if isinstance(p, _Figure)]
    drawn = dict(zip(map(id, pending), render_all([p.drawing for p in pending]), strict=True))
    body = [f"<h1>{html.escape(title)}</h1>"]
    if subtitle:
        body.append(f"<p>{html.escape(subtitle)}</p>")
    toc = "".join(f'<li><a href="#{s.anchor or f"s{i}"}">{html.escape(s.title)}</a></li>'
                  for i, s in enumerate(sections))
    body.append(f"<nav><ol>{toc}</ol></nav>")
    for i, s in enumerate(sections):
        body.append(f'<section id="{s.anchor or f"s{i}"}"><h2>{html.escape(s.title)}</h2>')
        body.extend(p.html(drawn[id(p)]) if isinstance(p, _Figure) else p for p in s.parts)
        body.append("</section>")
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{html.escape(title)}"
            f"</title><style>{CSS}</style></head><body>{''.join(body)}<script>{ZOOM_JS}</script></body></html>")
