"""The paper's claims beside ours, one column per learning law, as aligned plain text."""

from __future__ import annotations

PAPER = {
    "converged": "perfect matching (Fig. 1)",
    "to_1cm": "a few iterations (Fig. 3)",
    "readapt": "<= 10 iterations",
    "tp_vs_id": "similar shape and amplitude (Fig. 2)",
    "posture": "not reported",
    "ratio": "~9.4 (0.33 vs 0.035 N s)",
}


def _pair_mm(mean: float | None, worst: float | None) -> str:
    """Mean / worst errors in mm, or why there are none (a target diverged: no finite error)."""
    if mean is None or worst is None:
        return "a target diverged"
    return f"{mean * 1e3:.2f} / {worst * 1e3:.2f} mm"


def _cells(m: dict) -> list[str]:
    """One column of the table: our numbers for one law."""
    w, w1 = m["wall"], m.get("wall_1khz")
    r, r2 = m["readapt_iterations"], m["readapt_iterations_to_2x_pre_bump"]
    mm = 1e3

    def pct(x):
        return "n/a" if x is None else f"{x * 100:.1f} %"

    if "error" in w:  # no collision test (a wall through the arm at its start)
        wall, free = "not run: " + w["error"], "n/a"
    else:
        wall = f"{w['ratio']:.1f} ({w['high_gain_impulse_Ns']:.3g} vs {w['cmp_impulse_Ns']:.3g} N s)"
        if not w["accuracy_matched"]:
            wall += f"; high gain tracks at {w['high_gain_free_rms_error_m'] * mm:.1f} mm"
        free = f"{w['cmp_free_rms_error_m'] * mm:.2f} vs {w['high_gain_free_rms_error_m'] * mm:.2f} mm"
    cells = [
        _pair_mm(m["converged_mean_rms_error_m"], m["converged_worst_rms_error_m"]),
        str(m["iterations_to_1cm"]),
        ("no change" if m["inertia_bump_iteration"] is None else "not back within the run" if r is None else f"{r}")
        + ("" if r2 is None else f" (to 2x: {r2})"),
        pct(m["tp_vs_id_relative_rms"]),
        pct(m["feedback_share"]),
        "n/a" if m["posture_return_rad"] is None else f"{m['posture_return_rad']:.3f} rad",
        wall,
        free,
    ]
    if w1 is not None and "error" in w1:
        cells.append("not run")
    elif w1 is not None:
        cells.append(f"{w1['ratio']:.0f} (Kp {w1['high_gain_kp']:.3g}, {w1['high_gain_free_rms_error_m'] * mm:.2f} mm)")
    if "long_run" in m:
        lr = m["long_run"]
        peak = f"max {lr['max_mean_after_25_m'] * mm:.2f} mm at {lr['iteration_of_max']}"
        cells.append(f"{lr['ratio_to_iteration_25']:.2f} ({peak})")
    return cells


def table(columns: dict[str, dict], inertia: float, mass: float, payload_kg: float = 0.0) -> str:
    """The paper's claims beside ours (one column per law), as aligned plain text."""
    first = next(iter(columns.values()))
    changes = [f"inertia x{inertia:g}"] * (inertia != 1) + [f"mass x{mass:g}"] * (mass != 1)
    changes += [f"payload {payload_kg:g} kg"] * (payload_kg > 0)
    change = ", ".join(changes) or "no change"
    w = first["wall"]
    labels = [
        "tracking after learning (mean / worst RMS)",
        "iterations until mean RMS < 1 cm",
        f"re-adaptation after {change}, iterations",
        "TP vs inverse dynamics of the desired motion",
        "feedback share of the applied torque",
        "posture return |q(T) - q(0)|, worst target",
        f"wall impulse high gain / CMP, both at {w['control_period_s'] * 1e3:g} ms control",
        "free-space RMS, CMP vs high gain",
    ]
    paper = [
        PAPER["converged"],
        PAPER["to_1cm"],
        PAPER["readapt"],
        PAPER["tp_vs_id"],
        "",
        PAPER["posture"],
        PAPER["ratio"],
        "similar",
    ]
    if "wall_1khz" in first:
        labels.append("wall ratio, high gain at 1 kHz, accuracy-matched")
        paper.append("")
    if "long_run" in first:
        labels.append("long run: max mean after it. 25 / mean at 25")
        paper.append("")
    cols = {law: _cells(m) for law, m in columns.items()}
    rows = [("claim", "paper", *(f"ours ({law} law)" for law in cols))]
    rows += [(lab, pap, *(c[i] for c in cols.values())) for i, (lab, pap) in enumerate(zip(labels, paper))]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(wd) for c, wd in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines)
