"""The numbers of ``metrics.json``, SI units (each defined in the README, *What the numbers mean*)."""

from __future__ import annotations

import numpy as np

from cmp.experiments import ReachingResult, ReachingScenario
from cmp.wall_test import HIGH_GAIN_1KHZ, WallResult


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _std(rms: np.ndarray) -> np.ndarray:
    """The spread over targets of each iteration, NaN where a target diverged (its error is inf)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.all(np.isfinite(rms), axis=1), np.nan_to_num(rms, posinf=0.0).std(axis=1), np.nan)


def _median(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.nanmedian(x)) if np.any(np.isfinite(x)) else None


def _no_wall(error: str, control_period: float) -> dict:
    """A collision test that was not run, and why (a wall through the arm at its start)."""
    return {"control_period_s": control_period, "error": error}


def _wall_metrics(wall: WallResult) -> dict:
    g = wall.high_gain_gains
    return {
        "control_period_s": wall.control_period,
        "cmp_impulse_Ns": wall.cmp.impulse,
        "high_gain_impulse_Ns": wall.high_gain.impulse,
        "ratio": wall.ratio,
        "cmp_free_rms_error_m": wall.cmp_free.rms_error,
        "high_gain_free_rms_error_m": wall.high_gain_free.rms_error,
        "accuracy_matched": wall.accuracy_matched,
        "gain_margin": wall.gain_margin,
        "cmp_peak_force_N": float(np.linalg.norm(wall.cmp.force, axis=1).max()),
        "high_gain_peak_force_N": float(np.linalg.norm(wall.high_gain.force, axis=1).max()),
        "high_gain_kp": g.kp,
        "high_gain_kd": g.kd,
        "high_gain_kn": g.kn,
        "high_gain_kq": g.kq,
        "wall_point_m": list(wall.wall.point),
        "wall_normal": list(wall.wall.normal),
    }


def _robot(scenario: ReachingScenario) -> dict:
    """Which robot the run was on: name, joints, task dimension, end effector."""
    robot = scenario.make_robot()
    return {
        "name": scenario.robot.model,
        "joints": robot.n,
        "joint_names": list(robot.joint_names),
        "task_dim": robot.d,
        "ee_frame": robot.ee_frame,
        "armature_kg_m2": float(robot.model.armature[0]) if robot.n else 0.0,
    }


def metrics(
    reaching: ReachingResult,
    wall: WallResult | str,
    scenario: ReachingScenario,
    seconds: float,
    law: str = "cmp-lab",
    wall_1khz: WallResult | None = None,
) -> dict:
    """The numbers of metrics.json, SI units (each defined in the README, *What the numbers mean*).
    ``wall``: the collision test, or why there is none (then ``wall`` and ``wall_1khz`` hold only
    ``error`` and the control period)."""
    b = reaching.bump_at
    pre = (b - 1) if b else len(reaching.mean_rms)
    rows = [
        {
            "iteration": i + 1,
            "mean_rms_error_m": _finite(m),  # None (null) where a target diverged: see "diverged"
            "std_rms_error_m": _finite(s),
            "worst_rms_error_m": _finite(w),
            "max_error_m": _finite(x),
            "diverged": [d for d in reaching.diverged[i] if d],
        }
        for i, (m, s, w, x) in enumerate(
            zip(
                reaching.mean_rms,
                _std(reaching.rms_error),
                reaching.worst_rms,
                reaching.max_error.max(axis=1),
            )
        )
    ]
    out = {
        "law": law,
        "iterations": rows,
        "inertia_bump_iteration": b,
        "converged_mean_rms_error_m": _finite(reaching.mean_rms[pre - 1]),
        "converged_worst_rms_error_m": _finite(reaching.rms_error[pre - 1].max()),
        "iterations_to_1cm": reaching.iterations_to(0.01),
        "readapt_iterations": reaching.readapt_iterations(),
        "readapt_iterations_to_2x_pre_bump": reaching.readapt_iterations(2.0),
        "tp_vs_id_relative_rms": _median(reaching.tp_vs_id),
        "tp_vs_id_relative_rms_per_target": [_finite(x) for x in reaching.tp_vs_id],
        "feedback_share": _median(reaching.feedback),
        "feedback_share_per_target": [_finite(x) for x in reaching.feedback],
        "posture_return_rad": _finite(float(np.nanmax(reaching.posture)))
        if np.any(np.isfinite(reaching.posture))
        else None,
        "posture_return_rad_per_target": [_finite(x) for x in reaching.posture],
        "tp_vs_rnea_relative_rms": _median(reaching.tp_vs_rnea),
        "tp_vs_rnea_relative_rms_per_target": [_finite(x) for x in reaching.tp_vs_rnea],
        "wall": _wall_metrics(wall) if isinstance(wall, WallResult) else _no_wall(wall, scenario.cmp.sim.dt),
        "torque_clipped_steps": int(reaching.clipped.sum()) if reaching.clipped is not None else 0,
        "joint_limit_margin_rad": _finite(reaching.limit_margin),
        "robot": _robot(scenario),
        "scenario": {
            "y0_m": list(scenario.y0),
            "radius_m": scenario.radius,
            "plane": [list(map(float, a)) for a in scenario.axes],
            "n_targets": scenario.n_targets,
            "angle_offset_deg": scenario.angle_offset_deg,
            "period_s": scenario.period,
            "link_mass_kg": scenario.arm.link_mass,
            "gravity": scenario.arm.gravity,
            "gravity_compensation": scenario.arm.gravity_compensation,
            "gains": vars(scenario.cmp.gains)
            | {
                "alpha_t": scenario.cmp.tp.alpha_t,
                "beta_t": scenario.cmp.tp.beta_t,
                "lead_s": scenario.cmp.tp.lead,
                "lambda": scenario.cmp.tp.regression.lam,
                "n_kernels": scenario.cmp.tp.basis.n,
                "learning_bandwidth_hz": scenario.cmp.tp.learning_bandwidth,
                "adaptive_gain": scenario.cmp.tp.adaptive_gain,
                "learn_null_space": scenario.cmp.tp.learn_null_space,
                "posture_rate": None if scenario.cmp.posture is None else scenario.cmp.posture.rate,
            },
        },
        "seconds": seconds,
    }
    if wall_1khz is not None:
        out["wall_1khz"] = _wall_metrics(wall_1khz)
    elif isinstance(wall, str):
        out["wall_1khz"] = _no_wall(wall, HIGH_GAIN_1KHZ.dt)
    if b is None and len(reaching.mean_rms) > 25:
        after = reaching.mean_rms[25:]
        out["long_run"] = {
            "mean_at_25_m": float(reaching.mean_rms[24]),
            "max_mean_after_25_m": float(after.max()),
            "iteration_of_max": int(np.argmax(after)) + 26,
            "ratio_to_iteration_25": float(after.max() / reaching.mean_rms[24]),
        }
    return out
