"""Generalisation when the robot's model is wrong: the arm differs from the model the learner and
the prior have (heavier, lighter, a changed inertia, a payload).

The 8 paper targets are learned for 25 iterations from zero TPs on the changed arm by the usual
learner, whose model (M(q_d) of the learning error) is the nominal arm's; they are the database.
Then the held-out targets of ``cmp-lab reproduce --generalisation`` (turned by half the spacing, and
on 0.7 x the circle) are executed once on the changed arm from: the GP about the nominal model
with its inertial parameters identified from the database's TPs (:class:`cmp.generalisation.ModelPrior`,
the default), the GP about the nominal model as it is, the GP of the TPs alone, the identified
model's TP alone, and zero TPs. Prints the mean first-try RMS error of each set [mm]. Deterministic.

    python -m benchmarks.generalise_wrong_model [--robots planar3,panda,ur5]
"""

from __future__ import annotations

import argparse

import numpy as np

from cmp.generalisation import Generaliser, ModelPrior, StoredCMP, query_of
from cmp.generalisation_experiment import held_out
from cmp.learning import CompliantMovementPrimitive, iterate_batch
from cmp.robots import example_robot_data
from cmp.scenario import ReachingScenario
from cmp.task_regression import RegressorParams

CHANGES = {  # the arm against its model
    "planar3": {
        "links x2": {"mass_scale": 2.0},
        "links x0.5": {"mass_scale": 0.5},
        "inertia x5": {"inertia_scale": 5.0},
    },
    "panda": {"payload 2 kg": {"payload_kg": 2.0}, "inertia x5": {"inertia_scale": 5.0}},
    "ur5": {"payload 2 kg": {"payload_kg": 2.0}, "inertia x5": {"inertia_scale": 5.0}},
}


def first_try(cmps: list[CompliantMovementPrimitive], nominal, plant, q0) -> float:
    for c in cmps:
        c.joint_path(nominal, q0)  # the learner's model is the nominal arm (the path carries its M)
    return float(np.mean([ex.rms_error for ex in iterate_batch(cmps, plant, q0)]))


def predicted_first_try(g: Generaliser, targets, held, nominal, plant, q0) -> float:
    return first_try([g.predict(query_of(t)).primitive(nominal.n, held.cmp) for t in targets], nominal, plant, q0)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--robots", default="planar3,panda,ur5")
    args = p.parse_args()
    robots = [r for r in args.robots.split(",") if r == "planar3" or example_robot_data() is not None]
    head = ("robot, arm vs model", "set", "GP+ident.", "GP+nominal", "GP alone", "ident.", "zero")
    print("{:28} {:7} {:>9} {:>10} {:>9} {:>8} {:>8}".format(*head))
    for robot in robots:
        sc = ReachingScenario.on(robot)
        nominal = sc.make_robot()
        q0 = sc.initial_configuration(nominal)
        prior = ModelPrior(nominal, q0, sc.cmp)
        for name, change in CHANGES[robot].items():
            plant = nominal.with_params(**change)
            stored = [sc.primitive(t, nominal.n) for t in sc.targets()]
            for c in stored:
                c.joint_path(nominal, q0)
            for _ in range(25):
                iterate_batch(stored, plant, q0)
            samples = [
                StoredCMP(query_of(t), c.dmp, c.tp.w.copy(), c.tp.P.copy()) for t, c in zip(sc.targets(), stored)
            ]
            gp = RegressorParams(method="gp")
            identified = Generaliser(samples, gp, prior)  # a ModelPrior: identified from the samples
            as_is = Generaliser(samples, gp, prior.__call__)  # any other callable is used as it is
            alone = Generaliser(samples, gp)
            assert identified.prior is not None
            for set_name, held in held_out(sc).items():
                targets = held.targets()
                row = [predicted_first_try(g, targets, held, nominal, plant, q0) for g in (identified, as_is, alone)]
                model_only = [held.primitive(t, nominal.n) for t in targets]
                for c in model_only:
                    c.tp.set_state(identified.prior(c.dmp), c.tp.P)
                row.append(first_try(model_only, nominal, plant, q0))
                row.append(first_try([held.primitive(t, nominal.n) for t in targets], nominal, plant, q0))
                print(f"{robot + ', ' + name:28} {set_name:7} " + " ".join(f"{x * 1e3:9.2f}" for x in row))
    print("mean first-try RMS error over each set's 8 targets [mm], executed on the changed arm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
