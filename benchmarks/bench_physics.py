"""Amortised cost of one physics step of the arm, against Pinocchio's own floor and the naive loop.

"Per physics step" is the whole simulation's time (kinematics, Eq. 8, Eq. 10, recording and
the 1 ms ABA substeps) divided by the number of 1 ms physics steps simulated: one learning
iteration of the paper's 8 targets is 8 x 200 control steps x 10 substeps = 16,000 of them.
For each 3-D robot (when example-robot-data is installed) the same figure, with its gravity
compensation, against the floor of ``pinocchio.abaInParallel`` on that robot's model; the goal
is at most 3x that floor.

    python benchmarks/bench_physics.py
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from benchmarks.common import machine, median_time, table, us
from benchmarks.naive import naive_execution
from cmp.arm import PlanarArm
from cmp.experiments import ReachingScenario
from cmp.robots import ROBOTS, available
from cmp.simulation import execute_batch


def _floor(arm, q0: np.ndarray, B: int) -> float:
    """pinocchio.abaInParallel per configuration on this model, batch B [s]."""
    q, v, tau = np.tile(q0[:, None], (1, B)), np.zeros((arm.n, B)), np.ones((arm.n, B))
    q, v, tau, a = (np.asfortranarray(x) for x in (q, v, tau, np.zeros((arm.n, B))))
    pool = arm.model_pool(B)
    return median_time(lambda: [pin.abaInParallel(1, pool, q, v, tau, a) for _ in range(1000)], repeats=7) / 1000 / B


def robot_rows(name: str) -> list[tuple[str, str, str, str]]:
    """The simulation's amortised physics step on a 3-D robot against its abaInParallel floor."""
    sc = ReachingScenario.on(name)
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    prims = [sc.primitive(t, arm.n) for t in sc.targets()]
    B, K, S = len(prims), prims[0].reference.n_samples, sc.cmp.sim.substeps
    refs, tau_f = [p.reference for p in prims], np.zeros((B, K, arm.n))
    t_batch = median_time(lambda: execute_batch(arm, q0, refs, tau_f, [sc.cmp.gains] * B, sc.cmp.sim), repeats=5)
    per_batch, floor = t_batch / (B * K * S), _floor(arm, q0, B)
    return [
        (
            f"{name} ({arm.n} joints, gravity compensated): per physics step (goal <= 3x floor)",
            us(per_batch),
            us(floor) + " (abaInParallel floor)",
            f"{per_batch / floor:.1f}x the floor",
        )
    ]


def wall_row() -> tuple[str, str, str, str]:
    """The paper's 8 reaches against the wall across target 1's, every arm facing it: a control
    step with the conservative advancement against the same batch checked at every physics step
    (a planar arm without the reach bound), in one run; the numbers are the same bit for bit."""
    from cmp.learning import batch_steps, drain
    from cmp.wall_test import wall_across_path

    sc = ReachingScenario()
    bounded, every_step = PlanarArm(sc.arm), PlanarArm(sc.arm)
    every_step._reach = np.full(every_step.n, np.inf)  # no bound: every contact point, every step
    q0 = sc.initial_configuration(bounded)
    prims = [sc.primitive(t, bounded.n) for t in sc.targets()]
    walls = [wall_across_path(prims[0].dmp.y0, sc.targets()[0])] * len(prims)
    K = prims[0].reference.n_samples
    t = {
        name: median_time(lambda arm=arm: drain(batch_steps(prims, arm, q0, walls)), repeats=7) / K
        for name, arm in (("bounded", bounded), ("every", every_step))
    }
    return (
        "8 walled arms, per control step (conservative advancement / checked every physics step)",
        us(t["bounded"]),
        us(t["every"]) + " (every step)",
        f"{t['every'] / t['bounded']:.2f}x",
    )


def run() -> list[tuple[str, str, str, str]]:
    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    prims = [sc.primitive(t, arm.n) for t in sc.targets()]
    B, K, S = len(prims), prims[0].reference.n_samples, sc.cmp.sim.substeps
    refs, tau_f = [p.reference for p in prims], np.zeros((B, K, arm.n))
    gains = [sc.cmp.gains] * B

    t_batch = median_time(lambda: execute_batch(arm, q0, refs, tau_f, gains, sc.cmp.sim), repeats=7)
    p0 = prims[0]
    tp = sc.cmp.tp
    w0 = np.zeros((tp.basis.n, arm.n))
    g = sc.cmp.gains
    t_naive = median_time(
        lambda: naive_execution(arm, q0, p0.reference, p0.phi, w0, g.kp, g.kd, g.kn, tp.alpha_t, tp.beta_t, tp.basis),
        repeats=3,
        warmup=1,
    )
    q, v, tau = np.tile(q0[:, None], (1, B)), np.zeros((arm.n, B)), np.ones((arm.n, B))
    q, v, tau, a = (np.asfortranarray(x) for x in (q, v, tau, np.zeros((arm.n, B))))
    pool = arm.model_pool(B)
    t_par = median_time(lambda: [pin.abaInParallel(1, pool, q, v, tau, a) for _ in range(1000)], repeats=7) / 1000
    t_one = (
        median_time(lambda: [pin.aba(arm.model, arm.data, q0, v[:, 0], tau[:, 0]) for _ in range(1000)], repeats=7)
        / 1000
    )
    per_batch = t_batch / (B * K * S)
    per_naive = t_naive / (K * S)
    return [
        (
            "simulation, amortised per physics step, batch of 8 (goal <= 3 µs)",
            us(per_batch),
            us(per_naive) + " (naive)",
            f"{per_naive / per_batch:.1f}x",
        ),
        (
            "Pinocchio abaInParallel, per configuration (floor)",
            us(t_par / B),
            us(t_one) + " (one pinocchio.aba)",
            f"{t_one / (t_par / B):.1f}x",
        ),
        (
            "one execution of 8 targets (1 iteration, 2 s each)",
            f"{t_batch * 1e3:.1f} ms",
            f"{t_naive * B * 1e3:.0f} ms (naive x 8)",
            f"{t_naive * B / t_batch:.1f}x",
        ),
        (
            "planar3: per physics step / abaInParallel floor",
            us(per_batch),
            us(t_par / B),
            f"{per_batch / (t_par / B):.1f}x the floor",
        ),
        wall_row(),
    ] + [row for name in ROBOTS if name != "planar3" and available(name) for row in robot_rows(name)]


if __name__ == "__main__":
    print(table(run(), f"Physics step cost on {machine()}"))
