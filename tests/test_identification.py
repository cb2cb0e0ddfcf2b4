"""Inertial parameters identified from torques along motions (cmp.identification): the model's own
reproduce RNEA, torques of a changed arm are learned back, silent data leave the model alone."""

from __future__ import annotations

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.identification import identify, inertial_parameters, torques
from cmp.robots import available
from cmp.scenario import ReachingScenario

ROBOTS = ["planar3", pytest.param("panda", marks=pytest.mark.skipif(not available("panda"), reason="no robots"))]


def motions(robot: str, n: int):
    """Joint motions of the scenario's reaches (its CMPs' joint paths), (q, v, a) each (K, n)."""
    sc = ReachingScenario.on(robot)
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    paths = [sc.primitive(t, arm.n).joint_path(arm, q0) for t in sc.targets()[:n]]
    return arm, [(p.q, p.v, p.a) for p in paths]


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_model_s_own_parameters_give_its_inverse_dynamics(robot):
    arm, (motion, *_) = motions(robot, 1)
    q, v, a = motion
    expected = np.array([arm.inverse_dynamics(*x) for x in zip(q, v, a)])
    np.testing.assert_allclose(torques(arm, inertial_parameters(arm), q, v, a), expected, atol=1e-9)


@pytest.mark.parametrize("robot, change", [("planar3", {"mass_scale": 2.0}), ("planar3", {"inertia_scale": 5.0})])
def test_torques_of_a_changed_arm_are_learned_back_and_predict_a_motion_not_seen(robot, change):
    """Noise-free torques of an arm unlike the model along 6 reaches: the identified parameters give
    the changed arm's torques along a 7th reach, where the model's own are far off."""
    arm, paths = motions(robot, 7)
    changed = arm.with_params(**change)
    measured = [np.array([changed.inverse_dynamics(*x) for x in zip(*m)]) for m in paths[:6]]
    pi = identify(arm, paths[:6], measured)
    q, v, a = paths[6]
    truth = np.array([changed.inverse_dynamics(*x) for x in zip(q, v, a)])
    nominal = np.array([arm.inverse_dynamics(*x) for x in zip(q, v, a)])
    rel = np.linalg.norm(torques(arm, pi, q, v, a) - truth) / np.linalg.norm(truth)
    assert rel < 0.01 < np.linalg.norm(nominal - truth) / np.linalg.norm(truth)


def test_torques_the_model_already_explains_leave_its_parameters_where_they_are():
    arm, paths = motions("planar3", 3)
    measured = [np.array([arm.inverse_dynamics(*x) for x in zip(*m)]) for m in paths]
    pi0 = inertial_parameters(arm)
    np.testing.assert_allclose(identify(arm, paths, measured), pi0, atol=1e-9 * np.abs(pi0).max())


def test_bad_identification_input_is_refused():
    arm, paths = motions("planar3", 2)
    good = [np.array([arm.inverse_dynamics(*x) for x in zip(*m)]) for m in paths]
    with pytest.raises(ParameterError, match="motions and their torques"):
        identify(arm, paths, good[:1])
    with pytest.raises(ParameterError, match="finite"):
        identify(arm, paths, [good[0], good[1] * np.nan])
    with pytest.raises(ParameterError, match="ridge"):
        identify(arm, paths, good, ridge=0.0)
