"""The learning parameters ``cmp-lab reproduce`` takes on top of a law (``--kp 60 --alpha-t 30``):
the gains of Eq. (8) and the torque primitive's learning (Eqs. 5-6, 9-10).

Each option's type, range and help come from its :mod:`cmp` dataclass field (:func:`cmp.params.bounds_of`);
a value out of range is that dataclass's own :class:`~cmp.errors.ParameterError` when the scenario
is built. Unset (None), an option leaves the law's value.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import replace
from typing import Any

from cmp.controller import Gains
from cmp.kernels import VonMisesBasis
from cmp.learning import CMPParams
from cmp.params import bounds_of
from cmp.regression import RegressionParams
from cmp.torque_primitive import TPParams

# option -> (dest, the dataclass that bounds it, its place in CMPParams)
OPTIONS: dict[str, tuple[str, type, str]] = {
    "--kp": ("kp", Gains, "gains.kp"),
    "--kd": ("kd", Gains, "gains.kd"),
    "--ki": ("ki", Gains, "gains.ki"),
    "--kn": ("kn", Gains, "gains.kn"),
    "--kq": ("kq", Gains, "gains.kq"),
    "--alpha-t": ("alpha_t", TPParams, "tp.alpha_t"),
    "--beta-t": ("beta_t", TPParams, "tp.beta_t"),
    "--initial-gain": ("initial_gain", TPParams, "tp.initial_gain"),
    "--lead": ("lead", TPParams, "tp.lead"),
    "--lead-max": ("lead_max", TPParams, "tp.lead_max"),
    "--leakage": ("leakage", TPParams, "tp.leakage"),
    "--lambda": ("lam", RegressionParams, "tp.regression.lam"),
    "--n-kernels": ("n_kernels", VonMisesBasis, "tp.basis.n"),
}


def add_learning_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("learning parameters (default: the law's; the cmp-lab law's in brackets)")
    ours = CMPParams()
    for option, (dest, cls, path) in OPTIONS.items():
        b = bounds_of(cls, path.rsplit(".", 1)[1])
        where = "the TP's " if path.count(".") == 2 else ""
        g.add_argument(
            option,
            dest=dest,
            type=int if b.integer else float,
            default=None,
            metavar="N" if b.integer else "X",
            help=f"{where}{b.doc}, in {b.describe()} ({_get(ours, path)})".replace("%", "%%"),
        )


def _get(obj: Any, path: str) -> Any:
    return functools.reduce(getattr, path.split("."), obj)


def _set(obj: Any, path: str, value: Any) -> Any:
    """``obj`` with the field at dotted ``path`` replaced (each frozen dataclass on the way checks itself)."""
    head, _, rest = path.partition(".")
    return replace(obj, **{head: _set(getattr(obj, head), rest, value) if rest else value})


def with_learning(cmp: CMPParams, args: argparse.Namespace) -> CMPParams:
    """``cmp`` (a law) with the learning options that ``args`` sets."""
    for dest, _, path in OPTIONS.values():
        value = getattr(args, dest, None)
        if value is not None:
            cmp = _set(cmp, path, value)
    return cmp
