"""``OUT/summary.png``: a sweep's headline figures against its swept parameters.

    one parameter   a curve per figure
    two             a heatmap per figure (cells: the mean over runs that share both values; drawn
                    as points coloured by the figure when the runs are random draws, not a grid)
    three or more   each parameter's main effect: the figure's mean over the runs at each of its
                    values (the band: their min and max), one row of panels per figure

A run without the figure (it diverged, or never re-adapted within its iterations) is left out of
the means and, in a heatmap, drawn as a grey cell.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

HEADLINES = (
    ("converged_mean_rms_error_m", "mean RMS error before the change [mm]", 1e3, True),
    ("readapt_iterations", "re-adaptation [iterations]", 1.0, False),
    ("tp_vs_id_relative_rms", "TP vs inverse dynamics [relative RMS]", 1.0, True),
    ("wall.ratio", "wall impulse, high gain / CMP [-]", 1.0, False),
)
"""(column, label, scale, log scale): the figures of the summary."""


def _num(v: Any) -> float:
    """A cell as a float (rows read back from results.csv hold text); NaN when it has none."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x if math.isfinite(x) else math.nan


def _canon(v: Any) -> Any:
    """A parameter's value as a number where it is one, else as text: a row read back from
    results.csv ("60.0") and one just run (60.0) then agree."""
    if isinstance(v, bool) or v in ("True", "False"):
        return str(v)
    x = _num(v)
    return str(v) if math.isnan(x) else x


def _key(v: Any) -> tuple:
    """Sort numbers by value, the rest (robots, laws) by name."""
    x = _num(v)
    return (0, x, "") if not math.isnan(x) else (1, 0.0, str(v))


def save(rows: list[dict[str, Any]], swept: list[str], path: Path) -> Path | None:
    """Draw the summary of ``rows`` against the parameters ``swept``; None when nothing varies."""
    if not swept or not rows:
        return None
    rows = [r | {n: _canon(r.get(n)) for n in swept} for r in rows]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heads = [h for h in HEADLINES if any(not math.isnan(_num(r.get(h[0]))) for r in rows)] or list(HEADLINES)
    if len(swept) == 1:
        fig, axs = plt.subplots(1, len(heads), figsize=(3.6 * len(heads), 3.3), squeeze=False, layout="constrained")
        for ax, h in zip(axs[0], heads):
            _effect(ax, rows, swept[0], h)
    elif len(swept) == 2:
        cols = 2 if len(heads) == 4 else len(heads)
        lines = len(heads) // cols
        fig, axs = plt.subplots(lines, cols, figsize=(4.6 * cols, 3.6 * lines), squeeze=False, layout="constrained")
        for ax, h in zip(axs.flat, heads):
            _heatmap(fig, ax, rows, swept[0], swept[1], h)
    else:
        fig, axs = plt.subplots(
            len(heads), len(swept), figsize=(3.2 * len(swept), 2.6 * len(heads)), squeeze=False, layout="constrained"
        )
        for i, h in enumerate(heads):
            for j, name in enumerate(swept):
                _effect(axs[i][j], rows, name, h, label=j == 0)
    n_bad = sum(r.get("status") != "ok" for r in rows)
    note = f"{len(rows)} runs" + (f", {n_bad} not ok, left out" if n_bad else "")
    if len(swept) == 2:
        note += "; a cell: the mean of its runs, n/a: none has the figure (diverged, or not re-adapted within the run)"
    elif len(swept) > 2:
        note += "; main effects: each figure's mean over the runs at a value (band: their min to max)"
    fig.suptitle(note, fontsize=8)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _groups(rows: list[dict], name: str, column: str, scale: float) -> tuple[list, list[list[float]]]:
    values = sorted({r[name] for r in rows if name in r}, key=_key)
    ys = [[_num(r.get(column)) * scale for r in rows if r.get(name) == v and r.get("status") == "ok"] for v in values]
    return values, [[y for y in g if not math.isnan(y)] for g in ys]


def _numeric(values: list) -> bool:
    return all(not math.isnan(_num(v)) and not isinstance(v, bool) for v in values)


def _effect(ax, rows: list[dict], name: str, head: tuple, label: bool = True) -> None:
    column, title, scale, log = head
    values, groups = _groups(rows, name, column, scale)
    xs = [_num(v) for v in values] if _numeric(values) else list(range(len(values)))
    pts = [(x, sum(g) / len(g), min(g), max(g)) for x, g in zip(xs, groups) if g]
    if pts:
        x, mean, lo, hi = zip(*pts)
        ax.plot(x, mean, "o-", ms=4, color="C0")
        if any(a != b for a, b in zip(lo, hi)):
            ax.fill_between(x, lo, hi, color="C0", alpha=0.2, lw=0)
    if not _numeric(values):
        ax.set_xticks(xs, [str(v) for v in values])
    elif len(xs) > 2 and min(xs) > 0 and max(xs) / min(xs) >= 20:
        ax.set_xscale("log")
    if log and pts and min(p[2] for p in pts) > 0 and max(p[3] for p in pts) / min(p[2] for p in pts) > 10:
        ax.set_yscale("log")
    ax.set_xlabel(name)
    ax.set_title(title if label else "", fontsize=9)
    if not label:
        ax.set_ylabel("")
    ax.grid(alpha=0.3, which="both")


def _heatmap(fig, ax, rows: list[dict], x_name: str, y_name: str, head: tuple) -> None:
    import numpy as np
    from matplotlib.colors import LogNorm

    column, title, scale, log = head
    xv = sorted({r[x_name] for r in rows}, key=_key)
    yv = sorted({r[y_name] for r in rows}, key=_key)
    if len(xv) * len(yv) > 4 * len(rows):  # random draws: too sparse for cells
        ok = [r for r in rows if r.get("status") == "ok" and not math.isnan(_num(r.get(column)))]
        c = [_num(r[column]) * scale for r in ok]
        norm = LogNorm() if log and c and min(c) > 0 else None
        sc = ax.scatter(
            [_num(r[x_name]) for r in ok], [_num(r[y_name]) for r in ok], c=c, norm=norm, s=30, cmap="viridis"
        )
        fig.colorbar(sc, ax=ax, shrink=0.85)
    else:
        grid = np.full((len(yv), len(xv)), np.nan)
        for i, y in enumerate(yv):
            for j, x in enumerate(xv):
                g = [
                    _num(r.get(column)) * scale
                    for r in rows
                    if r.get(x_name) == x and r.get(y_name) == y and r.get("status") == "ok"
                ]
                g = [v for v in g if not math.isnan(v)]
                if g:
                    grid[i, j] = sum(g) / len(g)
        finite = grid[np.isfinite(grid)]
        wide = finite.size and finite.min() > 0 and finite.max() / finite.min() > 10
        norm = LogNorm() if log and wide else None
        ax.set_facecolor("0.85")
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", norm=norm)
        fig.colorbar(im, ax=ax, shrink=0.85)
        if grid.size <= 100:
            for (i, j), v in np.ndenumerate(grid):
                r, g, b, _ = im.cmap(im.norm(v))
                dark = np.isnan(v) or 0.299 * r + 0.587 * g + 0.114 * b > 0.5  # text that reads on the cell (luma)
                text = "n/a" if np.isnan(v) else f"{v:.3g}"
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="k" if dark else "w")
        ax.set_xticks(range(len(xv)), [f"{_num(v):g}" if _numeric([v]) else str(v) for v in xv])
        ax.set_yticks(range(len(yv)), [f"{_num(v):g}" if _numeric([v]) else str(v) for v in yv])
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    ax.set_title(title, fontsize=9)
