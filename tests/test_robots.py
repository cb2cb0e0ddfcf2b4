"""Any robot arm: the generic Pinocchio robot, the shipped Panda and UR5, a user's URDF, and the
paper's task on them (gravity compensation, torque and joint limits, 3-D walls)."""

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from cmp.arm import ArmParams, PlanarArm, build_model
from cmp.contact import Wall
from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario, run_reaching
from cmp.joint_path import PostureParams, resolve
from cmp.robot import Robot
from cmp.robots import ROBOTS, RobotParams, available, make_robot
from cmp.simulation import execute
from cmp.stability import SampledLoop
from cmp.trajectory import reach_and_return

needs_robots = pytest.mark.skipif(not available("panda"), reason="example-robot-data is not installed")


@pytest.fixture(scope="module")
def panda():
    return make_robot(RobotParams("panda"))


@pytest.fixture(scope="module")
def ur5():
    return make_robot(RobotParams("ur5"))


def test_the_generic_robot_on_the_planar_model_equals_the_planar_arms_closed_forms():
    """Robot's Pinocchio-only kinematics and PlanarArm's closed forms give the same numbers."""
    params = ArmParams()
    closed, generic = PlanarArm(params), Robot(build_model(params), "ee", 2, "planar")
    rng = np.random.default_rng(3)
    qs = rng.uniform(-np.pi, np.pi, size=(5, 3))
    np.testing.assert_allclose(generic.link_tips(qs), closed.link_tips(qs), atol=1e-12)
    np.testing.assert_allclose(generic.points_along(qs), closed.points_along(qs), atol=1e-12)
    for q, tips in zip(qs, closed.link_tips(qs)):
        np.testing.assert_allclose(generic.tip_jacobians_at(tips, q), closed.tip_jacobians_at(tips), atol=1e-12)


@needs_robots
def test_the_panda_has_seven_joints_with_its_fingers_locked(panda):
    assert (panda.n, panda.d, panda.ee_frame) == (7, 3, "panda_hand_tcp")
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert panda.drawing.urdf is not None and panda.drawing.urdf.endswith("panda.urdf")
    assert dict(panda.drawing.locked) == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    np.testing.assert_allclose(panda.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    assert panda.position_upper[3] == pytest.approx(-0.0698, abs=1e-3)  # joint 4 never reaches 0
    assert panda.compensates_gravity  # the 3-D robots start in gravity, compensated
    np.testing.assert_allclose(panda.model.armature, 0.1)  # the reflected rotor inertia of the preset


@needs_robots
def test_the_ur5_has_six_joints(ur5):
    assert (ur5.n, ur5.d, ur5.ee_frame) == (6, 3, "tool0")
    np.testing.assert_allclose(ur5.effort_limit, [150, 150, 150, 28, 28, 28])


@pytest.mark.parametrize(
    "robot, message",
    [
        (lambda: RobotParams("kuka"), "unknown robot 'kuka'"),
        (lambda: make_robot(RobotParams("/nowhere/arm.urdf", ee_frame="tool")), "does not exist"),
        (lambda: RobotParams("/x/arm.urdf"), "needs its end-effector frame"),
    ],
)
def test_a_bad_robot_is_one_clear_error(robot, message):
    with pytest.raises(ParameterError, match=message):
        robot()


def test_a_urdf_that_does_not_parse_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ParameterError, match="does not parse"):
        make_robot(RobotParams(str(bad), ee_frame="a"))


@needs_robots
def test_a_users_urdf_loads_and_an_unknown_frame_is_refused(panda):
    path = panda.drawing.urdf
    assert path is not None
    mine = make_robot(RobotParams(path, ee_frame="panda_link8"))
    assert mine.n == 9 and mine.d == 3  # a user's URDF keeps every joint (nothing locked)
    with pytest.raises(ParameterError, match="'no_such_frame' is not in the model"):
        make_robot(RobotParams(path, ee_frame="no_such_frame"))


@needs_robots
def test_compensation_uses_the_nominal_model_so_a_payload_is_left_to_learn(panda):
    q = np.array(ROBOTS["panda"].ready)
    heavy = panda.with_params(payload_kg=2.0)
    np.testing.assert_array_equal(heavy.gravity_torques(q), panda.gravity_torques(q))  # the controller's model
    plant = pin.computeGeneralizedGravity(heavy.model, heavy.model.createData(), q)
    nominal = pin.computeGeneralizedGravity(panda.model, panda.model.createData(), q)
    assert np.abs(plant - nominal).max() > 2.0  # 2 kg at the hand: newtons-metres more at the shoulder


@needs_robots
def test_a_compensated_arm_holds_still_and_an_uncompensated_one_sags(panda):
    """At rest at q0 with zero TP: with g(q) added the hand stays put; without it, it falls."""
    sc = ReachingScenario.on("panda")
    q0 = sc.initial_configuration(panda)
    still = reach_and_return(sc.y0, sc.y0, 1.0, 0.01)
    held = execute(panda, q0, still, np.zeros((still.n_samples, 7)), sc.cmp.gains)
    falling = make_robot(sc.robot, replace(sc.arm, gravity_compensation=False))
    sagged = execute(falling, q0, still, np.zeros((still.n_samples, 7)), sc.cmp.gains)
    assert held.max_error < 1e-6
    assert sagged.max_error > 0.02 and sagged.y[-1, 2] < sc.y0[2]  # down, by centimetres
    assert held.tau_g is not None and sagged.tau_g is None


@needs_robots
def test_torques_beyond_the_effort_limits_are_clipped_and_counted(panda):
    sc = ReachingScenario.on("panda")
    q0 = sc.initial_configuration(panda)
    c = sc.primitive(sc.targets()[0], 7)
    free = c.execute(panda, q0, use_tp=False)
    assert free.clipped == 0
    weak = make_robot(sc.robot, sc.arm)
    weak.effort_limit = np.full(7, 0.5)  # motors far too weak for the reach
    ex = c.execute(weak, q0, use_tp=False)
    assert ex.clipped > 0
    assert ex.rms_error > free.rms_error


@needs_robots
def test_a_path_beyond_a_joint_limit_is_refused_naming_the_joint(panda):
    sc = ReachingScenario.on("panda")
    q0 = sc.initial_configuration(panda)
    narrow = make_robot(sc.robot, sc.arm)
    narrow.position_lower, narrow.position_upper = narrow.position_lower.copy(), narrow.position_upper.copy()
    narrow.position_lower[1], narrow.position_upper[1] = q0[1] - 1e-3, q0[1] + 1e-3  # joint 2 may hardly move
    reach = reach_and_return(sc.y0, np.add(sc.y0, (0.0, 0.0, 0.2)), 2.0, 0.01)
    resolve(panda, q0, reach, PostureParams())  # the real limits admit it
    with pytest.raises(ParameterError, match="joint panda_joint2 would leave its range"):
        resolve(narrow, q0, reach, PostureParams())


@needs_robots
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_sampled_loop_is_stable_on_the_3d_robots_at_the_papers_control_step(name):
    """The preset gains at 10 ms control: every eigenvalue of the linearised loop inside the unit
    circle along a reach (the armature is what makes the Panda's light wrist so)."""
    sc = ReachingScenario.on(name)
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    ex = sc.primitive(sc.targets()[0], arm.n).execute(arm, q0, use_tp=False)
    assert SampledLoop(arm, ex.q[::25], sc.cmp.sim.dt, sc.cmp.sim.substeps).radius(sc.cmp.gains) < 1.0


@needs_robots
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_papers_task_is_learned_on_a_3d_robot(name):
    """8 targets on a vertical circle, 6 iterations from zero TP: the error falls below 1 mm,
    the posture comes back, no joint nears its limits, no torque is clipped."""
    r = run_reaching(ReachingScenario.on(name), iterations=6, bump_at=None)
    assert r.targets.shape == (8, 3)
    assert r.mean_rms[0] > 5e-3 and r.mean_rms[-1] < 1e-3
    assert np.nanmax(r.posture) < 0.01
    assert r.limit_margin > 0.1 and r.clipped is not None and r.clipped.sum() == 0


@needs_robots
def test_a_3d_wall_stops_the_hand_and_pushes_along_its_normal(panda):
    sc = ReachingScenario.on("panda")
    q0 = sc.initial_configuration(panda)
    target = sc.targets()[2]  # straight up
    wall = Wall(point=tuple(np.add(sc.y0, (0.0, 0.0, 0.1))), normal=(0.0, 0.0, -1.0))
    ex = sc.primitive(target, 7).execute(panda, q0, wall=wall, use_tp=False)
    assert ex.impulse > 0.0
    assert ex.y[:, 2].max() < sc.y0[2] + 0.1 + 0.01  # stopped within a centimetre of the plane
    pushing = np.linalg.norm(ex.force, axis=1) > 0
    np.testing.assert_allclose(ex.force[pushing][:, :2], 0.0, atol=1e-9)  # along -z only
    assert np.all(ex.force[pushing][:, 2] < 0)


def test_a_wall_is_a_line_in_2d_or_a_plane_in_3d():
    assert Wall(point=(0.0, 0.0, 1.0), normal=(0.0, 0.0, 2.0)).normal == (0.0, 0.0, 1.0)
    with pytest.raises(ParameterError, match="both alike"):
        Wall(point=(0.0, 0.0), normal=(0.0, 0.0, 1.0))


@needs_robots
def test_the_scenario_on_a_robot_puts_the_targets_on_its_vertical_circle():
    sc = ReachingScenario.on("ur5")
    t = sc.targets()
    np.testing.assert_allclose(np.linalg.norm(t - np.array(sc.y0), axis=1), sc.radius)
    np.testing.assert_allclose(t[:, 0], sc.y0[0])  # the plane x = const, in front of the robot
    assert ReachingScenario().targets().shape == (8, 2)  # the planar default unchanged


@needs_robots
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_presets_circles_stay_away_from_singularities(name):
    """The manipulability sqrt(det(J J^T)) along every reach's joint path stays above 0.05 m^3."""
    sc = ReachingScenario.on(name)
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    for target in sc.targets():
        path = sc.primitive(target, arm.n).joint_path(arm, q0)
        assert path is not None
        J = np.array([arm.jacobian(q) for q in path.q[::10]])
        assert np.sqrt(np.linalg.det(J @ J.swapaxes(1, 2))).min() > 0.05


def _erd(path: str) -> str:
    from cmp.robots import example_robot_data

    return str(example_robot_data() / "example-robot-data" / "robots" / path)


@needs_robots
def test_an_untuned_urdf_starts_at_its_most_manipulable_posture_and_learns():
    """The xArm 7, which nothing here was tuned for: its zero is the arm stretched up, near a
    singularity; the start is its most manipulable sampled posture, and 6 iterations learn below 1 mm."""
    robot = RobotParams(_erd("xarm_description/urdf/xarm7.urdf"), ee_frame="link_eef")
    sc = ReachingScenario.on(robot)
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    J0, Jz = arm.jacobian(q0), arm.jacobian(np.zeros(7))
    assert np.linalg.det(J0 @ J0.T) > 10 * np.linalg.det(Jz @ Jz.T)  # manipulability x5
    np.testing.assert_allclose(arm.model.armature, 0.1)  # every URDF robot gets the motors' inertia
    r = run_reaching(sc, iterations=6, bump_at=None)
    assert r.mean_rms[0] > 1e-3 and r.mean_rms[-1] < 1e-3


@needs_robots
def test_a_frame_that_a_body_and_a_joint_share_is_the_body():
    """Unitree's Z1 names a body and a joint gripperStator: the end effector is the body's frame."""
    arm = make_robot(RobotParams(_erd("z1_description/urdf/z1.urdf"), ee_frame="gripperStator"))
    assert arm.model.frames[arm.ee].type == pin.FrameType.BODY


@needs_robots
def test_a_run_that_diverges_reports_no_finite_error():
    """Without rotor inertia the xArm 7's 10 ms loop is unstable: every execution diverges within
    a few steps, and the result says so (inf, no iteration reaching 1 cm, no re-adaptation) instead
    of the micrometres of the few steps before each stopped."""
    robot = RobotParams(_erd("xarm_description/urdf/xarm7.urdf"), ee_frame="link_eef", armature=0.0)
    r = run_reaching(ReachingScenario.on(robot), iterations=3, bump_at=2)
    assert all(d is not None for row in r.diverged for d in row)
    assert np.all(np.isinf(r.rms_error)) and r.iterations_to(0.01) is None and r.readapt_iterations() is None


@needs_robots
def test_continuous_joints_are_refused_with_one_line():
    with pytest.raises(ParameterError, match="only revolute and prismatic joints"):
        make_robot(RobotParams(_erd("kinova_description/robots/kinova.urdf"), ee_frame="j2s6s200_end_effector"))


@needs_robots
def test_a_wall_through_the_arm_at_its_start_is_no_collision_test():
    """A circle turned 40 degrees on the Panda: the infinite plane across the first reach cuts the
    links behind the hand at their start, so there is no collision test to run (the impulse ratio
    of two controllers pushing on it from the first step was 2.0), and the error says so."""
    from cmp.wall_test import run_walls

    sc = ReachingScenario.on("panda", radius=0.15, n_targets=5, angle_offset_deg=40.0)
    with pytest.raises(ParameterError, match="the wall cuts the arm at its start posture"):
        run_walls(sc, target=0, iterations=1)
    run_walls(ReachingScenario.on("panda"), target=0, iterations=1, baseline_sims=(None,))  # the preset's is clear


def test_a_robot_pickles_after_its_batched_physics_ran():
    """A robot goes to a worker process (the reproduction's, a sweep's) after it has made its
    ModelPool, which Pinocchio cannot pickle: the copy has the same model and makes its own pool."""
    import pickle

    from cmp.scenario import ReachingScenario

    sc = ReachingScenario()
    arm = sc.make_robot()
    arm.model_pool(4)
    copy = pickle.loads(pickle.dumps(arm))
    q = sc.initial_configuration(arm)
    np.testing.assert_array_equal(copy.mass_matrix(q), arm.mass_matrix(q))
    assert copy.model_pool(4) is not None


@pytest.mark.parametrize(
    "name", ["planar3", pytest.param("panda", marks=needs_robots), pytest.param("ur5", marks=needs_robots)]
)
def test_no_contact_point_moves_faster_than_the_reach_bound(name):
    """contact_reach bounds every contact point's speed: |J_i q'| <= sum_j R_j |q'_j| in random
    postures and speeds, and the bound is not loose by orders (the end effector at the planar arm's
    stretched posture moving one joint reaches it)."""
    robot = make_robot(RobotParams(name))
    R = robot.contact_reach
    assert R.shape == (robot.n,) and np.all(np.isfinite(R)) and np.all(R > 0)
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, robot.n)
        v = rng.normal(size=robot.n) * rng.uniform(0.1, 10.0)
        speeds = np.linalg.norm(robot.tip_jacobians_at(robot.link_tips(q[None])[0], q) @ v, axis=1)
        assert speeds.max() <= R @ np.abs(v) * (1 + 1e-12)
    if name == "planar3":
        np.testing.assert_allclose(R, [3.0, 2.0, 1.0])
        J_ee = robot.tip_jacobians_at(robot.link_tips(np.zeros((1, 3)))[0], np.zeros(3))[-1]
        np.testing.assert_allclose(np.linalg.norm(J_ee[:, 0]), R[0])


def test_skipping_the_far_arms_wall_checks_changes_no_number(arm, q0):
    """Conservative advancement: a walled batch whose arms are checked only when their clearance
    bound reaches 0 gives every array a batch checked at every physics step gives, to the last bit
    (checking every step: a robot whose contact_reach is inf, no bound)."""
    from cmp.learning import batch_steps, drain
    from cmp.wall_test import wall_across_path

    sc = ReachingScenario()
    cmps = [sc.primitive(t, arm.n) for t in sc.targets()]
    wall = wall_across_path(cmps[0].dmp.y0, sc.targets()[0], 0.6)
    walls = [wall, None, wall, wall, None, wall, wall, wall]
    bounded = drain(batch_steps(cmps, arm, q0, walls))
    unbounded_arm = PlanarArm(ArmParams())
    unbounded_arm._reach = np.full(arm.n, np.inf)
    every_step = drain(batch_steps(cmps, unbounded_arm, q0, walls))
    assert sum(ex.impulse > 0 for ex in bounded) >= 2  # some touch, some do not
    for a, b in zip(bounded, every_step):
        for f in ("y", "q", "v", "a", "tau", "force"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert a.impulse == b.impulse
