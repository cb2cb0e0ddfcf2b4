"""The naive baseline: the paper's learning loop written straightforwardly, one step at a time.

The same mathematics as the library (Eq. 8 controller, 1 ms Pinocchio ABA substeps under a
0.01 s control step, Eq. 10 error, phase-led Eqs. 5-6 update, fixed learning gain, no Q-filter) but the
way one first writes it: ``np.linalg.pinv`` and kernel activations at every step,
``pinocchio.aba`` one configuration at a time, the recursive regression sample by sample.
Kept only as the speed baseline of the benchmarks; the library never imports it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cmp.arm import PlanarArm
from cmp.experiments import ReachingScenario
from cmp.periodic_dmp import PeriodicDMP
from cmp.torque_primitive import TPParams
from cmp.trajectory import reach_and_return

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def naive_execution(arm, q0, ref, phi, w, kp, kd, kn, alpha_t, beta_t, basis, dt=0.01, substeps=10):
    """One execution; returns the RMS tracking error and the Eq. (10) errors per step."""
    model, data = arm.model, arm.data
    q, v = q0.copy(), np.zeros(arm.n)
    errors, e_learn = [], []
    for k in range(ref.n_samples):
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        y = data.oMf[arm.ee].translation[:2]
        J = pin.computeFrameJacobian(model, data, q, arm.ee, LWA)[:2]
        yd = J @ v
        Jp = np.linalg.pinv(J)
        N = np.eye(arm.n) - Jp @ J
        psi = basis.activations(phi[k])
        tau_f = psi @ w / psi.sum()
        e, ed = ref.y[k] - y, ref.yd[k] - yd
        tau = Jp @ (kp * e + kd * ed) - N @ (kn * v) + tau_f
        errors.append(np.linalg.norm(e))
        e_learn.append(Jp @ (alpha_t * e + beta_t * ed))
        for _ in range(substeps):
            a = pin.aba(model, data, q, v, tau)
            v = v + a * dt / substeps
            q = q + v * dt / substeps
    return float(np.sqrt(np.mean(np.square(errors)))), np.array(e_learn)


def naive_learn(w, P, phi, e_learn, basis, lam, lead_phase):
    """Eqs. (5)-(6), sample by sample."""
    for k in range(len(phi)):
        psi = basis.activations(phi[k] - lead_phase)
        P = (P - P**2 / (lam / psi + P)) / lam
        w = w + (psi * P)[:, None] * e_learn[k]
    return w, P


def naive_reaching(
    iterations: int = 40, bump_at: int = 26, n_targets: int = 8, tp: TPParams | None = None
) -> np.ndarray:
    """The paper's reaching experiment, naively; returns the RMS errors (iterations, targets).
    ``tp``: its kernels, Eq. (10)'s gains, forgetting factor and lead (learning gain 1 always)."""
    sc = ReachingScenario(n_targets=n_targets)
    tp, g = tp or sc.cmp.tp, sc.cmp.gains
    arm = PlanarArm(sc.arm)
    bumped = arm.with_params(inertia_scale=5.0)
    q0 = sc.initial_configuration(arm)
    out = np.zeros((iterations, n_targets))
    for j, target in enumerate(sc.targets()):
        dmp = PeriodicDMP.fit(reach_and_return(sc.y0, target, sc.period, 0.01), sc.dmp)
        ref = dmp.rollout(0.01, int(round(dmp.period / 0.01)))
        phi = dmp.omega * ref.t
        w, P = np.zeros((tp.basis.n, arm.n)), np.ones(tp.basis.n)
        for i in range(iterations):
            robot = bumped if i + 1 >= bump_at else arm
            out[i, j], e_learn = naive_execution(
                robot, q0, ref, phi, w, g.kp, g.kd, g.kn, tp.alpha_t, tp.beta_t, tp.basis
            )
            w, P = naive_learn(w, P, phi, e_learn, tp.basis, tp.regression.lam, dmp.omega * tp.lead)
    return out
