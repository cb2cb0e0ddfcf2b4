"""The reproduction's figures (matplotlib, written to PNG): Figs. 1-3 of [Petric2014]_."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import LogFormatter  # noqa: E402

from cmp.experiments import ReachingResult, ReachingScenario  # noqa: E402
from cmp.wall_test import WallResult  # noqa: E402

BLUE, RED, GREEN = "#1f5fbf", "#d62728", "#2ca02c"
DPI = 130
PNG = {"compress_level": 3}  # zlib level: a third of the default 6's encoding time, files ~10 % larger


def _margins(fig, left=0.75, right=0.15, bottom=0.5, top=0.4, wspace=0.3, hspace=0.45) -> None:
    """Fixed margins in inches (a constrained layout solves them at every save, half its cost)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(
        left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, wspace=wspace, hspace=hspace
    )


class PlainLogFormatter(LogFormatter):
    """matplotlib's choice of which log-axis ticks to label, each label a plain number (0.1, 1,
    10, 100), not a typeset power of ten (``10^{-1}``) nor ``1e-01``."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        return f"{x:g}" if super().__call__(x, pos) else ""


def plain_log_labels(axis) -> None:
    """Tick labels of a log or symlog axis as plain numbers (:class:`PlainLogFormatter`): plainer
    to read for errors in mm and forces in N, and the figures need no mathtext parser (its first
    use costs a tenth of a second)."""
    axis.set_major_formatter(PlainLogFormatter(labelOnlyBase=False))
    axis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.4)))


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    plt.close(fig)


_AXES = "xyz"


def _in_plane(scenario: ReachingScenario) -> tuple:
    """Coordinates in the targets' plane (a function of points (..., d)) and the two axis labels:
    the plane's own axes for a 3-D robot, x and y for the planar arm."""
    u, v = scenario.axes
    if scenario.plane is None and len(scenario.y0) == 2:
        return (lambda p: np.asarray(p)[..., :2]), ("x [m]", "y [m]")

    def label(a: np.ndarray) -> str:
        k = int(np.argmax(np.abs(a)))
        sign = "" if a[k] > 0 else "-"
        return f"{sign}{_AXES[k]} [m]" if abs(abs(a[k]) - 1) < 1e-9 else "in-plane [m]"

    return (lambda p: np.stack([np.asarray(p) @ u, np.asarray(p) @ v], axis=-1)), (label(u), label(v))


def fig1(scenario: ReachingScenario, r: ReachingResult, path: Path) -> None:
    """Initial (blue) and learned (red) paths for every target; one target in detail. A 3-D
    robot's paths and posture are drawn in the targets' plane (projected onto it)."""
    fig = plt.figure(figsize=(11, 5.2))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.15, 1])
    _margins(fig, right=0.35, wspace=0.22, hspace=0.4)
    ax = fig.add_subplot(gs[:, 0])
    arm = scenario.make_robot()
    flat, (xlabel, ylabel) = _in_plane(scenario)
    pts = flat(arm.points(scenario.initial_configuration(arm)))
    ax.plot(pts[:, 0], pts[:, 1], "-o", color=GREEN, lw=3, ms=5, label="initial posture")
    for j, (first, last) in enumerate(zip(r.first, r.pre_bump)):
        yd, y1, yl = flat(first.y_d), flat(first.y), flat(last.y)
        ax.plot(yd[:, 0], yd[:, 1], ":", color="k", lw=1.2, label="desired" if j == 0 else None)
        ax.plot(y1[:, 0], y1[:, 1], color=BLUE, lw=1, label="iteration 1" if j == 0 else None)
        ax.plot(
            yl[:, 0],
            yl[:, 1],
            color=RED,
            lw=1.4,
            label=f"iteration {r.rms_error.shape[0] if r.bump_at is None else r.bump_at - 1}" if j == 0 else None,
        )
    ax.plot(*flat(r.targets).T, "kx", ms=7)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    robot = "" if scenario.robot.is_planar else f" ({scenario.robot.model}, in the targets' plane)"
    ax.set_title(f"{len(r.targets)} reaches: before and after learning{robot}")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    j = r.detail_target
    for row, (ex, title) in enumerate(((r.first[j], "iteration 1 (TP = 0)"), (r.pre_bump[j], "after learning"))):
        a = fig.add_subplot(gs[row, 1])
        half = len(ex.t) // 2
        for d, name in enumerate(_AXES[: ex.y.shape[1]]):
            a.plot(ex.t[:half], ex.y_d[:half, d], ":", color="k", lw=1.5)
            a.plot(ex.t[:half], ex.y[:half, d], color=(BLUE, RED, GREEN)[d], lw=1.3, label=f"{name} actual")
        a.set_title(f"target {j + 1}, first half of the movement, {title}: RMS {ex.rms_error * 1e3:.2f} mm", fontsize=9)
        a.set_ylabel("position [m]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="center right")
    a.set_xlabel("t [s]")
    _save(fig, path)


def fig2(r: ReachingResult, path: Path) -> None:
    """TPs of the detail target over the learning iterations against the ideal torques: inverse
    dynamics RNEA(q_d, q_d', q_d'') of the desired motion along the joint path that realises y_d."""
    j = r.detail_target
    n_pre = len(r.tp_history) if r.bump_at is None else r.bump_at - 1
    hist, ideal, t = r.tp_history[:n_pre], r.ideal[j], r.pre_bump[j].t
    n = hist.shape[2]
    fig, grid = plt.subplots(n, 1, figsize=(8, 2.3 * n), sharex=True, squeeze=False)
    _margins(fig, bottom=0.5, top=0.35, hspace=0.12)
    axes = list(grid[:, 0])
    cmap = plt.get_cmap("Blues")
    shades = [cmap(0.25 + 0.6 * i / n_pre) for i in range(1, n_pre)]
    for k, ax in enumerate(axes):
        # the iterations in between as one collection of lines (one artist, not one each: a third
        # of the figure's drawing time), under the lines drawn after it
        tps = np.stack([np.broadcast_to(t, hist[1:, :, k].shape), hist[1:, :, k]], axis=-1)
        ax.add_collection(LineCollection(list(tps), colors=shades, linewidths=0.7, zorder=2), autolim=True)
        ax.plot(t, hist[0, :, k], color=RED, lw=1.5, label="initial TP")
        final = r.pre_bump[j].tau_f[:, k]
        ax.plot(t, final, color=BLUE, lw=2.5, label=f"TP after {n_pre} iterations")
        ax.plot(t, ideal[:, k], ":", color="k", lw=1.8, label="ideal: RNEA of the desired motion")
        ax.set_ylabel(f"joint {k + 1} [N m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3, loc="upper right")
    axes[0].set_title(
        f"Torque primitives of target {j + 1} over {n_pre} iterations; relative RMS to the ideal "
        f"{r.tp_vs_id[j] * 100:.1f} %"
    )
    axes[-1].set_xlabel("t [s]")
    _save(fig, path)


def fig3(r: ReachingResult, w: WallResult | str, path: Path) -> None:
    """Mean +- std tracking error over iterations with the change of dynamics; wall forces (or,
    when there was no collision test, why)."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    _margins(fig, left=0.7, right=0.5, top=0.6, wspace=0.2)
    it = np.arange(1, len(r.mean_rms) + 1)
    m, s = r.mean_rms * 1e3, r.rms_error.std(axis=1) * 1e3
    a.fill_between(it, np.maximum(m - s, 1e-3), m + s, color=BLUE, alpha=0.25, label="± std over targets")
    a.plot(it, m, "-o", color=BLUE, ms=3, label="mean RMS error")
    if r.bump_at:
        a.axvline(r.bump_at - 0.5, color=RED, ls="--", lw=1, label=f"dynamics change (iteration {r.bump_at})")
    a.axhline(10, color="gray", ls=":", lw=1)
    a.set_yscale("log")
    plain_log_labels(a.yaxis)
    a.set_xlabel("iteration")
    a.set_ylabel("RMS tracking error [mm]")
    a.set_title("Learning and re-adaptation")
    a.grid(alpha=0.3, which="both")
    a.legend(fontsize=8)
    if isinstance(w, str):
        b.set_axis_off()
        b.text(0.5, 0.5, "No collision test:\n" + textwrap.fill(w, 60), ha="center", va="center", fontsize=9)
        _save(fig, path)
        return
    for ex, name, color, z in ((w.cmp, "CMP", BLUE, 3), (w.high_gain, "high-gain feedback", RED, 2)):
        f = np.linalg.norm(ex.force, axis=1)  # the CMP on top: its short impact spikes stay visible
        b.plot(ex.t, f, color=color, lw=1.5, zorder=z, label=f"{name}: impulse {ex.impulse:.3g} N s")
    b.set_xlabel("t [s]")
    b.set_ylabel("contact force |F| [N]")
    b.set_yscale("symlog", linthresh=10)
    plain_log_labels(b.yaxis)
    hg = w.high_gain_gains
    b.set_title(
        f"Unforeseen wall, both at {w.control_period * 1e3:g} ms control: impulse ratio {w.ratio:.1f}\n"
        f"(high gain Kp {hg.kp:.3g}, Kd {hg.kd:.3g}: free-space RMS {w.high_gain_free.rms_error * 1e3:.1f} mm"
        f" vs the CMP's {w.cmp_free.rms_error * 1e3:.2f} mm)",
        fontsize=9,
    )
    b.grid(alpha=0.3)
    b.legend(fontsize=8)
    _save(fig, path)


def save_all(out: Path, scenario: ReachingScenario, r: ReachingResult, w: WallResult | str) -> None:
    fig1(scenario, r, out / "fig1.png")
    fig2(r, out / "fig2.png")
    fig3(r, w, out / "fig3.png")
