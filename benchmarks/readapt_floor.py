"""How far re-adaptation can get: the changed arm's own level against the level before the change.

``cmp-lab reproduce`` counts the iterations after a change of the dynamics until the mean RMS error
is back at the level of the iteration before it (``readapt_iterations``). That level is the
*unchanged* arm's. The changed arm has its own: the mean RMS error after 25 iterations learned from
zero TP on the changed arm, by the same learner (its model of the arm M(q_d) then is the changed
arm's, so it is the best any re-adaptation of this learner can expect). When that level is above the
one before the change, no number of iterations brings the re-adapting arm back "to the pre-change
level"; the fair question is how soon it reaches its own level.

For each robot and change this prints: the level before the change (iteration 25), the changed arm's
own level (25 iterations from zero TP, and the best of 40), their ratio, and the iterations after
the change until the re-adapting arm is at or below each (1 = the change's own iteration; "-" =
not within 15). ``python -m benchmarks.readapt_floor [--robots planar3,panda,ur5]``. Deterministic.

``--model-scales 0.25,0.5,1,2`` prints instead what the learner's model does to the level it
settles at: the unchanged planar arm learns from zero TPs with its learning error's model M(q_d)
scaled by s (the model is the arm with every mass times s, which scales the planar arm's M by s
exactly), and the table gives the mean RMS error at iterations 5, 25 and 40.
"""

from __future__ import annotations

import argparse

import numpy as np

from cmp.experiments import run_reaching
from cmp.learning import iterate_batch
from cmp.robots import example_robot_data
from cmp.scenario import ReachingScenario

CHANGES = {  # name: (inertia factor, mass factor, payload [kg]), as run_reaching applies them
    "inertia x5": (5.0, 1.0, 0.0),
    "mass x5": (1.0, 5.0, 0.0),
    "payload 2 kg": (1.0, 1.0, 2.0),
}
ITERATIONS, BUMP_AT = 40, 26


def own_level(sc: ReachingScenario, inertia: float, mass: float, payload: float) -> np.ndarray:
    """Mean RMS error [m] per iteration of the changed arm learning from zero TP (ITERATIONS)."""
    arm = sc.make_robot()
    changed = arm.with_params(
        inertia_scale=sc.arm.inertia_scale * inertia,
        mass_scale=sc.arm.mass_scale * mass,
        payload_kg=sc.arm.payload_kg + payload,
    )
    q0 = sc.initial_configuration(arm)
    primitives = [sc.primitive(t, arm.n) for t in sc.targets()]
    return np.array(
        [np.mean([ex.rms_error for ex in iterate_batch(primitives, changed, q0)]) for _ in range(ITERATIONS)]
    )


def model_scale_curve(s: float) -> np.ndarray:
    """Mean RMS error [m] per iteration of the planar arm learning with its model's M(q_d) times s."""
    sc = ReachingScenario.on("planar3")
    arm = sc.make_robot()
    model = arm.with_params(mass_scale=sc.arm.mass_scale * s)
    q0 = sc.initial_configuration(arm)
    primitives = [sc.primitive(t, arm.n) for t in sc.targets()]
    for c in primitives:
        c.joint_path(model, q0)  # the path (and the model inertia it carries) is the model's
    return np.array([np.mean([ex.rms_error for ex in iterate_batch(primitives, arm, q0)]) for _ in range(ITERATIONS)])


def first_at_or_below(curve: np.ndarray, level: float) -> str:
    hit = np.flatnonzero(curve <= level * (1 + 1e-9))
    return str(int(hit[0]) + 1) if hit.size else "-"


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--robots", default="planar3,panda,ur5")
    p.add_argument("--model-scales", default=None, help="e.g. 0.25,0.5,1,2: the model-scale table instead")
    args = p.parse_args()
    if args.model_scales:
        print(f"{'model scale':>11} {'at 5':>8} {'at 25':>8} {'at 40':>8}")
        for scale in (float(x) for x in args.model_scales.split(",")):
            c = model_scale_curve(scale) * 1e3
            print(f"{scale:11.2f} {c[4]:8.3f} {c[24]:8.4f} {c[39]:8.4f}")
        print("mean RMS error in mm, planar arm, learning from zero TPs")
        return 0
    robots = [r for r in args.robots.split(",") if r == "planar3" or example_robot_data() is not None]
    head = ("robot", "change", "before", "own@25", "own best", "ratio", "to before", "to own")
    print("{:8} {:13} {:>8} {:>8} {:>8} {:>6} {:>9} {:>6}".format(*head))
    for robot in robots:
        sc = ReachingScenario.on(robot)
        for name, (inertia, mass, payload) in CHANGES.items():
            if robot != "planar3" and name == "mass x5":
                continue  # the 3-D presets' changes are the issue's two
            if robot == "planar3" and name == "payload 2 kg":
                continue  # no payload on the paper's arm
            r = run_reaching(sc, ITERATIONS, BUMP_AT, inertia, mass, payload)
            before = r.mean_rms[BUMP_AT - 2]
            after = r.mean_rms[BUMP_AT - 1 :]
            own = own_level(sc, inertia, mass, payload)
            print(
                f"{robot:8} {name:13} {before * 1e3:8.4f} {own[24] * 1e3:8.4f} {own.min() * 1e3:8.4f} "
                f"{own[24] / before:6.2f} {first_at_or_below(after, before):>9} {first_at_or_below(after, own[24]):>6}"
            )
    print("levels in mm (mean RMS over the targets); 'to ...': iterations after the change, 1 = the change's own")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
