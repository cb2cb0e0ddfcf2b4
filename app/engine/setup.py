"""What the user set up in the lab: preset, arm, gains, TP parameters, wall, targets and their CMPs.

:class:`Setup` holds the configuration that learning runs on, and every change to it: a preset,
new or moved targets, partial updates of gains, robot and wall, a taught demonstration, a CMP
loaded from JSON. Each change is validated (by the library's dataclasses and the lab's workspace
checks) before anything changes. It knows nothing of iterations: :class:`app.engine.lab.Lab`
runs them on a Setup and forgets its history when a change returns that learning must restart.
Owned by the engine thread, like the Lab.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from app.engine import presets, robots, serialize
from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange
from app.engine.demonstration import MAX_UNDO, Taught, Undo, demonstration_trajectory
from app.engine.errors import Conflict, check_target
from app.engine.feasibility import Limits, limits_along, reference_motion
from app.engine.generalise import Generalised, Predicted, TaskKey, predicted_cmp
from app.engine.snapshot import RobotState, frozen
from app.engine.wall_experiment import WallSetup
from app.engine.workspace import (
    check_wall_clear_of_base,
    check_wall_stiffness,
    min_target_distance,
    robot_contact_mass,
)
from app.settings import Settings
from cmp.errors import ParameterError
from cmp.generalisation import ModelPrior
from cmp.learning import CMPParams, CompliantMovementPrimitive, LearningState
from cmp.params import bounds_of
from cmp.periodic_dmp import PeriodicDMP
from cmp.robot import Robot
from cmp.robots import RobotParams
from cmp.torque_primitive import TorquePrimitive, TPParams
from cmp.trajectory import Trajectory, reach_and_return

MAX_TARGETS = int(bounds_of(Settings, "n_targets").hi)  # [-], targets of one lab


class Setup:
    """The lab's configuration, loaded from a preset (``n_targets`` overrides its count) on a
    robot (default the paper's planar arm; ParameterError if it cannot be loaded)."""

    def __init__(self, preset: str, n_targets: int | None = None, robot: RobotParams | None = None):
        self.robot = robot or RobotParams()
        sc, self.arm = robots.load(preset, n_targets, self.robot)
        self.preset, self.scenario = preset, sc
        self.gains, self.tp_params = sc.cmp.gains, sc.cmp.tp
        self._q0: dict[tuple, np.ndarray] = {}
        self.wall, self.wall_enabled = presets.default_wall(sc), False
        self.targets: list[tuple[float, ...]] = [tuple(map(float, t)) for t in sc.targets()]
        self.active = 0
        self.cmps = [self._new_cmp(self._reach_dmp(t)) for t in self.targets]
        self.reach = robots.reach_of(self.arm, self.q0(0))  # [m], from the origin
        self.base = tuple(map(float, self.arm.points(self.q0(0))[0]))  # [m], the first joint's origin
        self.demonstration: np.ndarray | None = None  # the active target's taught path, for the viewer
        self.undo: list[Undo] = []  # what each demonstration replaced, the latest last
        self._reference: tuple[float, float, float] | None = None  # see reference_motion
        self._prior_robot: tuple[Robot, Robot] | None = None  # (the arm, its copy for the prior): see task

    # --- building primitives -----------------------------------------------------------------
    def _reach_dmp(self, target) -> PeriodicDMP:
        sc = self.scenario
        demo = reach_and_return(sc.y0, target, sc.period, sc.cmp.sim.dt)
        return PeriodicDMP.fit(demo, sc.dmp)

    def params(self) -> CMPParams:
        return CMPParams(self.gains, self.tp_params, self.scenario.cmp.sim)

    def _samples(self, dmp: PeriodicDMP) -> tuple[int, int]:
        """(K, K_ref): samples per period of this DMP and of the preset's movement."""
        dt = self.scenario.cmp.sim.dt
        return int(round(dmp.period / dt)), int(round(self.scenario.period / dt))

    def tp_params_for(self, dmp: PeriodicDMP, lab: TPParams | None = None) -> TPParams:
        """The lab's TP parameters for a CMP of this DMP's period: the forgetting factor lambda
        becomes lambda^(K_ref / K), so that lambda^K, how much of the last execution the TP's
        regression remembers, is the preset's at every period (departure 3 of
        :mod:`cmp.torque_primitive` states it for K_ref = 200).

        Without it a taught period of 15 s (K = 1500) keeps lambda^K = 3e-7: a kernel's
        covariance grows by 1/lambda at each of the ~1500 samples it is inactive, so the faint
        first samples of its next activation take nearly whole updates, and learning diverged
        within 20 iterations on every taught path of 9 s or longer (benchmarks/taught_paths.py).
        """
        p = lab or self.tp_params
        k, k_ref = self._samples(dmp)
        if k == k_ref:
            return p
        return replace(p, regression=replace(p.regression, lam=p.regression.lam ** (k_ref / k)))

    def _new_cmp(self, dmp: PeriodicDMP, tp: TorquePrimitive | None = None) -> CompliantMovementPrimitive:
        """A CMP of the lab's parameters for dmp's period; with ``tp``, a copy of its weights."""
        p = self.tp_params_for(dmp)
        own = TorquePrimitive(self.arm.n, p)
        if tp is not None:
            own.set_state(tp.w, tp.P)
        return CompliantMovementPrimitive(dmp, self.arm.n, replace(self.params(), tp=p), tp=own)

    def active_wall(self):
        """The wall when it is on, else None (what an execution runs against)."""
        return self.wall if self.wall_enabled else None

    def zero_tps(self) -> None:
        """A fresh TP (zero weights, initial regression state) for every target."""
        for c in self.cmps:
            c.tp = TorquePrimitive(self.arm.n, self.tp_params_for(c.dmp))

    def q0(self, j: int) -> np.ndarray:
        """Initial posture of target j: IK of its DMP's start (y0 unless a demonstration moved it)."""
        key = tuple(self.cmps[j].dmp.y0)
        if key not in self._q0:  # kinematics never change in the lab: cache by start point
            self._q0[key] = self.arm.posture_at(self.cmps[j].dmp.y0, self.scenario.q0_seed)
        return self._q0[key]

    def robot_state(self) -> RobotState:
        """Which robot, its joints and task dimension, and its dynamics conditions, as published."""
        p, a = self.arm.params, self.arm
        return RobotState(
            p.inertia_scale,
            p.mass_scale,
            p.gravity,
            model=self.robot.model,
            ee_frame=a.ee_frame,
            package_dir=self.robot.package_dir,
            payload_kg=p.payload_kg,
            gravity_compensation=p.gravity_compensation,
            joints=a.n,
            task_dim=a.d,
            joint_names=tuple(a.joint_names),
        )

    def task(self) -> TaskKey:
        """The key of the lab's task now: what the CMP database compares (:mod:`app.engine.generalise`),
        with the lab's robot model as the generalisation's prior (its own copy of the arm for the
        thread that fits: the engine's arm is the engine's)."""
        p, tp = self.arm.params, self.tp_params
        if self._prior_robot is None or self._prior_robot[0] is not self.arm:
            self._prior_robot = (self.arm, copy.deepcopy(self.arm))
        robot, q0, params = self._prior_robot[1], self.q0(0).copy(), self.params()
        return TaskKey(
            self.robot.model,
            tuple(map(float, self.scenario.y0)),
            float(self.scenario.period),
            self.gains,
            float(p.inertia_scale),
            float(p.mass_scale),
            float(p.payload_kg),
            bool(p.gravity),
            bool(p.gravity and p.gravity_compensation),
            int(tp.basis.n),
            str(tp.learning_error),
            lambda: ModelPrior(copy.deepcopy(robot), q0, params),
        )

    @property
    def d(self) -> int:
        """The task dimension: 2 (the planar arm) or 3."""
        return self.arm.d

    def _check_path(self, cmp: CompliantMovementPrimitive) -> CompliantMovementPrimitive:
        """cmp, once its joint path is known to stay inside the joint limits (a robot with limits:
        the library's ParameterError names the joint); the path is kept for its executions."""
        if self.arm.has_position_limits:
            cmp.joint_path(self.arm, self.arm.posture_at(cmp.dmp.y0, self.scenario.q0_seed))
        return cmp

    def _retune(self, new_tp) -> None:
        """Give every TP the parameters new_tp (same basis), keeping weights and covariances."""
        self.tp_params = new_tp
        for c in self.cmps:
            own = self.tp_params_for(c.dmp)
            if c.tp.params != own:
                tp = TorquePrimitive(self.arm.n, own)
                tp.set_state(c.tp.w, c.tp.P)
                c.tp = tp

    def _predicted(self, predicted: Predicted) -> tuple[CompliantMovementPrimitive, Generalised]:
        """The CMP of a prediction, with the lab's parameters for its period, checked along its joint path."""
        dmp = predicted.prediction.dmp
        if dmp.y0.shape != (self.d,) or not np.allclose(dmp.y0, self.scenario.y0, atol=1e-6):
            raise ParameterError(f"the predicted CMP starts at {dmp.y0.tolist()}, the lab at {list(self.scenario.y0)}")
        c, info = predicted_cmp(predicted, self.arm.n, replace(self.params(), tp=self.tp_params_for(dmp)))
        return self._check_path(c), info

    def check_target(self, p) -> tuple[float, ...]:
        """p as a target of this lab (in reach, away from the base and the start); ParameterError else."""
        return self._check_target(p)

    def _check_target(self, p) -> tuple[float, ...]:
        p = robots.check_point(p, self.d, "a target", self.robot.model)
        if self.d == 3:
            if np.linalg.norm(p - np.asarray(self.scenario.y0)) < 0.05:
                raise ParameterError("a target must be at least 5 cm from the start y0")
            return tuple(map(float, p))  # its joint path is checked with its CMP (_check_path)
        if np.linalg.norm(p) >= 0.98 * self.arm.params.reach:
            raise ParameterError(f"target {p.round(3).tolist()} is out of the arm's reach ({self.arm.params.reach} m)")
        r_min = min_target_distance(self.arm.params)
        if np.linalg.norm(p) < r_min:
            raise ParameterError(
                f"target {p.round(3).tolist()} is in the singular region near the base: a target must be at least "
                f"{r_min:g} m (half a link) from the base (0, 0), where the folded arm's joints would spin up"
            )
        if np.linalg.norm(p - np.asarray(self.scenario.y0)) < 0.05:
            raise ParameterError("a target must be at least 5 cm from the start y0")
        return float(p[0]), float(p[1])

    def _target_index(self, target: int | None) -> int:
        return check_target(self.active if target is None else target, len(self.targets))

    # --- changes ---------------------------------------------------------------------------------
    def set_targets(
        self, targets, active: int | None, predicted: dict[int, Predicted] | None = None
    ) -> tuple[bool, bool, dict[int, Generalised]]:
        """New targets and/or active target; returns (the number of targets changed, the active one
        changed, the targets given a predicted CMP: index -> what it shows). ``predicted``: the
        predictions of some new targets (by index), whose CMPs they become; all or nothing."""
        recount = False
        shown: dict[int, Generalised] = {}
        if targets is not None:
            checked = [self._check_target(t) for t in targets]
            if not 1 <= len(checked) <= MAX_TARGETS:
                raise ParameterError(f"between 1 and {MAX_TARGETS} targets")
            old = self.cmps
            # Keep the learned TPs of the targets that remain (by index); new ones start from the
            # nearest by index, or from their prediction.
            cmps = []
            for i, t in enumerate(checked):
                if predicted is not None and i in predicted:
                    c, shown[i] = self._predicted(predicted[i])
                else:
                    c = self._check_path(self._new_cmp(self._reach_dmp(t), tp=old[min(i, len(old) - 1)].tp))
                cmps.append(c)
            self.targets, self.cmps = checked, cmps
            recount = len(checked) != len(old)
            self.active = min(self.active, len(checked) - 1)
            self.demonstration = None
            self.undo = []
        moved = False
        if active is not None:
            check_target(active, len(self.targets), "active_target")
            moved = active != self.active
            if moved:
                self.active, self.demonstration = active, None
        return recount, moved, shown

    def move_target(self, index: int, position, predicted: Predicted | None = None) -> Generalised | None:
        """Move target ``index``: its DMP is relearned and its TP kept, or with ``predicted`` its CMP
        is the prediction's (what it shows is returned)."""
        check_target(index, len(self.targets))
        target = self._check_target(position)
        info = None
        if predicted is not None:
            cmp, info = self._predicted(predicted)
        else:
            cmp = self._check_path(self._new_cmp(self._reach_dmp(target), tp=self.cmps[index].tp))
        self.cmps[index] = cmp
        self.targets[index] = target
        self.undo = [u for u in self.undo if u.target != index]
        if index == self.active:
            self.demonstration = None
        return info

    def configure(self, gains: GainsChange, tp: TPChange, robot: RobotChange, wall: WallChange) -> bool:
        """Apply typed partial changes all or nothing; True when the TP basis changed (the TPs are new).

        Every new value is validated by the library's dataclasses before anything changes.
        """
        for what in ("point", "normal"):  # the robot's task dimension, said before the wall's own checks
            if (v := getattr(wall, what)) is not None:
                robots.check_point(v, self.d, f"the wall {what}", self.robot.model)
        new_gains, new_tp, new_arm, new_wall = (
            gains.apply(self.gains),
            tp.apply(self.tp_params),
            robot.apply(self.arm),
            wall.apply(self.wall),
        )
        check_wall_clear_of_base(new_wall, self.base)
        # the planar arm's contact mass in closed form; a 3-D robot's at the active target's start posture
        mass = None if self.d == 2 else robot_contact_mass(new_arm, self.q0(self.active))
        check_wall_stiffness(new_wall.stiffness, new_arm.params, self.scenario.cmp.sim, mass)
        # --- commit
        self.gains, self.arm, self.wall = new_gains, new_arm, new_wall
        if wall.enabled is not None:
            self.wall_enabled = wall.enabled
        rebased = new_tp.basis != self.tp_params.basis
        new_error = new_tp.learning_error != self.tp_params.learning_error
        restart = new_error or new_tp.initial_gain != self.tp_params.initial_gain
        if rebased:
            self.tp_params = new_tp
            self.cmps = [self._new_cmp(c.dmp) for c in self.cmps]
        elif new_tp != self.tp_params:
            self._retune(new_tp)
        for c in self.cmps:
            c.params = replace(self.params(), tp=c.tp.params)
            if restart and not rebased:  # the user's learning gain (or error) from now on; it adapts from there
                lead = None if new_error else c.lead  # another error starts from its own lead
                c.restore_learning_state(LearningState(new_tp.initial_gain, None, lead))
        return rebased

    def bump_inertia(self, factor: float) -> None:
        scale = self.arm.params.inertia_scale * factor
        try:
            self.arm = self.arm.with_params(inertia_scale=scale)
        except ParameterError as exc:
            raise Conflict(
                f"bumping the inertia x{factor:g} would make it x{scale:g} of the arm's own: {exc}"
            ) from None

    def limits_along(self, traj: Trajectory) -> Limits | None:
        """What the arm, as it is now, tracks under the current gains along traj (None: Kp = 0)."""
        if self._reference is None:
            self._reference = reference_motion(self.scenario)
        return limits_along(self.scenario, self.arm, self.gains, self._reference, traj)

    def learn_demonstration(self, dt: float, positions) -> Taught:
        """The active target's DMP from a demonstration made feasible (:mod:`app.engine.feasibility`);
        its TP weights are kept. What it replaced is kept for :meth:`undo_demonstration`."""
        sc = self.scenario
        bases, bandwidth = (sc.dmp.basis, self.tp_params.basis), self.tp_params.learning_bandwidth
        demo, report = demonstration_trajectory(
            dt, positions, sc.cmp.sim.dt, self.reach, bases, bandwidth, self.limits_along, self.d
        )
        # The global least-squares fit of Eq. (4)'s targets: the paper's recursive fit (locally
        # weighted) misses a many-stroke path by 2-9 cm with 50 kernels, this one by < 1 mm.
        dmp = PeriodicDMP.fit(demo, replace(sc.dmp, method="least_squares"))
        self.arm.inverse_kinematics(dmp.y0, sc.q0_seed)  # raises if the start is unreachable
        j = self.active
        new = self._check_path(self._new_cmp(dmp, tp=self.cmps[j].tp))  # a joint beyond its limit: refused
        self.undo.append(Undo(j, self.cmps[j].dmp, self.targets[j], self.demonstration))
        del self.undo[:-MAX_UNDO]
        self.cmps[j] = new
        far = demo.y[np.argmax(np.linalg.norm(demo.y - demo.y[0], axis=1))]
        self.targets[j] = tuple(map(float, far))
        self.demonstration = frozen(demo.y)
        return Taught(j, dmp.fit_error(demo), report)

    def undo_demonstration(self) -> int:
        """Put back the DMP (and target) that the last demonstration replaced; returns its target.

        The TP weights are kept, as a demonstration keeps them. ParameterError if there is none.
        """
        if not self.undo:
            raise Conflict("there is no demonstration to undo")
        u = self.undo.pop()
        if u.target >= len(self.cmps):
            raise ParameterError(f"target {u.target} of the last demonstration no longer exists")
        self.cmps[u.target] = self._new_cmp(u.dmp, tp=self.cmps[u.target].tp)
        self.targets[u.target] = u.position
        self.active, self.demonstration = u.target, u.demonstration
        return u.target

    def load_cmp(self, target: int | None, loaded) -> None:
        """Install a CMP loaded from JSON in one target; the TP basis must match the lab's."""
        j = self._target_index(target)
        if loaded.dmp.g.shape != (self.d,):
            axes = ", ".join(robots.AXES[: self.d])
            raise ParameterError(
                f"the DMP must have {self.d} DOFs ({axes}) on {self.robot.model}, got {loaded.dmp.g.shape[0]}"
            )
        lb, mb = loaded.tp_params.basis, self.tp_params.basis
        if (lb.n, lb.width) != (mb.n, mb.width):
            raise ParameterError(
                f"the TP has {loaded.tp_params.basis.n} kernels, the lab {self.tp_params.basis.n}; "
                "PATCH /api/config gains.n_kernels first"
            )
        tp = TorquePrimitive(self.arm.n, loaded.tp_params)
        tp.set_state(loaded.tp_w, loaded.tp_P)
        self.arm.inverse_kinematics(loaded.dmp.y0, self.scenario.q0_seed)
        self._check_path(self._new_cmp(loaded.dmp))  # a joint beyond its limit: refused before any change
        # a CMP of another period carries lambda^(K_ref / K) (tp_params_for): the lab's is lambda
        k, k_ref = self._samples(loaded.dmp)
        lp = loaded.tp_params
        lab_tp = replace(lp, regression=replace(lp.regression, lam=lp.regression.lam ** (k / k_ref)))
        self.gains = loaded.gains
        self._retune(lab_tp)
        self.undo = [u for u in self.undo if u.target != j]
        self.cmps[j] = self._new_cmp(loaded.dmp, tp=tp)
        for c in self.cmps:
            c.params = replace(self.params(), tp=c.tp.params)
        y = self.cmps[j].reference.y
        far = y[np.argmax(np.linalg.norm(y - y[0], axis=1))]
        self.targets[j] = tuple(map(float, far))
        self.demonstration = None

    def wall_setup(self, target: int | None) -> WallSetup:
        """Copies of one target's CMP and arm for a collision test in another thread."""
        j = self._target_index(target)
        c = self.cmps[j]
        d = c.dmp
        dmp = PeriodicDMP(d.omega, d.g, d.w, d.y0, d.z0, d.params)  # copies its arrays
        return WallSetup(
            j,
            self.targets[j],
            self.arm.params,
            dmp,
            c.tp.params,
            c.tp.w.copy(),
            c.tp.P.copy(),
            self.gains,
            self.scenario.cmp.sim,
            self.q0(j).copy(),
            robot=self.robot,
            robot_state=serialize.robot(self.robot_state()),
        )
