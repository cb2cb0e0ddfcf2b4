"""The ``generalisation`` block of metrics.json and fig4.png (README, *Generalisation*)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cmp.generalisation_experiment import STARTS, GeneralisationResult, HeldOutResult, iterations_to

LEVEL = 1e-3  # [m], "iterations to 1 mm"


def _f(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _numbers(rms: dict[str, np.ndarray], first_impulse: np.ndarray, learned_impulse: np.ndarray) -> dict:
    """The issue's keys for a set of held-out targets (rms: per start, (iterations, targets))."""
    first = {s: float(rms[s][0].mean()) for s in STARTS}
    it_pred, it_zero = iterations_to(rms["predicted"], LEVEL), iterations_to(rms["zero"], LEVEL)
    clear = np.isfinite(first_impulse)
    fi = float(first_impulse[clear].mean()) if clear.any() else None
    li = float(learned_impulse[clear].mean()) if clear.any() else None
    worse = rms["predicted"][1] > rms["predicted"][0]
    return {
        "n_targets": int(rms["zero"].shape[1]),
        "first_try_mean_rms_error_m": first["predicted"],
        "nearest_first_try_mean_rms_error_m": first["nearest"],
        "zero_tp_first_try_mean_rms_error_m": first["zero"],
        "lwr_first_try_mean_rms_error_m": first["predicted_lwr"],
        "no_model_first_try_mean_rms_error_m": first["predicted_no_model"],
        "model_first_try_mean_rms_error_m": first["model"],
        "improvement_factor": first["zero"] / first["predicted"],
        "iterations_to_1mm_predicted": it_pred,
        "iterations_to_1mm_nearest": iterations_to(rms["nearest"], LEVEL),
        "iterations_to_1mm_zero": it_zero,
        "iterations_to_1mm_lwr": iterations_to(rms["predicted_lwr"], LEVEL),
        "iterations_to_1mm_no_model": iterations_to(rms["predicted_no_model"], LEVEL),
        "iterations_to_1mm_model": iterations_to(rms["model"], LEVEL),
        "iterations_saved_fraction": None if it_pred is None or it_zero is None else 1.0 - it_pred / it_zero,
        "first_try_wall_impulse_Ns": fi,
        "learned_wall_impulse_Ns": li,
        "wall_impulse_ratio_first_try_to_learned": None if fi is None or li is None else fi / li,
        "wall_impulse_ratio_worst_target": _f(np.nanmax(first_impulse / learned_impulse)) if clear.any() else None,
        "wall_targets": int(clear.sum()),
        "targets_worse_after_first_update": int(worse.sum()),
        "mean_rms_error_m": {s: [float(x) for x in rms[s].mean(axis=1)] for s in STARTS},
    }


def generalisation_metrics(g: GeneralisationResult) -> dict:
    """Over all held-out targets (the issue's keys), then per set, the models and their predictions."""
    sets: list[HeldOutResult] = g.sets
    rms = {s: g.rms(s) for s in STARTS}
    first = np.concatenate([s.first_try_impulse for s in sets])
    learned = np.concatenate([s.learned_impulse for s in sets])
    gp, lwr = g.gp.model, g.lwr.model
    out = {"n_database": g.n_database, "default_method": g.gp.method, **_numbers(rms, first, learned)}
    out["sets"] = {
        s.name: {
            **_numbers(s.rms, s.first_try_impulse, s.learned_impulse),
            "targets_m": s.targets.tolist(),
            "first_try_rms_error_m": {k: s.rms[k][0].tolist() for k in STARTS},
            "distance": [p.distance for p in s.predictions],
            "mean_predicted_tp_std_Nm": float(np.mean([p.tp_w_std.mean() for p in s.predictions])),
        }
        for s in sets
    }
    theta = getattr(gp, "theta", None)
    out["models"] = {
        "gp": {
            "kernel": gp.params.kernel,
            "length_scales_std": None if theta is None else [float(x) for x in np.exp(theta[:-2])],
            "amplitude": None if theta is None else float(np.exp(theta[-2])),
            "noise": None if theta is None else float(np.exp(theta[-1])),
            "linear_mean": bool(gp.linear),
        },
        "lwr": {"bandwidth_std": float(getattr(lwr, "h", np.nan))},
    }
    return out


def fig4(g: GeneralisationResult, path: Path) -> None:
    """First try per held-out target from every start and the mean learning curves."""
    import matplotlib.pyplot as plt

    from app.reproduce.figures import plain_log_labels

    colors = {
        "predicted": "#1f5fbf",
        "predicted_lwr": "#9467bd",
        "predicted_no_model": "#17becf",
        "model": "#2ca02c",
        "nearest": "#ff7f0e",
        "zero": "#d62728",
    }
    labels = {
        "predicted": "predicted (GP about the model)",
        "predicted_lwr": "predicted (LWR about the model)",
        "predicted_no_model": "predicted (GP, TPs alone)",
        "model": "the identified model alone",
        "nearest": "nearest stored",
        "zero": "zero TP",
    }
    fig, axes = plt.subplots(1, 1 + len(g.sets), figsize=(5 + 4.2 * len(g.sets), 4.4), layout="constrained")
    ax = axes[0]
    names = [f"{s.name} {k + 1}" for s in g.sets for k in range(len(s.targets))]
    x = np.arange(len(names))
    width = 0.8 / len(STARTS)
    for i, s in enumerate(STARTS):
        ax.bar(x + (i - (len(STARTS) - 1) / 2) * width, 1e3 * g.rms(s)[0], width, color=colors[s], label=labels[s])
    ax.set_yscale("log")
    plain_log_labels(ax.yaxis)
    ax.axhline(5.0, color="k", ls=":", lw=1)
    ax.set_xticks(x, names, rotation=90, fontsize=7)
    ax.set_ylabel("first-try RMS error [mm]")
    ax.set_title(f"first try at held-out targets (database of {g.n_database})")
    for panel, (ax, held) in enumerate(zip(axes[1:], g.sets)):
        it = np.arange(1, held.rms["zero"].shape[0] + 1)
        for k in STARTS:
            ax.semilogy(it, 1e3 * held.rms[k].mean(axis=1), "-o", ms=3, color=colors[k], label=labels[k])
        plain_log_labels(ax.yaxis)
        ax.axhline(1.0, color="k", ls=":", lw=1)
        ax.set_xlabel("iteration (1 = first try)")
        ax.set_ylabel("mean RMS error [mm]")
        ax.set_title(f"learning at the '{held.name}' targets")
        if panel == 0:  # one legend for every panel: the bars have the curves' colours
            ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
