"""A small SVG chart writer for the benchmarks (no plotting library needed).

A chart is one or more panels stacked vertically that share the x axis; each panel has its
own y axis (linear or log 10) and draws series as lines, steps or markers::

    chart = Chart("title", x_label="object seen")
    p = chart.panel("evaluations", log=True, height=260)
    p.add(xs, ys, kind="markers", label="grasped from the base", marker="circle", color="#1f77b4")
    p.add(xs, med, kind="line", label="running median", color="#d62728", width=2)
    chart.vline(10.5, "second half")
    chart.write("learning.svg")

Values that are None or not finite are left out (a line is broken there). Markers are
"circle", "square", "triangle", "cross" and "diamond"; ``fill=False`` draws them hollow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#7f7f7f")


def _ok(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _fmt(v: float) -> str:
    return f"{v:.2f}".rstrip("0").rstrip(".")


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values covering [lo, hi], about ``n`` of them."""
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.floor(lo / step) * step
    ticks = []
    v = first
    while v <= hi + 1e-9 * step:
        ticks.append(round(v, 10))
        v += step
    return ticks


def log_ticks(lo: float, hi: float) -> list[float]:
    """1, 2, 5 times the powers of ten covering [lo, hi] (only the powers when that is many)."""
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    mults = (1, 2, 5) if b - a <= 3 else (1,)
    return [m * 10 ** e for e in range(a, b + 1) for m in mults if lo <= m * 10 ** e <= hi * 1.0001]


@dataclass
class Series:
    xs: list
    ys: list
    kind: str = "line"  # line | step | markers
    label: str | None = None
    color: str = PALETTE[0]
    width: float = 1.5
    marker: str = "circle"
    size: float = 4.0
    fill: bool = True
    dash: str | None = None


@dataclass
class Panel:
    y_label: str
    log: bool = False
    height: int = 240
    y_min: float | None = None
    y_max: float | None = None
    integer: bool = False  # ticks on whole numbers only
    series: list = field(default_factory=list)

    def add(self, xs, ys, **kw) -> Series:
        s = Series(list(xs), list(ys), **kw)
        if "color" not in kw:
            s.color = PALETTE[len(self.series) % len(PALETTE)]
        self.series.append(s)
        return s

    def y_range(self) -> tuple[float, float]:
        vals = [y for s in self.series for y in s.ys if _ok(y) and (not self.log or y > 0)]
        lo = self.y_min if self.y_min is not None else (min(vals) if vals else 0.0)
        hi = self.y_max if self.y_max is not None else (max(vals) if vals else 1.0)
        if self.log:  # limits given are kept; the others go out to a power of ten
            lo = max(lo, 1e-9)
            if self.y_min is None:
                lo = 10 ** math.floor(math.log10(lo))
            if self.y_max is None:
                hi = 10 ** math.ceil(math.log10(max(hi, lo * 1.0001)))
        else:
            if hi <= lo:
                hi = lo + 1.0
            ticks = nice_ticks(lo, hi)
            lo, hi = min(lo, ticks[0]), max(hi, ticks[-1])
        return lo, hi

    def ticks(self, lo: float, hi: float) -> list[float]:
        if self.log:
            return log_ticks(lo, hi)
        t = nice_ticks(lo, hi)
        return [v for v in t if not self.integer or float(v).is_integer()] or t


class Chart:
    """Panels sharing an x axis, written as one SVG file."""

    def __init__(self, title: str, x_label: str = "", width: int = 900, x_min=None, x_max=None):
        self.title, self.x_label, self.width = title, x_label, width
        self.x_min, self.x_max = x_min, x_max
        self.panels: list[Panel] = []
        self.vlines: list[tuple[float, str]] = []
        self.notes: list[str] = []
        self.left, self.right, self.top, self.gap, self.bottom = 70, 250, 40, 45, 55

    def panel(self, y_label: str, **kw) -> Panel:
        p = Panel(y_label, **kw)
        self.panels.append(p)
        return p

    def vline(self, x: float, label: str = "") -> None:
        self.vlines.append((x, label))

    def note(self, text: str) -> None:
        """Text under the chart, wrapped to its width."""
        per_line = max(20, int((self.width - self.left - 10) / 6.2))  # 11 px sans: about 6 px a character
        line = ""
        for word in text.split():
            if line and len(line) + 1 + len(word) > per_line:
                self.notes.append(line)
                line = word
            else:
                line = f"{line} {word}" if line else word
        if line:
            self.notes.append(line)

    def _x_range(self) -> tuple[float, float]:
        xs = [x for p in self.panels for s in p.series for x in s.xs if _ok(x)]
        lo = self.x_min if self.x_min is not None else (min(xs) if xs else 0.0)
        hi = self.x_max if self.x_max is not None else (max(xs) if xs else 1.0)
        return (lo, hi if hi > lo else lo + 1.0)

    def svg(self) -> str:
        W = self.width
        plot_w = W - self.left - self.right
        H = self.top + sum(p.height for p in self.panels) + self.gap * (len(self.panels) - 1) + self.bottom
        H += 16 * len(self.notes)
        x0, x1 = self._x_range()

        def sx(x):
            return self.left + (x - x0) / (x1 - x0) * plot_w

        out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" '
               'font-family="DejaVu Sans, Arial, sans-serif" font-size="12">',
               f'<rect x="0" y="0" width="{W}" height="{H}" fill="white"/>',
               f'<text x="{W / 2:.1f}" y="22" text-anchor="middle" font-size="15">{escape(self.title)}</text>']
        y_top = self.top
        for i, p in enumerate(self.panels):
            lo, hi = p.y_range()
            ph = p.height

            def sy(y, lo=lo, hi=hi, ph=ph, y_top=y_top, log=p.log):
                if log:
                    f = (math.log10(y) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
                else:
                    f = (y - lo) / (hi - lo)
                return y_top + ph - f * ph

            out.append(f'<rect x="{self.left}" y="{y_top}" width="{plot_w}" height="{ph}" fill="none" stroke="#444"/>')
            for t in p.ticks(lo, hi):
                y = sy(t)
                out.append(f'<line x1="{self.left}" y1="{y:.1f}" x2="{self.left + plot_w}" y2="{y:.1f}" '
                           'stroke="#ddd" stroke-width="0.8"/>')
                out.append(f'<text x="{self.left - 6}" y="{y + 4:.1f}" text-anchor="end">{_fmt(t)}</text>')
            for t in [v for v in nice_ticks(x0, x1, 10) if x0 <= v <= x1]:
                x = sx(t)
                out.append(f'<line x1="{x:.1f}" y1="{y_top}" x2="{x:.1f}" y2="{y_top + ph}" stroke="#eee" '
                           'stroke-width="0.8"/>')
                if i == len(self.panels) - 1:
                    out.append(f'<text x="{x:.1f}" y="{y_top + ph + 16}" text-anchor="middle">{_fmt(t)}</text>')
            for xv, label in self.vlines:
                x = sx(xv)
                out.append(f'<line x1="{x:.1f}" y1="{y_top}" x2="{x:.1f}" y2="{y_top + ph}" stroke="#888" '
                           'stroke-dasharray="5,4"/>')
                if i == 0 and label:
                    out.append(f'<text x="{x + 4:.1f}" y="{y_top + 13}" fill="#555">{escape(label)}</text>')
            yl = y_top + ph / 2
            out.append(f'<text x="16" y="{yl:.1f}" text-anchor="middle" transform="rotate(-90 16 {yl:.1f})">'
                       f'{escape(p.y_label)}</text>')
            out.append(f'<clipPath id="clip{i}"><rect x="{self.left}" y="{y_top}" width="{plot_w}" '
                       f'height="{ph}"/></clipPath>')
            out.append(f'<g clip-path="url(#clip{i})">')
            for s in p.series:
                out += _draw(s, sx, sy, p.log)
            out.append("</g>")
            ly = y_top + 8
            for s in p.series:
                if not s.label:
                    continue
                lx = self.left + plot_w + 14
                if s.kind == "markers":
                    out.append(_marker(s, lx + 12, ly + 6))
                else:
                    dash = f' stroke-dasharray="{s.dash}"' if s.dash else ""
                    out.append(f'<line x1="{lx}" y1="{ly + 6}" x2="{lx + 24}" y2="{ly + 6}" stroke="{s.color}" '
                               f'stroke-width="{s.width}"{dash}/>')
                out.append(f'<text x="{lx + 30}" y="{ly + 10}">{escape(s.label)}</text>')
                ly += 20
            y_top += ph + self.gap
        y_axis_end = y_top - self.gap
        out.append(f'<text x="{self.left + plot_w / 2:.1f}" y="{y_axis_end + 36}" text-anchor="middle">'
                   f'{escape(self.x_label)}</text>')
        for k, text in enumerate(self.notes):
            out.append(f'<text x="{self.left}" y="{y_axis_end + 56 + 16 * k}" fill="#555" font-size="11">'
                       f'{escape(text)}</text>')
        out.append("</svg>")
        return "\n".join(out) + "\n"

    def write(self, path) -> Path:
        p = Path(path)
        p.write_text(self.svg(), encoding="utf-8")
        return p


def _marker(s: Series, x: float, y: float) -> str:
    r = s.size
    fill = s.color if s.fill else "white"
    style = f'fill="{fill}" stroke="{s.color}" stroke-width="1.3"'
    if s.marker == "square":
        return f'<rect x="{x - r:.1f}" y="{y - r:.1f}" width="{2 * r:.1f}" height="{2 * r:.1f}" {style}/>'
    if s.marker == "triangle":
        pts = f"{x:.1f},{y - r * 1.2:.1f} {x - r * 1.1:.1f},{y + r * 0.8:.1f} {x + r * 1.1:.1f},{y + r * 0.8:.1f}"
        return f'<polygon points="{pts}" {style}/>'
    if s.marker == "diamond":
        pts = f"{x:.1f},{y - r * 1.3:.1f} {x + r:.1f},{y:.1f} {x:.1f},{y + r * 1.3:.1f} {x - r:.1f},{y:.1f}"
        return f'<polygon points="{pts}" {style}/>'
    if s.marker == "cross":
        return (f'<path d="M{x - r:.1f},{y - r:.1f}L{x + r:.1f},{y + r:.1f}M{x - r:.1f},{y + r:.1f}L{x + r:.1f},'
                f'{y - r:.1f}" stroke="{s.color}" stroke-width="1.8"/>')
    return f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{r:.1f}" {style}/>'


def _draw(s: Series, sx, sy, log: bool) -> list[str]:
    pts = [(x, y) for x, y in zip(s.xs, s.ys)]
    good = [(x, y) if _ok(x) and _ok(y) and (not log or y > 0) else None for x, y in pts]
    if s.kind == "markers":
        return [_marker(s, sx(p[0]), sy(p[1])) for p in good if p is not None]
    dash = f' stroke-dasharray="{s.dash}"' if s.dash else ""
    out, run = [], []

    def flush():
        if len(run) >= 2 or (run and s.kind == "step"):
            out.append(f'<polyline points="{" ".join(run)}" fill="none" stroke="{s.color}" '
                       f'stroke-width="{s.width}" stroke-linejoin="round"{dash}/>')
        run.clear()

    prev = None
    for p in good:
        if p is None:
            flush()
            prev = None
            continue
        x, y = sx(p[0]), sy(p[1])
        if s.kind == "step" and prev is not None:
            run.append(f"{x:.1f},{prev:.1f}")
        run.append(f"{x:.1f},{y:.1f}")
        prev = y
    flush()
    return out
