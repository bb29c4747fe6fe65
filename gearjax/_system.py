"""The one interface every analysis uses to reach a system (gear `Model` or `ForcedSystem`).

Sections, classification, stability, bifurcation and basins all need the same few things
of a system: *n steps of its map from step k for a batch of states, with a status per
state*, the per-step section points, the step length, the state dimension and the
combination period r. `as_system(system, solver)` wraps either kind once, and the analyses
speak only to the wrapper — the way every tool of Attractors.jl speaks to one abstract
dynamical system. Nothing outside this module dispatches on the kind of system.

The interface is ``block`` / ``block_stats`` (n steps for a batch, with status, contact and
impacts), ``section_points`` (the states at every section step), ``step_time``, ``dim``,
``r``, ``has_contact`` and ``check_state``. A new kind of system gets a branch in
`as_system` and in those methods; the analyses do not change.

A *step* is one application of the system's basic map: one mesh for a gear model (the
micro map), one forcing period for a `ForcedSystem`. The macro map is r steps.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import _engine
from ._engine import OK, Solver
from ._forced import ForcedSystem, forced_block, forced_points
from ._model import Model

__all__ = ["System", "as_system", "parameter_setter", "with_value"]


class System(eqx.Module):
    """A prepared system: the model the integrator runs, its solver, and its time scales.

    - ``model``: the engine view of a `gj.Model`, or the `gj.ForcedSystem` itself.
    - ``solver``: the `gj.Solver` (gear models; ``None`` for a ForcedSystem).
    - ``kind``: ``"gear"`` or ``"forced"``; ``r``: steps per combination cycle (1 for a
      ForcedSystem).
    """

    model: object
    solver: object
    kind: str = eqx.field(static=True)
    r: int = eqx.field(static=True)

    # -- time scales -----------------------------------------------------------------
    @property
    def step_time(self):
        """Length of one step: T = 2π/Ω in τ (gear), the forcing period in t (forced)."""
        return self.model.T if self.kind == "gear" else self.model.period

    @property
    def dim(self):
        """State dimension: 2 for a gear model; ``None`` (taken from the states) otherwise."""
        return 2 if self.kind == "gear" else None

    @property
    def has_contact(self) -> bool:
        """Whether contact fractions and impacts are defined (gear models only)."""
        return self.kind == "gear"

    @property
    def time_unit(self) -> str:
        return "tau" if self.kind == "gear" else "t"

    def section_step(self, scale: str) -> int:
        """Steps per section step: 1 on Σ_μ, r on Σ_M."""
        return 1 if scale == "micro" else self.r

    # -- states ------------------------------------------------------------------------
    def check_state(self, y0, allow_batch: bool = True):
        """The state(s) as a float array, (d,) or (B, d); a ValueError naming y0 otherwise."""
        if self.kind == "gear":
            return _engine._check_state(y0, allow_batch)
        y0 = jnp.asarray(y0, dtype=jnp.result_type(float))
        if y0.ndim not in ((1, 2) if allow_batch else (1,)):
            raise ValueError(f"y0 must be a state (d,) or a batch (B, d); got shape {y0.shape}")
        return _engine._finite_single(y0)

    # -- the map -------------------------------------------------------------------------
    def block(self, y, k0, n):
        """n steps from step index k0 for a batch of states (B, d) (or one state (d,)):
        (y_n, status). ``n`` may be traced for a gear model (one compilation for every n).
        A failed trajectory is NaN from its failure on and flagged in status."""
        y1, st, _, _ = self.block_stats(y, k0, n)
        return y1, st

    def block_stats(self, y, k0, n):
        """`block` plus contact fractions (…, 3) and impacts (…) over the n steps (NaN and
        0 for a system without contact states)."""
        if self.kind == "gear":
            it = _engine._iterate(self.model, y, k0, _engine._n_arg(n, True, self.solver),
                                  True, self.solver)
            return it.y, it.status, it.contact, it.impacts
        single = y.ndim == 1
        yb = y[None] if single else y
        y1, st = forced_block(self.model, yb, k0, n)
        contact = jnp.full(yb.shape[:1] + (3,), jnp.nan, yb.dtype)
        impacts = jnp.zeros(yb.shape[:1], int)
        if single:
            return y1[0], st[0], contact[0], impacts[0]
        return y1, st, contact, impacts

    def section_points(self, y, first, n_keep: int, step: int):
        """The states at the start of steps first, first + step, …, (n_keep of them) from
        ``y`` (the state at step ``first``): (points (…, n_keep, d), status, contact (…, 3),
        impacts per step (…)). Non-finite starting states are replaced by 0 (their status
        is already failed)."""
        y = jnp.where(jnp.isfinite(y), y, 0.0)
        if self.kind == "gear":
            if step == 1:
                it = _engine._iterate(self.model, y, jnp.asarray(first), n_keep, False, self.solver)
                pts = jnp.concatenate([y[..., None, :], it.y[..., :-1, :]], axis=-2)
                return (pts, it.status, jnp.mean(it.contact, axis=-2),
                        jnp.mean(it.impacts, axis=-1))
            return _macro_points(self.model, y, jnp.asarray(first), n_keep, step, self.solver)
        if step != 1:
            raise ValueError(f"a ForcedSystem has r = 1: one step per section step, got {step}")
        single = y.ndim == 1
        yb = y[None] if single else y
        pts, st = forced_points(self.model, yb, jnp.asarray(first), n_keep)
        contact = jnp.full(yb.shape[:1] + (3,), jnp.nan, yb.dtype)
        impacts = jnp.full(yb.shape[:1], jnp.nan, yb.dtype)
        if single:
            return pts[0], st[0], contact[0], impacts[0]
        return pts, st, contact, impacts

    def swing(self, y, k0, n: int, spm: int = 32):
        """Half the peak-to-peak of the first state component over ``n`` steps from step
        ``k0``, sampled ``spm`` times per step, for states (B, d) -> (B,): the DTE amplitude
        (units of b) of a gear model, exact switch. A `ForcedSystem` is sampled by its own
        period map over sub-periods of period/spm (its field is explicit in t). NaN for a
        trajectory that fails."""
        if self.kind == "gear":
            return _gear_swing(self.model, y, jnp.asarray(k0), int(n), int(spm), self.solver)
        sub = eqx.tree_at(lambda s: s.period, self.model, self.model.period / spm)
        pts, st = forced_points(sub, y, jnp.asarray(k0) * spm, int(n) * spm)
        x = jnp.where((st == OK)[:, None], pts[..., 0], jnp.nan)
        return 0.5 * (jnp.max(x, axis=-1) - jnp.min(x, axis=-1))


@eqx.filter_jit
def _macro_points(model, y0, start, n_keep, r, solver):

    def cycle(carry, j):
        y, status, acc, imp = carry
        it = _engine._iterate(model, y, start + j * r, _engine._n_arg(r, True, solver), True, solver)
        st = jnp.where(status == OK, it.status, status)
        return (it.y, st, acc + it.contact, imp + it.impacts), y  # the state at the cycle start

    bs = y0.shape[:-1]
    carry0 = (y0, jnp.full(bs, OK), jnp.zeros(bs + (3,), y0.dtype), jnp.zeros(bs, int))
    (_, status, acc, imp), pts = lax.scan(cycle, carry0, jnp.arange(n_keep))
    pts = jnp.moveaxis(pts, 0, len(bs))
    return pts, status, acc / n_keep, imp / (n_keep * r)


@eqx.filter_jit
def _gear_swing(model, y, k0, n, spm, solver):
    sub = spm * max(1, -(-solver.substeps // spm))
    solver = dataclasses.replace(solver, substeps=sub)
    tab = _engine._tables(model, sub)
    ys = jax.vmap(lambda y0: _engine._dense(tab, model, y0, k0, n, spm, solver)[0])(y)
    x = ys[..., 0].reshape(y.shape[0], -1)
    return 0.5 * (jnp.max(x, axis=-1) - jnp.min(x, axis=-1))


def as_system(system, solver: Solver | None = None) -> System:
    """Wrap a `gj.Model`, a `gj.GearPair` (its nondimensional model) or a `gj.ForcedSystem`
    (or pass a `System` through).

    A gear model is prepared for the engine once (weak types stripped, substeps chosen
    from Ω when ``solver.substeps`` is None). Anything else is refused with a TypeError
    naming the argument and what is allowed."""
    from ._gearpair import GearPair

    if isinstance(system, System):
        return system
    if isinstance(system, GearPair):
        system = system.nondim()
    if isinstance(system, Model):
        model, solver = _engine._resolve(system, solver)
        return System(model=model, solver=solver, kind="gear", r=int(system.r))
    if isinstance(system, ForcedSystem):
        return System(model=system, solver=None, kind="forced", r=1)
    raise TypeError("system must be a gj.Model (use GearPair.nondim()) or a gj.ForcedSystem, got "
                    f"{type(system).__name__}")


@dataclasses.dataclass(frozen=True)
class _Setter:
    """Sets one parameter inside a traced computation: ``setter(system, p)``. A value
    object (equal setters hash equal), so jitted functions that take it as a static argument
    compile once per parameter, not once per call."""

    kind: str  # "scalar", "harmonic" (field[index]) or "args" (a ForcedSystem's args key)
    field: str
    index: int = -1

    def __call__(self, m, p):
        if self.kind == "scalar":
            return eqx.tree_at(lambda m: getattr(m, self.field), m, p)
        if self.kind == "harmonic":
            return eqx.tree_at(lambda m: getattr(m, self.field), m,
                               getattr(m, self.field).at[self.index].set(p))
        return eqx.tree_at(lambda s: s.args[self.field], m, p)


def parameter_setter(system, name):
    """(system with the parameter present, traceable setter (system, p) -> system, p0), for
    analyses that trace the parameter (continuation): ``name`` is a nondimensional scalar
    or harmonic of a `gj.Model` (a `gj.GearPair` is taken as its model), or a key of a
    `gj.ForcedSystem`'s args."""
    from ._bifurcation import _MODEL_HARMONICS, _MODEL_SCALARS, _split, with_parameter
    from ._gearpair import GearPair

    if isinstance(system, GearPair):
        system = system.nondim()
    if isinstance(system, Model):
        h, n = _split(name)
        if name in _MODEL_SCALARS:
            return system, _Setter("scalar", name), float(getattr(system, name))
        if n is not None and h in _MODEL_HARMONICS:
            arr = np.asarray(getattr(system, h))
            p0 = float(arr[n - 1]) if n <= arr.size else 0.0
            system = with_parameter(system, name, p0)  # pads the harmonics to length n
            return system, _Setter("harmonic", h, n - 1), p0
        raise ValueError(f"param {name!r}: continuation of a gj.Model takes one of "
                         f"{list(_MODEL_SCALARS)} or a harmonic such as 'kappa1', 'e1'")
    if isinstance(system, ForcedSystem):
        if not isinstance(system.args, dict) or name not in system.args:
            keys = list(system.args) if isinstance(system.args, dict) else []
            raise ValueError(f"param {name!r}: a ForcedSystem's parameter must be a key of its "
                             f"args dict; got keys {keys}")
        return system, _Setter("args", name), float(system.args[name])
    raise TypeError(f"system must be a gj.Model, gj.GearPair or gj.ForcedSystem, got "
                    f"{type(system).__name__}")


def with_value(system, name: str, value: float):
    """``system`` with parameter ``name`` set to ``value``: the names of `gj.bifurcation` for
    a `gj.Model` or `gj.GearPair` (the result is the nondimensional model), a key of the
    args dict for a `gj.ForcedSystem`."""
    from ._bifurcation import with_parameter

    if isinstance(system, ForcedSystem):
        parameter_setter(system, name)  # checks the key
        return eqx.tree_at(lambda s: s.args[name], system, jnp.asarray(float(value)))
    if isinstance(system, System):
        raise TypeError("with_value needs the user's system (gj.Model, gj.GearPair or "
                        "gj.ForcedSystem), not a prepared System")
    return with_parameter(system, name, value)


# ---------------------------------------------------------------------------------------
# Several parameter values in one engine call
# ---------------------------------------------------------------------------------------
def stack_systems(systems):
    """Group prepared gear systems (one per parameter value) that can share one engine call:
    the same structure (Zp, Zg, harmonic lengths) and the same solver (so the same substeps
    per mesh). Returns ``[(indices, stacked System), …]`` in order of first appearance; the
    stacked System's model leaves carry a leading axis over its values."""
    groups = {}
    for i, s in enumerate(systems):
        if s.kind != "gear":
            raise TypeError("stack_systems takes gear systems (gj.Model); got a ForcedSystem")
        dyn, static = eqx.partition(s.model, eqx.is_array)
        key = (jax.tree_util.tree_structure(dyn), static, s.solver,
               tuple(np.shape(x) for x in jax.tree_util.tree_leaves(dyn)))
        groups.setdefault(key, []).append(i)
    out = []
    for idx in groups.values():
        models = [systems[i].model for i in idx]
        # numpy, not jnp.stack: one stack of hundreds of arrays is a compilation of its own
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])),
                                         *models)
        out.append((idx, System(model=stacked, solver=systems[idx[0]].solver, kind="gear",
                                r=systems[idx[0]].r)))
    return out


def take(stacked: System, sel) -> System:
    """The stacked System restricted (or padded, by repeating) to the values ``sel``."""
    sel = np.asarray(sel, dtype=int)
    return System(model=jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[sel]), stacked.model),
                  solver=stacked.solver, kind=stacked.kind, r=stacked.r)


def sections_stacked(stacked: System, y0, n_transient: int, n_keep: int, start: int = 0,
                     max_substeps: int | None = None):
    """Σ_μ points for every value of a stacked gear System (see `stack_systems`) from the
    same states y0 (B, 2): one engine call for all values × states (the batch path under a
    vmap over the values), the numbers of `gj.poincare` value by value with that solver (to
    rounding: another compiled program). Returns numpy arrays (points (P, B, n_keep, 2), NaN
    after a failure; status (P, B); contact (P, B, 3); impacts (P, B)).

    The substep count is an argument of the compiled program, not part of it: the tables
    (built value by value, the same numbers however many values share the call) are padded
    to ``max_substeps`` (default the stacked solver's), so every group of a wide parameter
    range, whatever its substeps, runs in one compiled program; a value's numbers do not
    depend on the padding."""
    solver = stacked.solver
    if solver.switch != "exact":
        raise ValueError("sections_stacked runs the exact switch; got Solver(switch="
                         f"{solver.switch!r})")
    n_sub = int(solver.substeps)
    n_max = n_sub if max_substeps is None else int(max_substeps)
    if n_max < n_sub:
        raise ValueError(f"max_substeps={n_max} is below the solver's substeps {n_sub}")
    tabs = _stacked_tables(stacked.model, n_sub)
    if n_max > n_sub:
        pad = lambda a: jnp.pad(a, [(0, 0), (0, n_max - n_sub)] + [(0, 0)] * (a.ndim - 2))  # noqa: E731
        tabs = tabs._replace(**{f: pad(getattr(tabs, f)) for f in ("rows", "end", "ecoef", "bern", "ebern")})
    out = _stacked_sections(stacked.model, tabs, jnp.asarray(y0), jnp.asarray(start),
                            jnp.asarray(int(n_transient)), int(n_keep), jnp.asarray(n_sub),
                            dataclasses.replace(solver, substeps=None))
    pts, st, contact, impacts = (np.asarray(a) for a in out)
    failed = st != OK
    if np.any(failed):
        pts = np.where(failed[..., None, None], np.nan, pts)
    return pts, st, contact, impacts


@eqx.filter_jit
def _stacked_tables(models, n_sub):
    # value by value (lax.map, not vmap): the same numbers however many values share the
    # call (a batched matrix product rounds by its batch size)
    return lax.map(lambda m: _engine._tables(m, n_sub), models)


@eqx.filter_jit
def _stacked_sections(models, tabs, y0, start, n_transient, n_keep, n_sub, solver):
    def run(models, tabs, y0, start, n_transient, n_sub):
        def one(model, tab):
            pts, st, contact, impacts = _engine._window(model, y0, start, n_transient, n_keep,
                                                        solver, tab, n_sub)
            return pts, st, jnp.mean(contact, axis=-2), jnp.mean(impacts, axis=-1)

        return jax.vmap(one)(models, tabs)

    # several devices: the values are spread over them
    return _engine.sharded(run, (models, tabs), (y0, start, n_transient, n_sub))
