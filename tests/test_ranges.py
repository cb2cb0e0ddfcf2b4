"""Every range and default is written once, in the library's parameter dataclasses (cmp.params):
the REST schema, the viewer's sliders and the engine's typed changes read them from there."""

from __future__ import annotations

import pytest
from support import fast, poll

from app.api.schemas import ConfigPatch, GainsModel, RobotPatch, WallExperimentIn, WallPatch
from app.engine import commands as c
from app.engine.changes import TP_KERNELS, GainsChange, RobotChange, TPChange, WallChange
from app.engine.engine import Engine
from app.engine.wall_experiment import WallTest
from app.settings import Settings
from app.viewer.viewer import Viewer
from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.params import bounds_of, default_of
from cmp.torque_primitive import TPParams

PATCH_FIELDS = [
    (ConfigPatch.model_fields["speed"], Settings, "speed"),
    (RobotPatch.model_fields["inertia_scale"], ArmParams, "inertia_scale"),
    (RobotPatch.model_fields["mass_scale"], ArmParams, "mass_scale"),
    (WallPatch.model_fields["damping"], Wall, "damping"),
    (GainsModel.model_fields["kp"], Gains, "kp"),
    (WallExperimentIn.model_fields["fraction"], WallTest, "fraction"),
]


def limits(field) -> dict[str, float]:
    """The numeric limits pydantic enforces on a field, by name (ge, gt, le)."""
    out = {}
    for m in field.metadata:
        for name in ("ge", "gt", "le"):
            if getattr(m, name, None) is not None:
                out[name] = getattr(m, name)
    return out


@pytest.mark.parametrize(("field", "cls", "name"), PATCH_FIELDS, ids=[f"{c.__name__}.{n}" for _, c, n in PATCH_FIELDS])
def test_schema_ranges_are_the_dataclass_ranges(field, cls, name):
    """A REST field allows exactly the range its dataclass declares, open or closed at the bottom."""
    b = bounds_of(cls, name)
    assert limits(field) == ({"gt": b.lo} if b.lo_open else {"ge": b.lo}) | {"le": b.hi}
    assert b.unit in (field.description or "")


def test_the_wall_stiffness_range_is_the_walls_capped_where_the_step_stays_stable():
    """WallPatch and WallExperimentIn stiffness: Wall's open lower limit, its upper one capped at 2 m / h^2."""
    from app.engine.workspace import max_wall_stiffness
    from cmp.simulation import SimParams

    b = bounds_of(Wall, "stiffness")
    k_max = max_wall_stiffness(ArmParams(), SimParams())
    assert k_max < b.hi  # the cap is what binds, so the test tells the two apart
    for field in (WallPatch.model_fields["stiffness"], WallExperimentIn.model_fields["stiffness"]):
        assert limits(field) == {"gt": b.lo, "le": k_max}
        assert b.unit in (field.description or "")


def test_the_gains_patch_carries_the_gains_and_the_tp_rates_ranges():
    """PATCH /api/config gains: Eq. (8)'s ranges from Gains, alpha_t/beta_t from TPParams, kernels from the lab."""
    from app.api.schemas import GainsPatch

    for name in ("kp", "kd", "ki", "kn"):
        assert limits(GainsPatch.model_fields[name])["le"] == bounds_of(Gains, name).hi
    for name in ("alpha_t", "beta_t"):
        assert limits(GainsPatch.model_fields[name])["le"] == bounds_of(TPParams, name).hi
    assert limits(GainsPatch.model_fields["n_kernels"]) == {"ge": TP_KERNELS.lo, "le": TP_KERNELS.hi}


def test_the_wall_test_defaults_are_the_walls():
    """The collision test's wall is as stiff and damped as a default Wall."""
    assert WallTest().stiffness == default_of(Wall, "stiffness") == WallExperimentIn().stiffness
    assert WallTest().damping == default_of(Wall, "damping") == WallExperimentIn().damping
    with pytest.raises(ParameterError, match="stiffness"):
        WallTest(stiffness=0.0)


def test_typed_changes_touch_only_the_fields_given():
    """A change replaces the named fields and keeps the others; an empty change is falsy."""
    g = Gains()
    assert GainsChange(kd=35).apply(g) == Gains(kp=g.kp, kd=35.0, ki=g.ki, kn=g.kn)
    assert isinstance(GainsChange(kd=35).kd, float)
    assert not GainsChange() and not WallChange() and RobotChange(gravity=False)
    tp = TPChange(alpha_t=5.0, n_kernels=12).apply(TPParams())
    assert (tp.alpha_t, tp.beta_t, tp.basis.n) == (5.0, TPParams().beta_t, 12)
    assert TPChange.of({"kp": 1.0, "beta_t": 2.0}) == TPChange(beta_t=2.0)  # not its field: not its change


def test_a_typed_change_out_of_range_is_refused_by_the_dataclass():
    """The library's __post_init__ is the check: a gain beyond its bound raises ParameterError naming it."""
    with pytest.raises(ParameterError, match="kp"):
        GainsChange(kp=2 * bounds_of(Gains, "kp").hi).apply(Gains())
    with pytest.raises(ParameterError, match="n_kernels"):
        TPChange(n_kernels=int(TP_KERNELS.hi) + 1)


def test_alpha_t_and_beta_t_travel_as_tp_parameters(engine):
    """Configure(tp=...) sets the TP's learning rates of every target; the gains stay as they were."""
    before = engine.snapshot()
    engine.call(c.Configure(tp=TPChange(alpha_t=7.0, beta_t=3.0)))
    s = engine.snapshot()
    assert (s.tp.alpha_t, s.tp.beta_t, s.tp.n_kernels) == (7.0, 3.0, before.tp.n_kernels)
    assert s.gains == before.gains
    assert all(cm["tp"]["params"]["alpha_t"] == 7.0 for cm in engine.call(c.ExportState())[0])


def test_the_viewer_sliders_span_the_dataclass_working_ranges():
    """Each gain, TP-rate and robot slider goes from the dataclass's slider range's low to its high."""
    settings = fast(viewer=True, n_targets=1)
    engine = Engine(settings)
    engine.start()
    viewer = Viewer(engine, settings)
    viewer.start()
    try:
        p = poll(lambda: viewer.panels)
        expected = {name: bounds_of(Gains, name).slider_range for name in ("kp", "kd", "ki", "kn", "kq")}
        expected |= {name: bounds_of(TPParams, name).slider_range for name in ("initial_gain", "alpha_t", "beta_t")}
        assert {name: (h.min, h.max) for name, h in p.gains.items()} == expected
        assert (p.inertia.min, p.inertia.max) == bounds_of(ArmParams, "inertia_scale").slider_range
        assert (p.mass.min, p.mass.max) == bounds_of(ArmParams, "mass_scale").slider_range
        assert (p.speed.min, p.speed.max) == bounds_of(Settings, "speed").slider_range
        assert (p.kernels.min, p.kernels.max) == TP_KERNELS.slider_range
        lo, hi = bounds_of(Wall, "stiffness").slider_range
        assert (p.stiffness.min, p.stiffness.max) == (lo / 1e3, hi / 1e3)  # shown in kN/m
    finally:
        viewer.stop()
        engine.stop()
