"""The gear pair as a system: the engine's exact mesh-to-mesh map behind `AbstractSystem`.

`GearSystem` holds the engine view of a `gj.Model` (weak types stripped, substeps chosen)
and its `gj.Solver`; `as_system` makes one from a `gj.Model` or a `gj.GearPair` (its
nondimensional model) through the registration at the end of this module. The module also
owns the gear parameter naming (nondimensional names for a Model, SI names for a
GearPair) and the several-values-per-engine-call path of the bifurcation diagram.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._core import engine as _engine
from .._core.engine import OK, Solver
from .._core.gearpair import GearPair
from .._core.model import Model
from .._core.phase import phase_run
from .base import Family, Setter, register
from .capabilities import (
    GEAR_MESH,
    AbstractClearances,
    AbstractDenseOutput,
    AbstractDeviceStepper,
    AbstractMeshing,
    AbstractObservable,
    AbstractSolved,
    AbstractValueBatching,
    AbstractVariableSpeed,
)

__all__ = ["GearSystem", "parameter_names", "with_parameter", "stack_systems", "take",
           "sections_stacked"]


class GearSystem(AbstractClearances, AbstractObservable, AbstractValueBatching,
                 AbstractSolved, AbstractDeviceStepper, AbstractDenseOutput,
                 AbstractVariableSpeed, AbstractMeshing):
    """A prepared gear model: the engine's model, its solver and its combination period.

    - ``model``: the engine view of a `gj.Model`; ``solver``: its `gj.Solver`.
    - the step is one mesh (T = 2π/Ω in τ), the state (x̄, x̄') in units of b and b per
      unit τ; r meshes make the combination cycle (Σ_M).
    - capabilities: one clearance, the mesh (columns forward, lost, back; the engine's
      exact time fractions and entries into contact); the observable x̄ (the DTE);
      several values per engine call; its `gj.Solver`; the engine's tables built once;
      the engine's dense trajectory within a mesh; run-ups through the mesh frequency Ω
      (the equation integrated in the mesh phase, `gearjax/_core/phase.py`); the tooth
      layout, its SI scales (b, 1/ω_n), the static error and the torque direction x̄'.
    """

    model: Model
    solver: Solver
    r_: int = eqx.field(static=True)

    @property
    def dim(self) -> int:
        return 2

    @property
    def step_time(self):
        return self.model.T

    @property
    def r(self) -> int:
        return self.r_

    @property
    def time_unit(self) -> str:
        return "tau"

    @property
    def clearances(self):
        return (GEAR_MESH,)

    @property
    def observable_name(self) -> str:
        return "x̄ = x/b (DTE over half backlash)"

    def observable(self, y):
        return y[0]

    def with_solver(self, solver) -> GearSystem:
        """This model stepping with ``solver`` (its substeps resolved for the model)."""
        model, solver = _engine.resolve(self.model, solver)
        return GearSystem(model=model, solver=solver, r_=self.r_)

    # dense output, run-ups and the tooth layout
    def dense(self, y, k0, n: int, spm: int):
        """Samples (n, spm, 2) of the engine's dense trajectory (`gj.simulate`) from one
        state y at mesh k0."""
        tr = _engine.simulate(self.model, y, int(n), samples_per_mesh=int(spm), start=k0,
                              solver=self.solver)
        return jnp.stack([tr.x, tr.v], -1).reshape(int(n), int(spm), 2)

    @property
    def speed(self) -> float:
        return float(self.model.Omega)

    def with_speed(self, value) -> GearSystem:
        """The pair at the mesh frequency Ω = value, the substeps chosen again for it (the
        solver's other settings kept)."""
        model, solver = _engine.resolve(self.model.replace(Omega=float(value)),
                                        dataclasses.replace(self.solver, substeps=None))
        return GearSystem(model=model, solver=solver, r_=self.r_)

    def speed_run(self, omega_fn, n: int, y0, k0: int, spm: int, rtol: float, atol: float):
        """The gear equation integrated in the mesh phase (`gearjax._core.phase`): samples
        (x̄, x̄'), τ, the mesh's column (0 forward, 1 lost, 2 back) and the located entries
        into back-side contact."""
        ys, u, imp = phase_run(self.model, omega_fn, int(n), y0, int(k0), int(spm), rtol, atol)
        sides = np.where(u < -1, 2, np.where(np.abs(u) < 1, 1, 0))[..., None]
        return ys[..., :2], ys[..., 2], sides, imp[:, None]

    @property
    def teeth(self) -> tuple[int, int]:
        return int(self.model.Zp), int(self.model.Zg)

    @property
    def length_scale(self) -> float:
        """b [m] (half the backlash; 1 for a model built without SI scales)."""
        return float(self.model.b)

    @property
    def time_scale(self) -> float:
        """1/ω_n [s]."""
        return float(1.0 / self.model.omega_n)

    def static_error(self, psi):
        """e at mesh phase ψ (units of b)."""
        return self.model.te(psi / self.model.Omega)

    @property
    def torque_direction(self):
        """x̄' (a torque impulse changes the velocity only, MODEL.md §7)."""
        return np.array([0.0, 1.0])

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("x", "v")

    @property
    def state_units(self) -> tuple[str, ...]:
        return ("x/b (DTE over half backlash)", "dx/dτ / b (τ = ω_n t)")

    @property
    def state_labels(self) -> tuple[str, ...]:
        return ("x̄ = x/b", "x̄' = (dx/dτ)/b")

    @property
    def step_name(self) -> str:
        return "mesh"

    @property
    def bound(self) -> float:
        return float(self.solver.bound)

    def describe(self) -> dict:
        return {**super().describe(), "system": "gear"}

    def default_state(self):
        """The static deflection + 1, at rest."""
        return np.array([float(self.model.Fm) + 1.0, 0.0])

    def random_states(self, n: int, rng_seed: int = 0):
        """Uniform in x̄ ∈ [x̄0 − 3, x̄0 + 3], x̄' ∈ [−2, 2] around the static deflection x̄0."""
        rng = np.random.default_rng(rng_seed)
        x0 = float(self.model.Fm) + 1.0
        return np.stack([rng.uniform(x0 - 3.0, x0 + 3.0, int(n)),
                         rng.uniform(-2.0, 2.0, int(n))], 1)

    def check_state(self, y0, allow_batch: bool = True):
        return _engine.check_state(y0, allow_batch)

    def step(self, y, k):
        y1, st, _, _ = self._stats(y[None], k, 1)
        return y1[0], st[0]

    def block(self, y, k0, n):
        """n meshes for a batch of states (B, 2) (or one state (2,)): the engine's batch
        path (``n`` may be traced: one compilation for every n)."""
        y1, st, _, _ = self._stats(y, k0, n)
        return y1, st

    def contact_block(self, y, k0, n, spm: int = 16):
        """n meshes of states (B, 2): the engine's exact contact time fractions (B, 1, 3)
        and entries into contact (B, 1) (``spm`` unused: nothing is sampled)."""
        y1, st, c, imp = self._stats(y, k0, n)
        return y1, st, c[..., None, :], imp[..., None]

    def _stats(self, y, k0, n):
        it = _engine.iterate_jit(self.model, y, k0, _engine.mesh_count(n, True, self.solver),
                                 True, self.solver)
        return it.y, it.status, it.contact, it.impacts

    def stepper(self):
        """The engine's coefficient tables once, then the engine's batch path with them
        (the numbers of ``block_stats``); the smoothed switch: the default."""
        if self.solver.switch != "exact":
            return None, lambda _, y, k, n: self._stats(y, k, n)
        model, solver = self.model, self.solver
        assert solver.substeps is not None  # a prepared system's solver has them (resolve)
        tab = _engine.tables(model, solver.substeps)

        def fn(tab, y, k, n):
            it = _engine.iterate_impl(model, y, k, n, True, solver, tab=tab)
            return it.y, it.status, it.contact, it.impacts

        return tab, fn

    def section_points(self, y, first, n_keep: int, step: int):
        pts, st, _, _ = self.contact_points(y, first, n_keep, step)
        return pts, st

    def contact_points(self, y, first, n_keep: int, step: int):
        """The engine's one pass: points, status, contact fractions (…, 3) and entries
        into contact per mesh (…)."""
        y = jnp.where(jnp.isfinite(y), y, 0.0)
        if step == 1:
            it = _engine.iterate_jit(self.model, y, jnp.asarray(first), n_keep, False, self.solver)
            pts = jnp.concatenate([y[..., None, :], it.y[..., :-1, :]], axis=-2)
            return (pts, it.status, jnp.mean(it.contact, axis=-2),
                    jnp.mean(it.impacts, axis=-1))
        return _macro_points(self.model, y, jnp.asarray(first), n_keep, step, self.solver)

    def swing(self, y, k0, n: int, spm: int = 32):
        """Half the DTE's peak-to-peak over n meshes, sampled spm times per mesh (exact
        switch), units of b."""
        return _gear_swing(self.model, y, jnp.asarray(k0), int(n), int(spm), self.solver)

    def step_extremes(self, y, k, spm: int = 32):
        """The DTE's largest and smallest value over one mesh from each state at its own
        mesh ``k``, sampled spm times per mesh (exact switch), units of b."""
        return _gear_extremes(self.model, y, jnp.asarray(k), int(spm), self.solver)

    # several values per engine call: grouped by structure and substeps (`stack_systems`),
    # the tables padded to the range's largest substep count (one compiled program)
    prewarm_after: ClassVar[str | None] = "_stacked_sections"

    @staticmethod
    def plan_values(systems):
        groups = [idx for idx, _ in stack_systems(systems)]
        exact = [s.solver.substeps for s in systems if s.solver.switch == "exact"]
        return groups, (max(exact) if exact else None)

    @staticmethod
    def sections_of_values(systems, size, shared, y0, n_transient: int, n_keep: int):
        if systems[0].solver.switch != "exact":  # the smoothed switch: value by value
            return None
        padded = list(systems) + [systems[-1]] * (size - len(systems))
        [(_, stacked)] = stack_systems(padded)
        pts, st, contact, impacts = sections_stacked(stacked, y0, n_transient, n_keep,
                                                     max_substeps=shared)
        n = len(systems)
        return pts[:n], st[:n], contact[:n], impacts[:n]

    # parameters: the nondimensional names of the engine's model (`GearNaming`)
    def parameter_names(self) -> list[str]:
        return GearNaming(self.model).parameter_names()

    def check_parameter(self, name):
        GearNaming(self.model).check_parameter(name)

    def parameter(self, name: str) -> float:
        return GearNaming(self.model).parameter(name)

    def parameter_unit(self, name: str) -> str:
        """Units of the nondimensional names (MODEL.md §2)."""
        return GearNaming(self.model).parameter_unit(name)

    def with_parameter(self, name: str, value) -> GearSystem:
        return _prepare(with_parameter(self.model, name, value), self.solver)

    def parameter_setter(self, name: str):
        return _model_setter(self.model, name)


@dataclasses.dataclass(frozen=True)
class GearNaming:
    """The parameters of a `gj.Model` (nondimensional names) or a `gj.GearPair` (SI
    names), with the members of a system's parameter mechanism (`AbstractSystem`'s):
    the one way every analysis reaches a gear parameter. ``with_parameter`` gives the
    nondimensional `gj.Model`."""

    obj: Model | GearPair

    def parameter_names(self) -> list[str]:
        return parameter_names(self.obj)

    def check_parameter(self, name):
        _check_param(self.obj, name)

    def parameter(self, name: str) -> float:
        _check_param(self.obj, name)
        h, n = _split(name)
        if name == "pitch_scale":
            return 1.0
        if n is None:
            return float(getattr(self.obj, name))
        field = h if isinstance(self.obj, Model) else _PAIR_HARMONICS[h][0]
        arr = np.asarray(getattr(self.obj, field))
        return float(arr[n - 1]) if n <= arr.size else 0.0

    def parameter_unit(self, name: str) -> str:
        _check_param(self.obj, name)
        h, n = _split(name)
        units = _MODEL_UNITS if isinstance(self.obj, Model) else _PAIR_UNITS
        return units.get(h if n is not None else name, "")

    def with_parameter(self, name: str, value) -> Model:
        return with_parameter(self.obj, name, value)

    def parameter_setter(self, name: str):
        return _model_setter(self.obj, name)


_MODEL_SCALARS = ("Omega", "zeta", "Fm")
_MODEL_HARMONICS = {"kappa": "phi", "phi": "kappa", "e": "psi", "psi": "e", "f": "chi", "chi": "f"}
# the scalar parameters of a GearPair (`with_parameter`'s names that need no harmonic index)
PAIR_SCALARS = ("omega_m", "Fm", "zeta", "backlash", "k0", "m_eq")
_PAIR_HARMONICS = {"kappa": ("stiffness_harmonics", "stiffness_phases"),
                   "phi": ("stiffness_phases", "stiffness_harmonics"),
                   "e": ("te_harmonics", "te_phases"), "psi": ("te_phases", "te_harmonics"),
                   "f": ("force_harmonics", "force_phases"),
                   "chi": ("force_phases", "force_harmonics")}


def parameter_names(system) -> list[str]:
    """The parameter names `bifurcation` and `sweep` accept for ``system``: nondimensional
    names for a `gj.Model` (``Omega``, ``zeta``, ``Fm``, ``kappa1``, ``phi1``, ``e1``, …),
    SI names for a `gj.GearPair` (``omega_m`` [rad/s], ``Fm`` [N], ``zeta``, ``backlash``
    [m], ``k0``, ``m_eq``, ``kappa1``, ``e1`` [m], …), and ``pitch_scale`` (a factor on all
    pitch deviations) for both. Harmonic names take an index n ≥ 1."""
    base = list(_MODEL_SCALARS) if isinstance(system, Model) else list(PAIR_SCALARS)
    return base + [f"{h}<n>" for h in _MODEL_HARMONICS] + ["pitch_scale"]


def _split(name):
    for h in _MODEL_HARMONICS:
        if name.startswith(h) and name[len(h):].isdigit() and int(name[len(h):]) >= 1:
            return h, int(name[len(h):])
    return name, None


def _check_param(system, name):
    if not isinstance(system, (Model, GearPair)):
        raise TypeError(f"system must be a gj.Model or a gj.GearPair, got {type(system).__name__}")
    if not isinstance(name, str):
        raise ValueError(f"param must be a string naming a field, got {name!r}")
    h, n = _split(name)
    scalars = _MODEL_SCALARS if isinstance(system, Model) else PAIR_SCALARS
    if name in scalars or name == "pitch_scale" or n is not None:
        return
    hint = ""
    if isinstance(system, Model) and name in PAIR_SCALARS:
        hint = " (an SI name: pass the gj.GearPair, or use the nondimensional name)"
    if isinstance(system, GearPair) and name in ("Omega",):
        hint = " (nondimensional: pass pair.nondim(), or sweep 'omega_m' in rad/s)"
    raise ValueError(f"unknown param {name!r} for a {type(system).__name__}{hint}; allowed: "
                     f"{parameter_names(system)}")


def _padded(arr, n):
    arr = np.array(arr, dtype=float)  # a writable copy (JAX arrays are read-only views)
    return arr if len(arr) >= n else np.concatenate([arr, np.zeros(n - len(arr))])


def with_parameter(system, name: str, value: float) -> Model:
    """The nondimensional model of ``system`` with parameter ``name`` set to ``value``."""
    _check_param(system, name)
    value = float(value)
    h, n = _split(name)
    if isinstance(system, Model):
        if name == "pitch_scale":
            return system.replace(delta_p=np.asarray(system.delta_p) * value,
                                  delta_g=np.asarray(system.delta_g) * value)
        if n is None:
            return system.replace(**{name: value})
        other = _MODEL_HARMONICS[h]
        a = _padded(getattr(system, h), n)
        b = _padded(getattr(system, other), len(a))
        a[n - 1] = value
        return system.replace(**{h: a, other: b})
    if name == "pitch_scale":
        return system.replace(delta_p=system.delta_p * value,
                              delta_g=system.delta_g * value).nondim()
    if n is None:
        return system.replace(**{name: value}).nondim()
    field, other = _PAIR_HARMONICS[h]
    a = _padded(getattr(system, field), n)
    b = _padded(getattr(system, other), len(a))
    a[n - 1] = value
    return system.replace(**{field: a, other: b}).nondim()


@eqx.filter_jit
def _macro_points(model, y0, start, n_keep, r, solver):

    def cycle(carry, j):
        y, status, acc, imp = carry
        it = _engine.iterate_jit(model, y, start + j * r, _engine.mesh_count(r, True, solver),
                                 True, solver)
        st = jnp.where(status == OK, it.status, status)
        return (it.y, st, acc + it.contact, imp + it.impacts), y  # the state at the cycle start

    bs = y0.shape[:-1]
    carry0 = (y0, jnp.full(bs, OK), jnp.zeros(bs + (3,), y0.dtype), jnp.zeros(bs, int))
    (_, status, acc, imp), pts = lax.scan(cycle, carry0, jnp.arange(n_keep))
    pts = jnp.moveaxis(pts, 0, len(bs))
    return pts, status, acc / n_keep, imp / (n_keep * r)


@eqx.filter_jit
def _gear_extremes(model, y, k, spm, solver):
    sub = spm * max(1, -(-solver.substeps // spm))
    solver = dataclasses.replace(solver, substeps=sub)
    tab = _engine.tables(model, sub)
    ys = jax.vmap(lambda y0, k0: _engine.dense(tab, model, y0, k0, 1, spm, solver)[0])(y, k)
    x = ys[..., 0].reshape(y.shape[0], -1)
    return jnp.max(x, axis=-1), jnp.min(x, axis=-1)


@eqx.filter_jit
def _gear_swing(model, y, k0, n, spm, solver):
    sub = spm * max(1, -(-solver.substeps // spm))
    solver = dataclasses.replace(solver, substeps=sub)
    tab = _engine.tables(model, sub)
    ys = jax.vmap(lambda y0: _engine.dense(tab, model, y0, k0, n, spm, solver)[0])(y)
    x = ys[..., 0].reshape(y.shape[0], -1)
    return 0.5 * (jnp.max(x, axis=-1) - jnp.min(x, axis=-1))


# ---------------------------------------------------------------------------------------
# Several parameter values in one engine call
# ---------------------------------------------------------------------------------------
def stack_systems(systems):
    """Group prepared gear systems (one per parameter value) that can share one engine call:
    the same structure (Zp, Zg, harmonic lengths) and the same solver (so the same substeps
    per mesh). Returns ``[(indices, stacked System), …]`` in order of first appearance; the
    stacked System's model leaves carry a leading axis over its values."""
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(systems):
        if not isinstance(s, GearSystem):
            raise TypeError(f"stack_systems takes gear systems (gj.Model); got {type(s).__name__}")
        dyn, static = eqx.partition(s.model, eqx.is_array)
        key = (jax.tree_util.tree_structure(dyn), static, s.solver,
               tuple(np.shape(x) for x in jax.tree_util.tree_leaves(dyn)))
        groups.setdefault(key, []).append(i)
    out = []
    for idx in groups.values():
        models = [systems[i].model for i in idx]
        # numpy, not jnp.stack: one stack of hundreds of arrays is a compilation of its own
        stacked = jax.tree_util.tree_map(
            lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])), *models)
        out.append((idx, GearSystem(model=stacked, solver=systems[idx[0]].solver,
                                    r_=systems[idx[0]].r)))
    return out


def take(stacked: GearSystem, sel) -> GearSystem:
    """The stacked System restricted (or padded, by repeating) to the values ``sel``."""
    sel = np.asarray(sel, dtype=int)
    return GearSystem(model=jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[sel]),
                                                   stacked.model),
                      solver=stacked.solver, r_=stacked.r)


def sections_stacked(stacked: GearSystem, y0, n_transient: int, n_keep: int, start: int = 0,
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
    if solver.substeps is None:
        raise ValueError("sections_stacked needs the solver's substeps (a prepared system has "
                         "them)")
    n_sub = int(solver.substeps)
    n_max = n_sub if max_substeps is None else int(max_substeps)
    if n_max < n_sub:
        raise ValueError(f"max_substeps={n_max} is below the solver's substeps {n_sub}")
    tabs = _stacked_tables(stacked.model, n_sub)
    if n_max > n_sub:
        pad = lambda a: jnp.pad(a, [(0, 0), (0, n_max - n_sub)] + [(0, 0)] * (a.ndim - 2))  # noqa: E731
        tabs = tabs._replace(**{f: pad(getattr(tabs, f))
                                for f in ("rows", "end", "ecoef", "bern", "ebern")})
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
    return lax.map(lambda m: _engine.tables(m, n_sub), models)


@eqx.filter_jit
def _stacked_sections(models, tabs, y0, start, n_transient, n_keep, n_sub, solver):
    def run(models, tabs, y0, start, n_transient, n_sub):
        def one(model, tab):
            pts, st, contact, impacts = _engine.window(model, y0, start, n_transient, n_keep,
                                                       solver, tab, n_sub)
            return pts, st, jnp.mean(contact, axis=-2), jnp.mean(impacts, axis=-1)

        return jax.vmap(one)(models, tabs)

    # several devices: the values are spread over them
    return _engine.sharded(run, (models, tabs), (y0, start, n_transient, n_sub))


#: units of the nondimensional gear parameters (MODEL.md §2), and of a GearPair's SI ones
_MODEL_UNITS = {"Omega": "ω_m/ω_n", "zeta": "", "Fm": "k0·b", "kappa": "k0", "phi": "rad",
                "e": "b", "psi": "rad", "f": "k0·b", "chi": "rad", "pitch_scale": ""}
_PAIR_UNITS = {"omega_m": "rad/s", "Fm": "N", "zeta": "", "backlash": "m", "k0": "N/m",
               "m_eq": "kg", "kappa": "k0", "phi": "rad", "e": "m", "psi": "rad", "f": "N",
               "chi": "rad", "pitch_scale": ""}


def _model_setter(system, name):
    """(model with the parameter present, traceable setter, p0) for a nondimensional name."""
    if isinstance(system, GearPair):
        system = system.nondim()
    h, n = _split(name)
    if name in _MODEL_SCALARS:
        return system, Setter((name,)), float(getattr(system, name))
    if n is not None and h in _MODEL_HARMONICS:
        arr = np.asarray(getattr(system, h))
        p0 = float(arr[n - 1]) if n <= arr.size else 0.0
        system = with_parameter(system, name, p0)  # pads the harmonics to length n
        return system, Setter((h, n - 1)), p0
    raise ValueError(f"param {name!r}: continuation of a gj.Model takes one of "
                     f"{list(_MODEL_SCALARS)} or a harmonic such as 'kappa1', 'e1'")


def _prepare(system, solver=None) -> GearSystem:
    if isinstance(system, GearPair):
        system = system.nondim()
    model, solver = _engine.resolve(system, solver)
    return GearSystem(model=model, solver=solver, r_=int(system.r))


def _common_solver(models, solver):
    """One solver for all the models: substeps for the most demanding of them."""
    solver = Solver() if solver is None else solver
    if solver.switch == "exact" and solver.substeps is None:
        solver = dataclasses.replace(solver, substeps=max(_engine.auto_substeps(m) for m in models))
    return solver


_GEAR = Family(prepare=_prepare, naming=GearNaming, solver=_common_solver)
register(Model, _GEAR)
register(GearPair, _GEAR)
