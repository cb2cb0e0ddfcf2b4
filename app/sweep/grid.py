"""What a sweep runs: its parameters (``kp=60,100,150``, ``link_mass=0.5:3:6``, a TOML file), the grid
or the random samples they span, and one :class:`RunSpec` per run.

A parameter is any option of ``cmp-lab reproduce`` (its scenario and learning parameters), by the
option's name with ``_`` or ``-`` (``link_mass``, ``n-targets``, ``lambda``); its type comes from
that option. A run is exactly ``cmp-lab reproduce --no-figures`` with its arguments
(:attr:`RunSpec.argv`), and is identified by a hash of its parameters (:attr:`RunSpec.run_id`).

Values::

    kp=60,100,150          a list
    link_mass=0.5:3:6      6 values from 0.5 to 3, evenly spaced
    kp=10:1000:5:log       5 values from 10 to 1000, geometrically spaced
    robot=planar3,panda    strings; gravity=true,false for on/off options

``--random N --seed S`` draws N runs instead of the grid: from a range uniformly (log-uniformly
with ``:log``, integers for an integer option), from a list one of its values.
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import itertools
import json
import math
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.reproduce import add_arguments

Value = str | int | float | bool
NOT_SWEPT = {"out", "compare_laws", "quick", "no_figures", "workers", "help"}
"""Options of ``reproduce`` that are not a run's parameters (a run writes no files, runs one law,
in one process: its numbers are the same on any number of reproduce's own workers)."""


class SweepError(ValueError):
    """Bad sweep input: reported in one line before any run starts (exit code 2)."""


@dataclass(frozen=True)
class Option:
    """One ``reproduce`` option a sweep can vary."""

    name: str  # the sweep's name: the option without dashes, "-" as "_"
    flag: str  # --link-mass
    action: argparse.Action

    @property
    def kind(self) -> str:
        """'flag' (store_true), 'onoff' (--x/--no-x), 'choice', or the type: 'int', 'float', 'str'."""
        a = self.action
        if isinstance(a, argparse.BooleanOptionalAction):
            return "onoff"
        if a.nargs == 0:
            return "flag"
        if a.choices:
            return "choice"
        return {int: "int", float: "float"}.get(a.type, "str")  # type: ignore[call-overload]

    def convert(self, raw: Any) -> Value:
        """A value of this option from a string or a TOML value, of the option's type."""
        kind = self.kind
        if kind in ("flag", "onoff"):
            if isinstance(raw, bool):
                return raw
            text = str(raw).strip().lower()
            if text in ("true", "yes", "on", "1"):
                return True
            if text in ("false", "no", "off", "0"):
                return False
            raise SweepError(f"{self.name} is on or off (true/false), got {raw!r}")
        if kind == "int":
            try:
                x = float(raw)
            except (TypeError, ValueError):
                raise SweepError(f"{self.name} takes integers, got {raw!r}") from None
            if isinstance(raw, bool) or not x.is_integer():
                raise SweepError(f"{self.name} takes integers, got {raw!r}")
            return int(x)
        if kind == "float":
            try:
                if isinstance(raw, bool):
                    raise ValueError
                return float(raw)
            except (TypeError, ValueError):
                raise SweepError(f"{self.name} takes numbers, got {raw!r}") from None
        text = str(raw).strip()
        if kind == "choice" and text not in self.action.choices:  # type: ignore[operator]
            raise SweepError(f"{self.name} is one of {', '.join(map(str, self.action.choices))}, got {raw!r}")  # type: ignore[arg-type]
        return text

    def argv(self, value: Value) -> list[str]:
        """The command-line arguments that give this option ``value``."""
        kind = self.kind
        if kind == "flag":
            return [self.flag] if value else []
        if kind == "onoff":
            return [self.flag if value else "--no-" + self.flag[2:]]
        return [self.flag, repr(value) if isinstance(value, float) else str(value)]


def reproduce_parser() -> argparse.ArgumentParser:
    """``cmp-lab reproduce``'s own parser: the one definition of a run's arguments."""
    p = argparse.ArgumentParser(prog="cmp-lab reproduce", add_help=False)
    add_arguments(p)
    return p


def options() -> dict[str, Option]:
    """Every parameter a sweep can vary, by name."""
    out = {}
    for a in reproduce_parser()._actions:
        flags = [s for s in a.option_strings if s.startswith("--")]  # --gravity before --no-gravity
        if not flags:
            continue
        name = flags[0][2:].replace("-", "_")
        if name not in NOT_SWEPT and a.dest not in NOT_SWEPT:
            out[name] = Option(name, flags[0], a)
    return out


def option(name: str, table: dict[str, Option]) -> Option:
    key = name.strip().replace("-", "_")
    if key in table:
        return table[key]
    near = difflib.get_close_matches(key, table, n=1)
    hint = f" (did you mean {near[0]}?)" if near else ""
    raise SweepError(f"unknown parameter {name.strip()!r}{hint}; the parameters are: {', '.join(table)}")


@dataclass(frozen=True)
class Axis:
    """One swept parameter: a list of values, or a range ``lo:hi:n`` (``log``: geometric)."""

    option: Option
    values: tuple[Value, ...]
    lo: float | None = None  # a range's ends, for random draws
    hi: float | None = None
    log: bool = False


def parse_axis(name: str, spec: Any, table: dict[str, Option]) -> Axis:
    """An :class:`Axis` from ``spec``: "a,b,c", "lo:hi:n[:log]", a TOML list, a number or a string."""
    opt = option(name, table)
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{opt.name}: empty list of values")
        return Axis(opt, tuple(opt.convert(v) for v in spec))
    if isinstance(spec, dict):
        raise SweepError(f"{opt.name}: give a list or 'lo:hi:n', got a table")
    text = spec if isinstance(spec, str) else json.dumps(spec)
    parts = [s.strip() for s in text.split(":")]
    if len(parts) in (3, 4) and opt.kind in ("int", "float"):
        return _range(opt, parts)
    values = [s for s in (v.strip() for v in text.split(",")) if s]
    if not values:
        raise SweepError(f"{opt.name}: empty list of values ({text!r})")
    return Axis(opt, tuple(opt.convert(v) for v in values))


def _range(opt: Option, parts: list[str]) -> Axis:
    text = ":".join(parts)
    log = len(parts) == 4
    if log and parts[3] != "log":
        raise SweepError(f"{opt.name}: a range is lo:hi:n or lo:hi:n:log, got {text!r}")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), float(parts[2])
    except ValueError:
        raise SweepError(f"{opt.name}: a range is lo:hi:n with numbers, got {text!r}") from None
    if not (n.is_integer() and n >= 1):
        raise SweepError(f"{opt.name}: empty range {text!r} (n must be a whole number >= 1)")
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise SweepError(f"{opt.name}: a range's ends must be finite, got {text!r}")
    if log and not (lo > 0 and hi > 0):
        raise SweepError(f"{opt.name}: a log range needs positive ends, got {text!r}")
    k = int(n)
    if k == 1:
        raw = [lo]
    elif log:
        raw = [math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * i / (k - 1)) for i in range(k)]
    else:
        raw = [lo + (hi - lo) * i / (k - 1) for i in range(k)]
    values = [_tidy(x) for x in raw]
    if opt.kind == "int":
        bad = [x for x in values if not float(x).is_integer()]
        if bad:
            raise SweepError(f"{opt.name} takes integers: {text!r} gives {bad[0]:g}")
    return Axis(opt, tuple(dict.fromkeys(opt.convert(x) for x in values)), lo, hi, log)


def _tidy(x: float) -> float:
    """12 significant digits: 0.1 + 0.2 steps read 0.3, not 0.30000000000000004."""
    return float(f"{x:.12g}")


@dataclass(frozen=True)
class RunSpec:
    """One run: its parameters (name -> value, in the sweep's order)."""

    params: tuple[tuple[str, Value], ...]
    flags: tuple[tuple[str, ...], ...]  # each parameter's reproduce arguments

    @property
    def argv(self) -> list[str]:
        """The arguments of ``cmp-lab reproduce`` (figures off) that make this run."""
        return [a for f in self.flags for a in f]

    @property
    def run_id(self) -> str:
        """A stable hash of the parameters (12 hex digits): the same run has the same id in any sweep."""
        canon = json.dumps(sorted(self.params), separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()[:12]

    @property
    def command(self) -> str:
        return " ".join(["cmp-lab reproduce --no-figures", *self.argv])


def _spec(axes: list[Axis], values: tuple[Value, ...]) -> RunSpec:
    return RunSpec(
        tuple((a.option.name, v) for a, v in zip(axes, values)),
        tuple(tuple(a.option.argv(v)) for a, v in zip(axes, values)),
    )


def runs(axes: list[Axis], n_random: int = 0, seed: int = 0) -> list[RunSpec]:
    """The grid of ``axes`` (the last one varies fastest), or ``n_random`` draws with ``seed``;
    each distinct run once."""
    if n_random:
        rng = random.Random(seed)
        chosen = [tuple(_draw(a, rng) for a in axes) for _ in range(n_random)]
    else:
        chosen = list(itertools.product(*(a.values for a in axes)))
    specs = [_spec(axes, v) for v in chosen]
    return list({s.run_id: s for s in specs}.values())


def _draw(a: Axis, rng: random.Random) -> Value:
    if a.lo is None or a.hi is None or len(a.values) == 1:
        return rng.choice(a.values)
    lo, hi = min(a.lo, a.hi), max(a.lo, a.hi)
    if a.option.kind == "int":
        return rng.randint(int(lo), int(hi))
    if a.log:
        return float(f"{math.exp(rng.uniform(math.log(lo), math.log(hi))):.6g}")
    return float(f"{rng.uniform(lo, hi):.6g}")


def load_config(path: Path) -> dict[str, Any]:
    """A sweep file (TOML)::

    random = 20          # optional: 20 random draws instead of the grid
    seed = 1
    [params]
    kp = [60, 100, 150]
    link_mass = "0.5:3:6"
    iterations = 25
    """
    import tomllib

    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise SweepError(f"cannot read {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path} is not valid TOML: {exc}") from None
    unknown = set(data) - {"params", "random", "seed"}
    if unknown:
        raise SweepError(f"{path}: unknown key {sorted(unknown)[0]!r} (keys: params, random, seed)")
    if not isinstance(data.get("params", {}), dict):
        raise SweepError(f"{path}: params must be a table ([params])")
    return data


def axes_from(cli: list[str], config: dict[str, Any] | None) -> list[Axis]:
    """The axes of a file's ``[params]`` then of ``--param name=values`` (which replace a file's)."""
    table = options()
    given: dict[str, Any] = dict((config or {}).get("params", {}))
    for item in cli:
        name, eq, spec = item.partition("=")
        if not eq or not name.strip():
            raise SweepError(f"--param takes name=values, got {item!r}")
        given[name.strip()] = spec
    axes: dict[str, Axis] = {}
    for name, spec in given.items():
        axis = parse_axis(name, spec, table)
        axes.pop(axis.option.name, None)  # n-targets and n_targets are one parameter
        axes[axis.option.name] = axis
    return list(axes.values())
