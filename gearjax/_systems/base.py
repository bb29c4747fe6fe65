"""The abstract system: everything an analysis may ask of a dynamical system.

Sections, classification, stability, bifurcation, basins, continuation and tracking speak
only to `AbstractSystem` — the way diffrax's integrator speaks only to ``AbstractSolver``
and every tool of Attractors.jl to one abstract dynamical system. No analysis asks which
kind of system it has.

A *step* is one application of the system's basic map: one mesh for a gear model (the
micro map), one forcing period for a `gj.ForcedSystem`, whatever the subclass says for a
system of your own. The macro map is ``r`` steps (``r`` = 1 unless the system has a longer
combination period).

A new system is one subclass (see docs/architecture.md and docs/new_system.md): it must
implement ``dim``, ``step_time`` and ``step`` (one step of one state, with a status); the
rest of the core contract has defaults a subclass may override for speed or meaning
(``block`` for a batch path of its own, state names and units, its parameter naming).
Anything beyond the core — clearances and their contact statistics, the observable of a
severity, several values per call, a solver — is a *capability* the system declares by
inheriting it (`gearjax/_systems/capabilities.py`). A subclass that leaves an abstract
member out fails at construction, naming it.

User-level objects that are not systems themselves (a `gj.Model`, a `gj.GearPair`) are
turned into one by `as_system` through `register` — the gear family registers itself in
`gearjax/_systems/gear.py` — and name their parameters through the same registration, so the
analyses reach parameters by `parameter_names`, `with_parameter` and `parameter_setter`
whatever the system.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._core.engine import DIVERGED, NONFINITE, OK
from .._core.engine import finite_single as finite_single

__all__ = ["AbstractSystem", "AbstractSolved", "as_system", "register", "parameter_names",
           "with_parameter", "parameter_setter"]


class AbstractSystem(eqx.Module):
    """A discrete-time dynamical system as the analyses see it: a step map for a batch of
    states, with a status per state.

    **To implement** (abstract: a subclass without one cannot be constructed):

    - ``dim`` (int): the state dimension d.
    - ``step_time``: the length of one step in the system's time unit (``time_unit``).
    - ``step(y, k)``: one step of one state y (d,) from step index k (a traced integer):
      returns ``(y_next, status)``, status ``gj.Status.OK`` (0) or a failure code of `gj.Status`.

    **May override** (defaults in brackets) — the rest of the core contract:

    - time: ``r`` [1], ``time_unit`` ["t"], ``step_name`` ["step"], ``section_step``;
    - names: ``state_names`` [y0, y1, …], ``state_units``, ``state_labels``;
    - states: ``bound`` [1e8: a state beyond it is diverged], ``check_state``,
      ``default_state`` [zeros], ``random_states`` [refused];
    - the map of a batch: ``block`` [``step`` in a loop, vmapped], ``section_points``;
    - parameters (one mechanism): ``parameter_names`` / ``check_parameter`` /
      ``parameter`` / ``parameter_unit`` / ``with_parameter`` / ``parameter_setter`` [the
      module's scalar float fields];
    - ``describe`` (result attributes).

    Everything else is a capability (`gj.AbstractClearances`, `gj.AbstractObservable`,
    `gj.AbstractRefinable`, `gj.AbstractValueBatching`, `gj.AbstractSolved`,
    `gj.AbstractDeviceStepper`, `gj.AbstractDenseOutput`, `gj.AbstractVariableSpeed`,
    `gj.AbstractMeshing`).
    """

    # -- what a subclass must say ---------------------------------------------------------
    @property
    @abc.abstractmethod
    def dim(self) -> int | None:
        """The state dimension d (None: any, taken from the states given)."""

    @property
    @abc.abstractmethod
    def step_time(self):
        """Length of one step, in ``time_unit``."""

    @abc.abstractmethod
    def step(self, y, k):
        """One step of one state y (d,) from step index k: (y_next, status)."""

    # -- time scales and names ----------------------------------------------------------
    @property
    def r(self) -> int:
        """Steps per combination cycle (the macro map); 1 unless the system says otherwise."""
        return 1

    @property
    def time_unit(self) -> str:
        return "t"

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"y{i}" for i in range(self.dim or 2))

    @property
    def state_units(self) -> tuple[str, ...]:
        return tuple(f"y[{i}]" for i in range(self.dim or 2))

    @property
    def state_labels(self) -> tuple[str, ...]:
        """Axis labels of the state coordinates (figures)."""
        return tuple(f"y[{i}]" for i in range(self.dim or 2))

    @property
    def step_name(self) -> str:
        """What one step is called in labels ("mesh", "period", …)."""
        return "step"

    @property
    def bound(self) -> float:
        return 1e8

    def section_step(self, scale: str) -> int:
        """Steps per section step: 1 on Σ_μ, r on Σ_M."""
        return 1 if scale == "micro" else self.r

    def describe(self) -> dict:
        """Attributes for result datasets: the system's name, dimension, state names and
        units, time unit and combination period."""
        return {"system": type(self).__name__, "state_dim": int(self.dim or 0),
                "state_names": list(self.state_names), "state_units": list(self.state_units),
                "time_unit": self.time_unit, "r": int(self.r)}

    def default_state(self):
        """The state a sweep starts from when none is given."""
        return np.zeros(self.dim)

    def random_states(self, n: int, rng_seed: int = 0):
        """``n`` random initial states (n, d) where an analysis is asked for a number of
        states. Default: refused (a system of your own knows where its states lie)."""
        raise ValueError(f"ics: a {type(self).__name__} needs explicit initial states (an "
                         "array (B, d)) or grid=((x_lo, x_hi, nx), (v_lo, v_hi, nv))")

    # -- states -------------------------------------------------------------------------
    def check_state(self, y0, allow_batch: bool = True):
        """The state(s) as a float array, (d,) or (B, d); a ValueError naming y0 and the
        system's dimension otherwise (a single non-finite state too)."""
        y0 = jnp.asarray(y0, dtype=jnp.result_type(float))
        d = self.dim
        ok = y0.ndim == 1 or (allow_batch and y0.ndim == 2)
        if d is None:  # a system for states of any dimension (a gj.ForcedSystem without dim)
            if not ok:
                raise ValueError(f"y0 must be a state (d,) or a batch (B, d); got shape {y0.shape}")
            return finite_single(y0)
        if not ok or y0.shape[-1] != d:
            allowed = f"({d},) or a batch (B, {d})" if allow_batch else f"({d},)"
            raise ValueError(f"y0 must be a state of {type(self).__name__} (dimension {d}) of "
                             f"shape {allowed}; got shape {y0.shape}")
        return finite_single(y0)

    # -- the map ------------------------------------------------------------------------
    def block(self, y, k0, n):
        """n steps from step index k0 for a batch of states (B, d) (or one state (d,)):
        (y_n, status). A failed trajectory is NaN from its failure on and flagged.
        Default: ``step`` in a loop per state, vmapped over the batch (a system with a
        faster batch path of its own overrides it)."""
        single = y.ndim == 1
        yb = y[None] if single else y
        y1, st = jax.vmap(lambda yy: _steps(self, yy, k0, n))(yb)
        return (y1[0], st[0]) if single else (y1, st)

    def section_points(self, y, first, n_keep: int, step: int):
        """The states at the start of steps first, first + step, … (n_keep of them) from
        ``y`` (B, d) (the states at step ``first``): (points (B, n_keep, d), status (B,)).
        Non-finite starting states are replaced by 0 (their status is already failed)."""
        y = jnp.where(jnp.isfinite(y), y, 0.0)
        return _points(self, y, jnp.asarray(first), int(n_keep), int(step))

    # -- parameters ---------------------------------------------------------------------
    def parameter_names(self) -> list[str]:
        """The names `with_parameter` accepts. Default: the module's scalar float fields."""
        out = []
        for f in dataclasses.fields(self):
            if f.metadata.get("static", False):
                continue
            val = getattr(self, f.name, None)
            if isinstance(val, (float, int, np.floating, jax.Array, np.ndarray)) \
                    and not isinstance(val, bool) and np.ndim(val) == 0:
                out.append(f.name)
        return out

    def check_parameter(self, name):
        if not isinstance(name, str):
            raise ValueError(f"param must be a string naming a parameter, got {name!r}")
        if name not in self.parameter_names():
            raise ValueError(f"unknown param {name!r} for {type(self).__name__}; allowed: "
                             f"{self.parameter_names()}")

    def parameter(self, name: str) -> float:
        self.check_parameter(name)
        return float(getattr(self, name))

    def parameter_unit(self, name: str) -> str:
        """The unit of parameter ``name`` ("" for a pure number). Default: ""."""
        self.check_parameter(name)
        return ""

    def with_parameter(self, name: str, value) -> AbstractSystem:
        """This system with parameter ``name`` set to ``value``."""
        self.check_parameter(name)
        return eqx.tree_at(lambda s: getattr(s, name), self,
                           jnp.asarray(float(value), dtype=jnp.result_type(float)))

    def parameter_setter(self, name: str):
        """(system with the parameter present, a traceable setter (system, p) -> system,
        its value p0), for analyses that trace the parameter (continuation)."""
        self.check_parameter(name)
        return self, Setter((name,)), self.parameter(name)

    # -- members the core contract no longer has (kept working, with a warning; duck-typed
    # on the capabilities' members, which this module cannot import without a cycle) ----
    @property
    def has_contact(self) -> bool:
        """Deprecated: ``isinstance(system, gj.AbstractClearances)``."""
        _moved("has_contact", "isinstance(system, gj.AbstractClearances)")
        return hasattr(self, "clearances")

    def block_stats(self, y, k0, n):
        """Deprecated: `block`, or ``gj.internal.contact_block(system, y, k0, n)`` for the
        contact statistics (the same numbers)."""
        _moved("block_stats", "gj.internal.contact_block(system, y, k0, n)")
        return _stats(self, y, k0, n)

    def stepper(self):
        """Deprecated: ``gj.internal.stepper(system)`` (`gj.AbstractDeviceStepper`)."""
        _moved("stepper", "gj.internal.stepper(system)")
        return None, lambda _, y, k, n: _stats(self, y, k, n)


def _stats(system, y, k0, n):
    """``gj.internal.contact_block`` (here, where the deprecated members reach it too): a
    system with clearances (`gj.AbstractClearances`, seen by its ``clearances``) gives its
    rows side by side, any other NaN."""
    single = y.ndim == 1
    yb = y[None] if single else y
    if hasattr(system, "clearances"):
        y1, st, fr, imp = system.contact_block(yb, k0, n)
        contact, impacts = fr.reshape(fr.shape[:1] + (-1,)), jnp.sum(imp, axis=-1)
    else:
        y1, st = system.block(yb, k0, n)
        contact = jnp.full(yb.shape[:1] + (3,), jnp.nan, yb.dtype)
        impacts = jnp.zeros(yb.shape[:1], int)
    if single:
        return y1[0], st[0], contact[0], impacts[0]
    return y1, st, contact, impacts


def _moved(name, instead):
    import warnings

    warnings.warn(f"AbstractSystem.{name} is deprecated (the core contract no longer has "
                  f"it): use {instead}", DeprecationWarning, stacklevel=3)


def _steps(system, y, k0, n):
    """n steps of one state with a sticky status; NaN from a failure on."""
    def body(i, st):
        yy, s = st
        y1, s1 = system.step(jnp.where(s == OK, yy, jnp.zeros_like(yy)), k0 + i)
        finite = jnp.all(jnp.isfinite(y1))
        big = jnp.any(jnp.abs(y1) > system.bound)
        s_new = jnp.where(~finite, NONFINITE, jnp.where(big, DIVERGED, s1))
        s = jnp.where(s == OK, s_new, s)
        return jnp.where(s == OK, y1, jnp.nan * y1), s

    return lax.fori_loop(0, n, body, (y, jnp.asarray(OK)))


@eqx.filter_jit
def _points(system, y, first, n_keep, step):
    def body(carry, j):
        yy, st = carry
        y1, s1 = system.block(jnp.where(jnp.isfinite(yy), yy, 0.0), first + j * step, step)
        st = jnp.where(st == OK, s1, st)
        return (y1, st), yy

    (_, st), pts = lax.scan(body, (y, jnp.full(y.shape[:1], OK)), jnp.arange(n_keep))
    return jnp.moveaxis(pts, 0, 1), st


@dataclasses.dataclass(frozen=True)
class Setter:
    """Sets one parameter inside a traced computation: ``setter(system, p)``. ``path`` is
    the way from the system to the parameter's leaf: attribute names, keys of a dict (a
    string where the object is a dict) and indices of an array (an int): ``("Omega",)``,
    ``("args", "F")``, ``("kappa", 0)``. A value object (equal setters hash equal), so
    jitted functions that take it as a static argument compile once per parameter, not
    once per call. It knows no system's layout: the system says the path."""

    path: tuple

    def __call__(self, m, p):
        return _set_at(m, tuple(self.path), p)


def _set_at(obj, path, p):
    """``obj`` with the leaf at ``path`` replaced by p (functional: nothing is mutated)."""
    head, rest = path[0], path[1:]
    if isinstance(head, int) and not isinstance(head, bool):
        return obj.at[head].set(p if not rest else _set_at(obj[head], rest, p))
    if isinstance(obj, dict):
        return {**obj, head: p if not rest else _set_at(obj[head], rest, p)}
    new = p if not rest else _set_at(getattr(obj, head), rest, p)
    return eqx.tree_at(lambda o: getattr(o, head), obj, new)


# ---------------------------------------------------------------------------------------
# Objects that become systems: the registry
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Family:
    """How a user-level type (not an `AbstractSystem` itself) becomes a system:
    ``prepare(obj, solver) -> AbstractSystem``; ``naming(obj)``: an object that names the
    object's parameters with the *same* members as a system's parameter mechanism
    (``parameter_names``, ``check_parameter``, ``parameter``, ``parameter_unit``,
    ``with_parameter`` -> an object of the family, ``parameter_setter``) — one mechanism
    for systems and families; ``solver(objs, solver)``: the one solver of several."""

    prepare: Callable[[Any, Any], AbstractSystem]
    naming: Callable[[Any], Any]
    solver: Callable[[list, Any], Any] = lambda models, solver: None


_FAMILIES: dict[type, Family] = {}


def register(cls: type, family: Family) -> None:
    """Make instances of ``cls`` usable wherever a system is: one line per family."""
    _FAMILIES[cls] = family


def _family(obj) -> Family | None:
    for cls in type(obj).__mro__:
        if cls in _FAMILIES:
            return _FAMILIES[cls]
    return None


def _refuse(obj):
    families = ", ".join(f"a gj.{c.__name__}" for c in _FAMILIES)
    return TypeError(f"system must be a gj.AbstractSystem (an instance of a subclass: "
                     f"gj.ForcedSystem, a system of your own) or an object of a registered "
                     f"family ({families or 'none registered'}), got {type(obj).__name__}")


class AbstractSolved(AbstractSystem):
    """Capability: a system with a solver of its own (``solver``; ``with_solver``)."""

    solver: eqx.AbstractVar[Any]

    @abc.abstractmethod
    def with_solver(self, solver) -> AbstractSystem:
        """This system stepping with ``solver``."""


def as_system(system, solver=None) -> AbstractSystem:
    """The `AbstractSystem` of ``system``: itself if it is one (with ``solver`` where one
    is given: the system must then be a `gj.AbstractSolved`, a TypeError otherwise), or
    the prepared system of a registered family (a `gj.Model`, a `gj.GearPair`: its
    nondimensional model, with ``solver``). Anything else is refused with a TypeError
    naming the argument and what is allowed."""
    if isinstance(system, AbstractSystem):
        if solver is None:
            return system
        if not isinstance(system, AbstractSolved):
            raise TypeError(f"solver={solver!r} is given, but a {type(system).__name__} does "
                            "not declare the capability gj.AbstractSolved (a solver of its "
                            "own): leave solver out for it")
        return system.with_solver(solver)
    fam = _family(system)
    if fam is None:
        raise _refuse(system)
    return fam.prepare(system, solver)


def naming(system):
    """What names ``system``'s parameters: the system itself (an `AbstractSystem`), or its
    family's naming object (a `gj.Model`, a `gj.GearPair`), which has the same members;
    anything else is refused."""
    if isinstance(system, AbstractSystem):
        return system
    fam = _family(system)
    if fam is None:
        raise _refuse(system)
    return fam.naming(system)


def parameter_names(system) -> list[str]:
    """The parameter names `gj.bifurcation`, `gj.sweep`, tracking and continuation accept
    for ``system`` (a harmonic name ``kappa<n>`` stands for kappa1, kappa2, …)."""
    return naming(system).parameter_names()


def check_parameter(system, name) -> None:
    """A ValueError naming ``name`` and the system's own names if it is not one of them."""
    return naming(system).check_parameter(name)


def with_parameter(system, name: str, value: float):
    """``system`` with parameter ``name`` set to ``value``: for a `gj.Model` or a
    `gj.GearPair` the nondimensional model (SI names for a GearPair), for a
    `gj.ForcedSystem` a key of its args, for any other system its own naming."""
    return naming(system).with_parameter(name, value)


def parameter_setter(system, name):
    """(system with the parameter present, traceable setter (system, p) -> system, p0), for
    analyses that trace the parameter (continuation)."""
    return naming(system).parameter_setter(name)


def common_solver(systems, solver=None):
    """The one solver that serves every system of ``systems`` (parameter values of one
    family): the family's choice, or None for systems that have no solver to choose."""
    fam = None if isinstance(systems[0], AbstractSystem) else _family(systems[0])
    return None if fam is None else fam.solver(list(systems), solver)
