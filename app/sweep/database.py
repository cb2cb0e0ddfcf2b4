"""``cmp-lab sweep --database FILE``: each run's learned CMPs into the lab's CMP database
(:class:`app.store.cmp_database.CMPDatabase`), one transaction per run (its targets all or none).

Each target's row: its task (robot, target, start, period, the arm's dynamics conditions before
the change, the gains of Eq. 8), how it was learned (iterations, final RMS error, learning gain
and lead) and the CMP (:func:`app.engine.cmp_io.export_cmp`). The planar arm's link mass is stored
as its ``mass_scale`` (x link_mass / 1 kg: the same body, the paper's links scaled), since a task
has no link mass of its own; the other learning parameters (alpha_t, lambda, kernels, ...) travel
in the CMP's JSON. A diverged target (infinite error) is not stored.
"""

from __future__ import annotations

import math
from pathlib import Path

from app.engine.cmp_io import export_cmp
from app.store.cmp_database import CMPDatabase, Learned, Task
from app.sweep.hook import LearnedCMPs
from cmp.arm import ArmParams
from cmp.params import default_of


class DatabaseSink:
    """A :class:`app.sweep.hook.CMPSink` over one CMP database file."""

    def __init__(self, path: Path):
        self.db = CMPDatabase(path)  # not SQLite, or a newer schema: DatabaseError, before any run

    def add(self, learned: LearnedCMPs) -> None:
        sc = learned.scenario
        arm = sc.arm
        mass_scale = arm.mass_scale * (arm.link_mass / default_of(ArmParams, "link_mass") if sc.robot.is_planar else 1)
        rows = []
        for j, target in enumerate(learned.targets):
            error = float(learned.rms_error[j])
            if not math.isfinite(error):
                continue
            c = learned.primitive(j)
            task = Task(
                sc.robot.model,
                tuple(map(float, target)),
                tuple(map(float, sc.y0)),
                sc.period,
                payload_kg=arm.payload_kg,
                inertia_scale=arm.inertia_scale,
                mass_scale=mass_scale,
                gains=sc.cmp.gains,
            )
            state = c.learning_state()
            rows.append(Learned(task, export_cmp(c, j), learned.iterations, error, state.gain, state.lead))
        if rows:
            self.db.add_many(rows)

    def close(self) -> None:
        self.db.close()
