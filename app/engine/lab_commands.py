"""What a command does to the lab (the engine decides when: between two executions or two slices).

The engine handles the commands that concern only itself (Start, Pause, Step, the pace) and
what a command does to its own state (a reset or a preset pauses learning), then hands the lab's
part here (:meth:`app.engine.engine.Engine._dispatch`).
"""

from __future__ import annotations

from dataclasses import asdict

from app.engine import commands as c
from app.engine.changes import GainsChange, TPChange
from app.engine.cmp_io import export_cmp
from app.engine.describe import gains_state, tp_state
from app.engine.errors import check_target
from app.engine.generalise import LearnedExport, TargetLearned
from app.engine.lab import Lab

READS = (c.ExportCMP, c.ExportState, c.ExportLearned, c.PrepareWallExperiment)  # commands that only read the lab


def apply(lab: Lab, cmd: c.Command) -> object:
    """Apply ``cmd`` to ``lab`` and return the reply's result; TypeError for another command."""
    s = lab.setup
    match cmd:
        case c.Reset(scope="tp"):
            lab.reset_learning()
        case c.Reset(scope="all"):
            gains, tp = GainsChange.of(asdict(gains_state(s))), TPChange.of(asdict(tp_state(s)))
            lab.load_preset(s.preset)
            if cmd.keep_gains:  # the user's gains and learning rates stay; robot, wall, targets go back
                lab.configure(gains, tp)
        case c.Reset():
            raise ValueError(f"reset scope must be 'tp' or 'all', got {cmd.scope!r}")
        case c.ApplyPreset():
            lab.load_preset(cmd.name)
        case c.RestoreProgress():
            lab.restore_progress(cmd.progress)
        case c.BumpInertia():
            lab.bump_inertia(cmd.factor)
        case c.SetTargets():
            lab.set_targets(cmd.targets, cmd.active_target, cmd.generalise)
        case c.MoveTarget():
            lab.move_target(cmd.index, cmd.position)
        case c.LearnDemonstration():
            return lab.learn_demonstration(cmd.dt, cmd.positions)
        case c.UndoDemonstration():
            return lab.undo_demonstration()
        case c.ExportCMP():
            j = check_target(s.active if cmd.target is None else cmd.target, len(s.cmps))
            return export_cmp(s.cmps[j], j)
        case c.PrepareWallExperiment():
            return lab.wall_setup(cmd.target)
        case c.LoadCMP():
            lab.load_cmp(cmd.target, cmd.loaded)
        case c.ExportLearned():
            return export_learned(lab)
        case c.ExportState():
            return [export_cmp(cm, j) for j, cm in enumerate(s.cmps)], lab.progress()
        case _:
            raise TypeError(f"unknown command {type(cmd).__name__}")
    return None


def export_learned(lab: Lab) -> LearnedExport:
    """Every target's CMP with how it was learned: iterations on its present path, the RMS error of
    its last execution there (from the history's last iteration), its learning gain and lead."""
    s = lab.setup
    last = lab.history.view().last
    out = []
    for j, cm in enumerate(s.cmps):
        n = lab.on_path[j]
        err = last.targets[j].rms_error_m if n and last is not None and j < len(last.targets) else None
        st = cm.learning_state()
        lead = cm.lead if st.lead is None else st.lead
        predicted = lab.generalised[j] is not None and n == 0
        out.append(TargetLearned(j, s.targets[j], export_cmp(cm, j), n, err, st.gain, lead, predicted))
    return LearnedExport(s.task(), lab.iteration, tuple(out))
