"""The geared rotor–bearing pair, nondimensional (MODEL.md §8.1, after Kahraman & Singh 1991).

Coordinates ``q = (x̄, ȳ_p, ȳ_g)``: the DTE of §2 and the transverse displacements of the
pinion and gear centres along the line of action, each in a radial bearing with clearance.
The mesh compresses by ``s̄ = x̄ + ȳ_p − ȳ_g``; with ``F̄_h = k̄(τ) f̄(s̄ − Δ̄(τ)) + 2ζ s̄'``:

    x̄''                                      + F̄_h = F̄_m + F̃̄(τ)
    μ_p ȳ_p'' + 2ζ_p sqrt(μ_p γ_p) ȳ_p' + γ_p f̄_βp(ȳ_p) = −F̄_h
    μ_g ȳ_g'' + 2ζ_g sqrt(μ_g γ_g) ȳ_g' + γ_g f̄_βg(ȳ_g) = +F̄_h

with f̄_β(u) = u − clip(u, −β, β). Lengths are in units of the half-backlash b, time in
1/ω_n, ω_n = sqrt(k_0/m_eq), as in §2: μ_i = m_i/m_eq, γ_i = k_i/k_0, β_i = b_i/b. The
state is ``(x̄, ȳ_p, ȳ_g, x̄', ȳ_p', ȳ_g')``. A bearing with β_i = 0 has no clearance (a
linear spring); stiff bearings without clearance (γ → ∞) give §2.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import validate as v
from .model import Model

__all__ = ["RotorBearing", "BEARING_FIELDS"]

#: the bearing parameters of the nondimensional pair, in the order of `RotorBearing`
BEARING_FIELDS = ("mu_p", "mu_g", "gamma_p", "gamma_g", "zeta_p", "zeta_g", "beta_p", "beta_g")


class RotorBearing(eqx.Module):
    """The nondimensional geared rotor–bearing pair of MODEL.md §8.1; an ``equinox.Module``.

    **Fields:**
    - ``mesh``: the gear mesh, a `gj.Model` (§2: Ω, ζ, F̄_m, κ_n, e_n, f_n, pitch deviations).
    - ``mu_p``, ``mu_g``: bearing moving masses over m_eq (> 0).
    - ``gamma_p``, ``gamma_g``: bearing stiffnesses over k_0 (> 0).
    - ``zeta_p``, ``zeta_g``: bearing damping ratios (>= 0); damping 2 ζ_i sqrt(μ_i γ_i).
    - ``beta_p``, ``beta_g``: bearing half-clearances over b (>= 0; 0: no clearance).

    All numeric fields are JAX leaves (``jit``, ``vmap``, ``grad``); a pair built from
    traced values is not checked. Bad input raises ``ValueError`` naming the field, the
    value and what is allowed.
    """

    mesh: Model
    mu_p: Float[Array, ""]
    mu_g: Float[Array, ""]
    gamma_p: Float[Array, ""]
    gamma_g: Float[Array, ""]
    zeta_p: Float[Array, ""]
    zeta_g: Float[Array, ""]
    beta_p: Float[Array, ""]
    beta_g: Float[Array, ""]

    def __init__(self, mesh: Model | None = None, mu_p=0.5, mu_g=0.5, gamma_p=2.0,
                 gamma_g=2.0, zeta_p=0.05, zeta_g=0.05, beta_p=0.5, beta_g=0.5):
        if mesh is None:
            mesh = Model()
        if not isinstance(mesh, Model):
            raise ValueError(f"mesh must be a gj.Model (the gear mesh, MODEL.md §2), got "
                             f"{type(mesh).__name__}")
        self.mesh = mesh
        vals = dict(mu_p=mu_p, mu_g=mu_g, gamma_p=gamma_p, gamma_g=gamma_g, zeta_p=zeta_p,
                    zeta_g=zeta_g, beta_p=beta_p, beta_g=beta_g)
        if v.is_traced(tuple(vals.values())):
            for name, val in vals.items():
                setattr(self, name, jnp.asarray(val))
            return
        for name, val in vals.items():
            if name[:-2] in ("mu", "gamma"):
                what = "bearing moving mass over m_eq" if name[0] == "m" else \
                    "bearing stiffness over k_0"
                val = v.positive(name, val, f"(the {what})")
            else:
                val = v.nonnegative(name, val)
            setattr(self, name, jnp.asarray(val, dtype=float))

    # -- the linear combinations and their coefficients ---------------------------------
    @property
    def dim(self) -> int:
        return 6

    @property
    def r(self) -> int:
        """The combination period of the mesh's pitch deviations (MODEL.md §3)."""
        return int(self.mesh.r)

    def bearing_damping(self):
        """(c̄_p, c̄_g) = 2 ζ_i sqrt(μ_i γ_i): the bearings' nondimensional damping."""
        return (2 * self.zeta_p * jnp.sqrt(self.mu_p * self.gamma_p),
                2 * self.zeta_g * jnp.sqrt(self.mu_g * self.gamma_g))

    def trace(self):
        """The trace of the linear part of the first-order field (constant; the sum of the
        Lyapunov exponents): −[2ζ + (2ζ + c̄_p)/μ_p + (2ζ + c̄_g)/μ_g]."""
        cp, cg = self.bearing_damping()
        z2 = 2 * self.mesh.zeta
        return -(z2 + (z2 + cp) / self.mu_p + (z2 + cg) / self.mu_g)

    def static_state(self):
        """The static equilibrium under F̄_m with both bearings closed (MODEL.md §8.1):
        x̄ = 1 + F̄_m (mesh in forward contact, e = δ = 0) minus the bearings' share,
        ȳ_p = −β_p − F̄_m/γ_p, ȳ_g = β_g + F̄_m/γ_g; velocities 0. (For F̄_m > 0.)"""
        Fm = self.mesh.Fm
        yp = -self.beta_p - Fm / self.gamma_p
        yg = self.beta_g + Fm / self.gamma_g
        x = 1.0 + Fm - yp + yg
        z = jnp.zeros_like(Fm)
        return jnp.stack([x, yp, yg, z, z, z])

    def replace(self, **fields) -> "RotorBearing":
        """A copy with some fields changed (bearing fields, or ``mesh``), validated again."""
        unknown = set(fields) - set(BEARING_FIELDS) - {"mesh"}
        if unknown:
            raise ValueError(f"unknown RotorBearing field(s) {sorted(unknown)}; allowed: "
                             f"{['mesh', *BEARING_FIELDS]}")
        kw = {n: getattr(self, n) for n in ("mesh", *BEARING_FIELDS)}
        kw.update(fields)
        return RotorBearing(**kw)

    def bearing_values(self) -> dict:
        """The bearing parameters as floats (attributes of results)."""
        return {n: float(np.asarray(getattr(self, n))) for n in BEARING_FIELDS}

    def form(self, switching: tuple | None = None):
        """The pair as a clearance system for the exact engine (`gearjax._core.clearance`):
        q = (x̄, ȳ_p, ȳ_g); clearances mesh (a = (1, 1, −1), k̄(τ), β = 1, c = 2ζ), pinion
        bearing (a = (0, 1, 0), γ_p, β_p, c̄_p) and gear bearing (a = (0, 0, 1), γ_g, β_g,
        c̄_g). ``switching``: which clearances switch (default: the mesh, and each bearing
        whose β is not 0; a traced β needs it given)."""
        from .clearance import Form

        if switching is None:
            if v.is_traced((self.beta_p, self.beta_g)):
                raise ValueError("switching must be given when the bearing clearances are "
                                 "traced (which bearings have play is a static choice)")
            switching = (True, float(self.beta_p) > 0, float(self.beta_g) > 0)
        dt = jnp.result_type(float)
        cp, cg = self.bearing_damping()
        one = jnp.ones((), dt)
        return Form(
            mesh=self.mesh,
            mass=jnp.stack([one, self.mu_p * one, self.mu_g * one]),
            a=jnp.asarray([[1.0, 1.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dt),
            stiff=jnp.stack([one, self.gamma_p * one, self.gamma_g * one]),
            damp=jnp.stack([2 * self.mesh.zeta * one, cp * one, cg * one]),
            beta=jnp.stack([one, self.beta_p * one, self.beta_g * one]),
            fdir=jnp.asarray([1.0, 0.0, 0.0], dt),
            meshed=(True, False, False), switching=tuple(bool(s) for s in switching),
            names=("mesh", "bearing_p", "bearing_g"))
