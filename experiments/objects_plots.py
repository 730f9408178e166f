"""Small Pillow charts of the objects experiments (``objects_r2r.py``, ``objects_world.py``)."""

from __future__ import annotations

from pathlib import Path

COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207)]
LEGEND_W = 270  # pixels right of the plot for the legend


def line_png(path: Path, xs: list[float], series: dict[str, list[float]], xlabel: str, ylabel: str,
             title: str, y_range: tuple[float, float] | None = None) -> None:
    """A small line chart: one coloured polyline per series, a y grid, the legend (with each series'
    last value) right of the plot; ``y_range`` fixes the y axis (default: 0 to 1.1 x the largest)."""
    from PIL import Image, ImageDraw

    w, h, pad = 640 + LEGEND_W, 400, 60
    right = w - LEGEND_W  # the plot's right edge
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    values = [v for ys in series.values() for v in ys]
    lo, hi = y_range or (min(0.0, min(values)), max(values) * 1.1 or 1.0)

    def xy(x: float, y: float) -> tuple[float, float]:
        return (pad + (x - xs[0]) / ((xs[-1] - xs[0]) or 1) * (right - 2 * pad),
                h - pad - (y - lo) / (hi - lo) * (h - 2 * pad))

    d.rectangle([pad, pad, right - pad, h - pad], outline=(150, 150, 150))
    for k in range(6):  # y grid with labels
        y = lo + (hi - lo) * k / 5
        d.line([xy(xs[0], y), xy(xs[-1], y)], fill=(230, 230, 230))
        d.text((pad - 40, xy(xs[0], y)[1] - 6), f"{y:.3f}", fill="black")
    d.text((pad, 15), title, fill="black")
    d.text((pad, h - 25), xlabel, fill="black")
    d.text((5, pad - 25), ylabel, fill="black")
    for x in xs:
        d.text((xy(x, lo)[0] - 10, h - pad + 5), f"{x:g}", fill="black")
    for i, (name, ys) in enumerate(series.items()):
        c = COLOURS[i % len(COLOURS)]
        pts = [xy(x, y) for x, y in zip(xs, ys, strict=True)]
        d.line(pts, fill=c, width=3)
        for px, py in pts:
            d.ellipse([px - 4, py - 4, px + 4, py + 4], fill=c)
        d.text((right - pad + 15, pad + 5 + 18 * i), f"{name}: " + " / ".join(f"{y:.3f}" for y in ys), fill=c)
    img.save(path)


def bar_png(path: Path, groups: list[str], series: dict[str, list[float]], ylabel: str, title: str) -> None:
    """Grouped bars: one group per label in ``groups``, one coloured bar per series, values on top."""
    from PIL import Image, ImageDraw

    w, h, pad = max(640, 130 * len(groups) + 120), 420, 60
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    hi = max(v for ys in series.values() for v in ys) * 1.15 or 1.0
    slot = (w - 2 * pad) / len(groups)
    bar = slot * 0.8 / len(series)
    d.rectangle([pad, pad, w - pad, h - pad], outline=(150, 150, 150))
    d.text((pad, 15), title, fill="black")
    d.text((5, pad - 20), ylabel, fill="black")
    for g, label in enumerate(groups):
        d.text((pad + g * slot + 4, h - pad + 8), label, fill="black")
        for i, ys in enumerate(series.values()):
            x0 = pad + g * slot + slot * 0.1 + i * bar
            y0 = h - pad - ys[g] / hi * (h - 2 * pad)
            d.rectangle([x0, y0, x0 + bar - 2, h - pad], fill=COLOURS[i % len(COLOURS)])
            d.text((x0, y0 - 14), f"{ys[g]:.3f}", fill="black")
    for i, name in enumerate(series):
        d.text((w - pad - 200, pad + 10 + 15 * i), name, fill=COLOURS[i % len(COLOURS)])
    img.save(path)
