"""A CMP as plain JSON-able data and back (``GET``/``PUT /api/cmp``).

Loading goes through the library's own constructors, so every check the library makes
(shapes, finiteness, parameter ranges) applies to a CMP that comes in over HTTP.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.experiments import EQ10_LAW
from cmp.kernels import VonMisesBasis
from cmp.learning import CompliantMovementPrimitive
from cmp.periodic_dmp import DMPParams, PeriodicDMP
from cmp.regression import RegressionParams
from cmp.torque_primitive import TPParams

OLD_ERROR = EQ10_LAW.tp
"""The learning error and first gain of CMPs saved before a CMP said which (Eq. 10's, gain 1)."""

FORMAT_VERSION = 1  # [-], "format_version" of an exported CMP; bumped when the layout changes


def _basis(b: VonMisesBasis) -> dict:
    return {"n_kernels": b.n, "h": b.width}


def _regression(r: RegressionParams) -> dict:
    return {"lam": r.lam, "P0": r.P0, "w0": r.w0}


def _basis_from(n: int, h: float) -> VonMisesBasis:
    """The basis of n kernels of width h (None when h is the default width, so bases compare equal)."""
    return VonMisesBasis(n, None if abs(h - VonMisesBasis(n).width) < 1e-12 else h)


def export_cmp(c: CompliantMovementPrimitive, target: int) -> dict[str, Any]:
    """Everything that defines one target's CMP; arrays as nested lists."""
    d, tp = c.dmp, c.tp
    return {
        "format_version": FORMAT_VERSION,
        "target": target,
        "dmp": {
            "omega": d.omega,
            "g": d.g.tolist(),
            "w": d.w.tolist(),
            "y0": d.y0.tolist(),
            "z0": d.z0.tolist(),
            "params": {
                "alpha_z": d.params.alpha_z,
                "beta_z": d.params.beta_z,
                "passes": d.params.passes,
                **_basis(d.params.basis),
                **_regression(d.params.regression),
            },
        },
        "tp": {
            "w": tp.w.tolist(),
            "P": tp.P.tolist(),
            "params": {
                "learning_error": tp.params.learning_error,
                "initial_gain": tp.params.initial_gain,
                "alpha_t": tp.params.alpha_t,
                "beta_t": tp.params.beta_t,
                "lead": tp.params.lead,
                "learning_bandwidth": tp.params.learning_bandwidth,
                "leakage": tp.params.leakage,
                "dc_leakage": tp.params.dc_leakage,
                "adaptive_lead": tp.params.adaptive_lead,
                "lead_max": tp.params.lead_max,
                "learn_null_space": tp.params.learn_null_space,
                **_basis(tp.params.basis),
                **_regression(tp.params.regression),
            },
        },
        "gains": dataclasses.asdict(c.params.gains),
        "sim": {"dt": c.params.sim.dt, "substeps": c.params.sim.substeps},
    }


@dataclass(frozen=True)
class LoadedCMP:
    """Validated library objects built from JSON, ready to hand to the engine."""

    dmp: PeriodicDMP
    tp_params: TPParams
    tp_w: np.ndarray
    tp_P: np.ndarray
    gains: Gains


def build_cmp(data: dict[str, Any]) -> LoadedCMP:
    """Library objects from :func:`export_cmp`'s format; raises ParameterError on bad input.

    A CMP of another ``format_version`` is refused (none means the current one)."""
    version = data.get("format_version")
    if version is not None and version != FORMAT_VERSION:
        raise ParameterError(
            f"this CMP has format version {version!r}; this lab reads format version {FORMAT_VERSION} "
            "(export it again with GET /api/cmp from a matching lab)"
        )
    dm, tp = data["dmp"], data["tp"]
    d = (
        3 if np.shape(dm["y0"]) == (3,) else 2
    )  # the task dimension, by the start: 2 (planar) or 3 (the lab checks its robot)
    axes = "x, y" if d == 2 else "x, y, z"
    for key in ("g", "y0", "z0"):
        if np.shape(dm[key]) != (d,):
            raise ParameterError(f"dmp.{key} must have {d} values ({axes}) [m], got shape {np.shape(dm[key])}")
    n_dmp = dm["params"]["n_kernels"]
    if np.shape(dm["w"]) != (n_dmp, d):
        raise ParameterError(
            f"dmp.w must have shape ({n_dmp}, {d}) (n_kernels, {axes.replace(', ', '/')}), got {np.shape(dm['w'])}"
        )
    dp = dm["params"]
    dmp_params = DMPParams(
        alpha_z=dp["alpha_z"],
        beta_z=dp["beta_z"],
        passes=dp["passes"],
        basis=_basis_from(dp["n_kernels"], dp["h"]),
        regression=RegressionParams(dp["lam"], dp["P0"], dp["w0"]),
    )
    dmp = PeriodicDMP(
        dm["omega"],
        np.array(dm["g"], float),
        np.array(dm["w"], float),
        np.array(dm["y0"], float),
        np.array(dm["z0"], float),
        dmp_params,
    )
    tpp = tp["params"]
    tp_params = TPParams(
        basis=_basis_from(tpp["n_kernels"], tpp["h"]),
        regression=RegressionParams(tpp["lam"], tpp["P0"], tpp["w0"]),
        # the learning error and its first gain: absent in CMPs saved while Eq. (10) was the only
        # error, which keep that error and its gain of 1
        learning_error=tpp.get("learning_error", OLD_ERROR.learning_error),
        initial_gain=tpp.get("initial_gain", OLD_ERROR.initial_gain),
        alpha_t=tpp["alpha_t"],
        beta_t=tpp["beta_t"],
        lead=tpp["lead"],
        # Q-filter: absent in CMPs saved before it existed, which then get today's default
        learning_bandwidth=tpp.get("learning_bandwidth", TPParams.learning_bandwidth),
        leakage=tpp.get("leakage", TPParams.leakage),
        dc_leakage=tpp.get("dc_leakage", TPParams.dc_leakage),
        # the adaptive lead and null-space learning: absent in older CMPs, which get today's defaults
        adaptive_lead=tpp.get("adaptive_lead", TPParams.adaptive_lead),
        lead_max=tpp.get("lead_max", TPParams.lead_max),
        learn_null_space=tpp.get("learn_null_space", TPParams.learn_null_space),
    )
    g = data["gains"]
    return LoadedCMP(
        dmp,
        tp_params,
        np.array(tp["w"], float),
        np.array(tp["P"], float),
        Gains(g["kp"], g["kd"], g["ki"], g["kn"], g.get("kq", Gains.kq)),
    )
