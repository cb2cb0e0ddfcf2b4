"""Bounded parameter fields: the dataclasses are the one source of every default and range."""

from __future__ import annotations

import dataclasses

import pytest

from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis
from cmp.params import Bounds, bounded, bounded_fields, bounds_of, default_of
from cmp.periodic_dmp import DMPParams
from cmp.regression import RegressionParams
from cmp.simulation import SimParams
from cmp.torque_primitive import TPParams

PARAMS = [ArmParams, Gains, SimParams, TPParams, RegressionParams, DMPParams, VonMisesBasis, Wall]


@pytest.mark.parametrize("cls", PARAMS, ids=lambda c: c.__name__)
def test_every_default_lies_in_its_declared_range(cls):
    """Each bounded field's default is allowed by its own range, and the class builds with defaults."""
    fields = bounded_fields(cls)
    assert fields, f"{cls.__name__} declares no bounded field"
    for name, b in fields.items():
        assert b.contains(default_of(cls, name)), name
        lo, hi = b.slider_range
        assert b.lo <= lo < hi <= b.hi, f"{name}: slider {b.slider_range} outside {b.describe()}"
    cls()


@pytest.mark.parametrize("cls", PARAMS, ids=lambda c: c.__name__)
def test_values_just_outside_a_range_are_refused_with_the_range(cls):
    """Beyond either limit (or at an open lower limit) construction fails naming field and range."""
    for name, b in bounded_fields(cls).items():
        below = b.lo if b.lo_open else b.lo - (1 if b.integer else max(abs(b.lo) * 1e-6, 1e-9))
        above = b.hi + 1 if b.integer else b.hi * (1 + 1e-6) + 1e-9
        for bad in (below, above):
            bad = int(bad) if b.integer else float(bad)
            with pytest.raises(ParameterError) as err:
                cls(**{name: bad})
            assert name in str(err.value) and b.describe() in str(err.value)


def test_non_finite_booleans_and_wrong_kinds_are_refused():
    """NaN, infinity, a bool and a float for an integer field are not values of a range."""
    for bad in (float("nan"), float("inf"), True):
        with pytest.raises(ParameterError):
            Gains(kp=bad)
    with pytest.raises(ParameterError, match="integer"):
        SimParams(substeps=2.5)


def test_bounds_are_read_back_from_class_and_instance():
    """bounds_of gives the same Bounds for the class and an instance; unknown names are a KeyError."""
    assert bounds_of(Gains, "kp") == bounds_of(Gains(), "kp")
    assert bounds_of(Gains, "kp").unit == "N/m"
    with pytest.raises(KeyError):
        bounds_of(Gains, "nope")


def test_describe_writes_numbers_as_people_do():
    """Ranges read [0, 1e7] N/m and (0, 0.5], not 1e+07."""
    assert Bounds(0.0, 1e7, "N/m").describe() == "[0, 1e7] N/m"
    assert Bounds(0.0, 0.5, lo_open=True).describe() == "(0, 0.5]"
    assert Bounds(1e-3, 1.0).describe() == "[0.001, 1]"


def test_a_default_outside_its_own_range_is_a_declaration_error():
    """bounded() refuses a default its range excludes, at class definition time."""
    with pytest.raises(ParameterError):

        @dataclasses.dataclass
        class Bad:
            x: float = bounded(2.0, 0.0, 1.0)
