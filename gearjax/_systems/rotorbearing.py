"""The geared rotor–bearing pair as a system: the clearance engine behind `AbstractSystem`.

`RotorBearingSystem` holds a nondimensional `gj.RotorBearing` (MODEL.md §8.1) and its
`gj.Solver`; `as_system` makes one from a `gj.RotorBearing` or an SI `gj.RotorBearingPair`
through the registration at the end of this module, which also names the pair's
parameters (a `gj.RotorBearing`: the mesh's nondimensional names of `gj.Model` and the
bearings' μ, γ, ζ, β; a `gj.RotorBearingPair`: the SI names of `gj.GearPair` and the
bearings' fields, ``pinion_bearing.stiffness``, …).
Every analysis reaches it through the seam: the step is one mesh of the exact clearance
engine (`gearjax/_core/clearance.py`), the clearances are the mesh and each bearing with
play, the observable is the DTE x̄.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core import clearance as _cl
from .._core.bearings import RotorBearingPair
from .._core.engine import Solver
from .._core.rotorbearing import BEARING_FIELDS, RotorBearing
from .base import Family, Setter, register
from .capabilities import (
    GEAR_MESH,
    AbstractClearances,
    AbstractDenseOutput,
    AbstractMeshing,
    AbstractObservable,
    AbstractSolved,
    AbstractVariableSpeed,
    Clearance,
)
from .gear import GearNaming

__all__ = ["RotorBearingSystem", "RotorBearingNaming", "RotorBearingPairNaming",
           "BEARING_CLEARANCES"]

#: the bearings' clearances: closed on the plus side (ȳ > β), free, closed on the minus side
BEARING_CLEARANCES = (Clearance("bearing_p", ("closed_plus", "free", "closed_minus")),
                      Clearance("bearing_g", ("closed_plus", "free", "closed_minus")))
_NAMES = ("x", "yp", "yg", "v", "vp", "vg")


class RotorBearingSystem(AbstractClearances, AbstractObservable, AbstractSolved,
                         AbstractDenseOutput, AbstractMeshing, AbstractVariableSpeed):
    """A prepared rotor–bearing pair: the nondimensional pair, its solver, its period.

    - the step is one mesh (T = 2π/Ω in τ); the state (x̄, ȳ_p, ȳ_g, x̄', ȳ_p', ȳ_g') in
      units of b and b per unit τ; r meshes make the combination cycle (Σ_M).
    - capabilities: clearances (the mesh, columns forward/lost/back, and each bearing with
      play, columns closed_plus/free/closed_minus: the engine's exact time fractions and
      entries into contact); the observable x̄ (the DTE); its `gj.Solver`; the engine's
      states within a mesh; the tooth layout with its SI scales and the torque direction
      (a torque impulse changes x̄' alone); run-ups through the mesh frequency Ω (the
      equations integrated in the mesh phase, every switch located,
      `gearjax/_core/phase_form.py`).
    """

    rb: RotorBearing
    solver: Solver
    r_: int = eqx.field(static=True)
    switching: tuple = eqx.field(static=True)

    # -- the core contract ---------------------------------------------------------------
    @property
    def dim(self) -> int:
        return 6

    @property
    def step_time(self):
        return self.rb.mesh.T

    @property
    def r(self) -> int:
        return self.r_

    @property
    def time_unit(self) -> str:
        return "tau"

    @property
    def step_name(self) -> str:
        return "mesh"

    @property
    def bound(self) -> float:
        return float(self.solver.bound)

    @property
    def state_names(self) -> tuple[str, ...]:
        return _NAMES

    @property
    def state_units(self) -> tuple[str, ...]:
        return ("x/b (DTE over half backlash)", "y_p/b", "y_g/b", "dx/dτ / b", "dy_p/dτ / b",
                "dy_g/dτ / b")

    @property
    def state_labels(self) -> tuple[str, ...]:
        return ("x̄ = x/b", "ȳ_p = y_p/b", "ȳ_g = y_g/b", "x̄'", "ȳ_p'", "ȳ_g'")

    def describe(self) -> dict:
        return {**super().describe(), "system": "rotor_bearing", **self.rb.bearing_values()}

    def default_state(self):
        """The static equilibrium (both bearings closed, the mesh in forward contact)."""
        return np.asarray(self.rb.static_state())

    def random_states(self, n: int, rng_seed: int = 0):
        """Around the static equilibrium: x̄ ± 3, each ȳ ± (β + 1), velocities ± 2, ± 1."""
        rng = np.random.default_rng(rng_seed)
        y0 = self.default_state()
        half = np.array([3.0, float(self.rb.beta_p) + 1.0, float(self.rb.beta_g) + 1.0,
                         2.0, 1.0, 1.0])
        return y0 + rng.uniform(-1.0, 1.0, (int(n), 6)) * half

    def form(self):
        return self.rb.form(self.switching)

    def _run(self, y, k0, n, last_only=True):
        single = y.ndim == 1
        yb = y[None] if single else y
        out = _cl.iterate_jit(self.form(), yb, jnp.asarray(k0),
                       jnp.asarray(n) if last_only else int(n), last_only, self.solver)
        return tuple(a[0] for a in out) if single else out

    def step(self, y, k):
        y1, st, _, _ = self._run(y, k, 1)
        return y1, st

    def block(self, y, k0, n):
        """n meshes of a batch (B, 6) (or one state): the clearance engine's batch path
        (``n`` may be traced: one compilation for every n)."""
        y1, st, _, _ = self._run(y, k0, n)
        return y1, st

    # -- clearances: the engine's exact statistics ---------------------------------------
    @property
    def clearances(self):
        rows = (GEAR_MESH,) + BEARING_CLEARANCES
        return tuple(c for c, s in zip(rows, self.switching) if s)

    def contact_block(self, y, k0, n, spm: int = 16):
        """n meshes: the engine's exact time fractions (B, C, 3) in the columns of each
        switching clearance and its entries into contact (B, C) (``spm`` unused)."""
        y1, st, fr, imp = self._run(y, k0, n)
        sel = np.flatnonzero(self.switching)
        return y1, st, fr[..., sel, :], imp[..., sel]

    # -- the observable, states within a mesh --------------------------------------------
    @property
    def observable_name(self) -> str:
        return "x̄ = x/b (DTE over half backlash)"

    def observable(self, y):
        return y[0]

    def dense(self, y, k0, n: int, spm: int):
        """Samples (n, spm, 6) within each of n meshes from one state y at mesh k0: the
        engine's states at substep starts (substeps a multiple of spm)."""
        zs, _, _ = self._dense(jnp.asarray(y)[None], jnp.asarray(k0), int(n), int(spm))
        return zs[0].reshape(int(n), int(spm), 6)

    def _dense(self, y, k0, n, spm):
        return _dense_jit(self.form(), y, k0, n, spm, self.solver)

    def swing(self, y, k0, n: int, spm: int = 32):
        """Half the DTE's peak-to-peak over n meshes, sampled spm times per mesh, units of b."""
        zs, st, _ = self._dense(jnp.asarray(y), jnp.asarray(k0), int(n), int(spm))
        x = jnp.where((st == 0)[:, None], zs[..., 0], jnp.nan)
        return 0.5 * (jnp.max(x, axis=-1) - jnp.min(x, axis=-1))

    def step_extremes(self, y, k, spm: int = 32):
        """The DTE's largest and smallest value over one mesh from each state at its own
        mesh k (both ends included), sampled spm times, units of b."""
        zs, st, z1 = self._dense(jnp.asarray(y), jnp.asarray(k), 1, int(spm))
        x = jnp.concatenate([zs[..., 0], z1[:, None, 0]], axis=1)
        x = jnp.where((st == 0)[:, None], x, jnp.nan)
        return jnp.max(x, axis=-1), jnp.min(x, axis=-1)

    # -- run-ups: the mesh frequency varies in time -------------------------------------
    @property
    def speed(self) -> float:
        return float(self.rb.mesh.Omega)

    def with_speed(self, value) -> RotorBearingSystem:
        """The pair at the mesh frequency Ω = value, the substeps chosen again for it."""
        rb = self.rb.replace(mesh=self.rb.mesh.replace(Omega=float(value)))
        return prepare(rb, dataclasses.replace(self.solver, substeps=None), self.switching)

    def speed_run(self, omega_fn, n: int, y0, k0: int, spm: int, rtol: float, atol: float):
        """The pair's equations integrated in the mesh phase (`gearjax._core.phase_form`):
        samples (n, spm, 6), τ, each switching clearance's column (0 closed +, 1 free, 2
        closed −) and its located entries into contact per mesh."""
        from .._core.phase_form import form_phase_run

        ys, R, imp = form_phase_run(self.form(), omega_fn, int(n), y0, int(k0), int(spm),
                                    rtol, atol)
        sel = np.flatnonzero(self.switching)
        return ys[..., :6], ys[..., 6], (1 - R)[..., sel], imp[:, sel]

    # -- the solver, the tooth layout ----------------------------------------------------
    def with_solver(self, solver) -> RotorBearingSystem:
        return prepare(self.rb, solver, self.switching)

    @property
    def teeth(self) -> tuple[int, int]:
        return int(self.rb.mesh.Zp), int(self.rb.mesh.Zg)

    @property
    def length_scale(self) -> float:
        return float(self.rb.mesh.b)

    @property
    def time_scale(self) -> float:
        return float(1.0 / self.rb.mesh.omega_n)

    def static_error(self, psi):
        return self.rb.mesh.te(psi / self.rb.mesh.Omega)

    @property
    def torque_direction(self):
        """x̄' alone (a torque impulse changes the torsional velocity, MODEL.md §7)."""
        return np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])

    # -- parameters: the mesh's names and the bearings' ------------------------------------
    def parameter_names(self) -> list[str]:
        return RotorBearingNaming(self.rb).parameter_names()

    def check_parameter(self, name):
        RotorBearingNaming(self.rb).check_parameter(name)

    def parameter(self, name: str) -> float:
        return RotorBearingNaming(self.rb).parameter(name)

    def parameter_unit(self, name: str) -> str:
        return RotorBearingNaming(self.rb).parameter_unit(name)

    def with_parameter(self, name: str, value) -> RotorBearingSystem:
        new = RotorBearingNaming(self.rb).with_parameter(name, value)
        return prepare(new, dataclasses.replace(self.solver, substeps=None), self.switching)

    def parameter_setter(self, name: str):
        rb, setter, p0 = RotorBearingNaming(self.rb).parameter_setter(name)
        return (prepare(rb, self.solver, self.switching), Setter(("rb",) + setter.path), p0)


@eqx.filter_jit
def _dense_jit(form, y, k0, n, spm, solver):
    n_sub = max(int(solver.substeps), int(spm))
    if n_sub % spm:
        raise ValueError(f"spm = {spm}: samples per mesh must divide the substeps {n_sub} "
                         "(a power of two)")
    tab = _cl.form_tables(form, n_sub)
    zs, Rs, st, z1 = _cl.form_dense(form, tab, y, k0, n, solver)
    every = n_sub // spm
    return zs[:, ::every], st, z1


@dataclasses.dataclass(frozen=True)
class RotorBearingNaming:
    """The parameters of a `gj.RotorBearing`: the mesh's nondimensional names (``Omega``,
    ``Fm``, ``zeta``, ``kappa1``, …, `gj.Model`'s) and the bearings' ``mu_p``, ``mu_g``,
    ``gamma_p``, ``gamma_g``, ``zeta_p``, ``zeta_g``, ``beta_p``, ``beta_g``;
    ``with_parameter`` gives the nondimensional pair."""

    obj: RotorBearing

    def parameter_names(self) -> list[str]:
        return GearNaming(self.obj.mesh).parameter_names() + list(BEARING_FIELDS)

    def check_parameter(self, name):
        if isinstance(name, str) and name in BEARING_FIELDS:
            return
        try:
            GearNaming(self.obj.mesh).check_parameter(name)
        except ValueError:
            raise ValueError(f"unknown param {name!r} for a RotorBearing; allowed: "
                             f"{self.parameter_names()}") from None

    def parameter(self, name: str) -> float:
        self.check_parameter(name)
        if name in BEARING_FIELDS:
            return float(getattr(self.obj, name))
        return GearNaming(self.obj.mesh).parameter(name)

    def parameter_unit(self, name: str) -> str:
        self.check_parameter(name)
        if name in BEARING_FIELDS:
            return ""
        return GearNaming(self.obj.mesh).parameter_unit(name)

    def with_parameter(self, name: str, value) -> RotorBearing:
        self.check_parameter(name)
        if name in BEARING_FIELDS:
            return self.obj.replace(**{name: float(value)})
        return self.obj.replace(mesh=GearNaming(self.obj.mesh).with_parameter(name, value))

    def parameter_setter(self, name: str):
        self.check_parameter(name)
        if name in BEARING_FIELDS:
            return self.obj, Setter((name,)), float(getattr(self.obj, name))
        mesh, setter, p0 = GearNaming(self.obj.mesh).parameter_setter(name)
        return self.obj.replace(mesh=mesh), Setter(("mesh",) + setter.path), p0


_BEARING_SI = {"mass": "kg", "stiffness": "N/m", "damping_ratio": "", "clearance": "m"}


@dataclasses.dataclass(frozen=True)
class RotorBearingPairNaming:
    """The parameters of an SI `gj.RotorBearingPair`: the gear pair's SI names
    (`gj.GearPair`'s: ``omega_m`` [rad/s], ``Fm`` [N], ``backlash`` [m], ``kappa1``, …) and
    each bearing's fields as ``pinion_bearing.stiffness`` [N/m], ``gear_bearing.clearance``
    [m], … (mass [kg], stiffness, damping_ratio, clearance); ``with_parameter`` gives the
    nondimensional pair of the changed SI pair (a change of a scale — m_eq, k0, backlash —
    changes the bearings' μ, γ, β with it). Continuation takes the nondimensional names."""

    obj: RotorBearingPair

    def _bearing(self, name):
        side, _, field = name.partition(".")
        return (side, field) if side in ("pinion_bearing", "gear_bearing") and \
            field in _BEARING_SI else None

    def parameter_names(self) -> list[str]:
        return GearNaming(self.obj.pair).parameter_names() + [
            f"{side}.{f}" for side in ("pinion_bearing", "gear_bearing") for f in _BEARING_SI]

    def check_parameter(self, name):
        if isinstance(name, str) and self._bearing(name):
            return
        try:
            GearNaming(self.obj.pair).check_parameter(name)
        except ValueError:
            hint = (" (a nondimensional name: pass pair.nondim(), or use the SI name)"
                    if isinstance(name, str) and name in ("Omega", *BEARING_FIELDS) else "")
            raise ValueError(f"unknown param {name!r} for a RotorBearingPair{hint}; allowed: "
                             f"{self.parameter_names()}") from None

    def parameter(self, name: str) -> float:
        self.check_parameter(name)
        sf = self._bearing(name)
        if sf:
            return float(getattr(getattr(self.obj, sf[0]), sf[1]))
        return GearNaming(self.obj.pair).parameter(name)

    def parameter_unit(self, name: str) -> str:
        self.check_parameter(name)
        sf = self._bearing(name)
        return _BEARING_SI[sf[1]] if sf else GearNaming(self.obj.pair).parameter_unit(name)

    def with_parameter(self, name: str, value) -> RotorBearing:
        self.check_parameter(name)
        sf = self._bearing(name)
        if sf:
            side, field = sf
            bearing = getattr(self.obj, side).replace(**{field: float(value)})
            return self.obj.replace(**{side: bearing}).nondim()
        mesh = GearNaming(self.obj.pair).with_parameter(name, value)  # the new scales in it
        m_eq, k0, b = float(mesh.m_eq), float(mesh.k0), float(mesh.b)
        p, g = self.obj.pinion_bearing, self.obj.gear_bearing
        return RotorBearing(mesh=mesh, mu_p=p.mass / m_eq, mu_g=g.mass / m_eq,
                            gamma_p=p.stiffness / k0, gamma_g=g.stiffness / k0,
                            zeta_p=p.damping_ratio, zeta_g=g.damping_ratio,
                            beta_p=p.clearance / b, beta_g=g.clearance / b)

    def parameter_setter(self, name: str):
        return RotorBearingNaming(self.obj.nondim()).parameter_setter(name)


def prepare(rb, solver=None, switching=None) -> RotorBearingSystem:
    """The system of a `gj.RotorBearing` (or an SI `gj.RotorBearingPair`: its nondimensional
    pair) with ``solver`` (substeps chosen for the pair's fastest motion where not given)."""
    if isinstance(rb, RotorBearingPair):
        rb = rb.nondim()
    if not isinstance(rb, RotorBearing):
        raise TypeError(f"expected a gj.RotorBearing or a gj.RotorBearingPair, got "
                        f"{type(rb).__name__}")
    solver = Solver() if solver is None else solver
    if solver.switch != "exact":
        raise ValueError(f"solver.switch = {solver.switch!r}: the rotor–bearing pair has the "
                         "exact clearance engine only ('exact')")
    form = rb.form(switching)
    if solver.substeps is None:
        solver = dataclasses.replace(solver, substeps=_cl.form_substeps(form))
    rb = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x))
                                if not isinstance(x, jax.core.Tracer) else x, rb)
    return RotorBearingSystem(rb=rb, solver=solver, r_=int(rb.mesh.r),
                              switching=tuple(form.switching))


def _common_solver(pairs, solver):
    solver = Solver() if solver is None else solver
    if solver.substeps is None:
        rbs = [p.nondim() if isinstance(p, RotorBearingPair) else p for p in pairs]
        solver = dataclasses.replace(solver, substeps=max(_cl.form_substeps(p.form())
                                                          for p in rbs))
    return solver


def _naming(obj):
    if isinstance(obj, RotorBearingPair):
        return RotorBearingPairNaming(obj)
    return RotorBearingNaming(obj)


_FAMILY = Family(prepare=lambda obj, solver: prepare(obj, solver), naming=_naming,
                 solver=_common_solver)
register(RotorBearing, _FAMILY)
register(RotorBearingPair, _FAMILY)
