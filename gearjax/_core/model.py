"""The nondimensional model the engine integrates (MODEL.md §2)."""

from __future__ import annotations

import copy
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import pitch as _pitch
from . import validate as v

__all__ = ["Model", "SI"]


class SI(NamedTuple):
    """Results in SI units; entries not asked for are ``None``."""

    t: object  # [s]
    x: object  # [μm]
    xdot: object  # [μm/s]
    omega_m: object  # [rad/s]


def _harm(coef, phase, s, Omega):
    """Σ_n coef_n cos(n Ω s + phase_n), vectorised over s."""
    n = jnp.arange(1, coef.shape[0] + 1, dtype=jnp.result_type(float))
    s = jnp.asarray(s)
    arg = n * Omega * s[..., None] + phase
    return jnp.sum(coef * jnp.cos(arg), axis=-1)


# filled by gearjax._core.gearpair on import: GearPair.from_model (kept out of this module's
# imports, since the pair's module imports this one)
_FROM_MODEL: list = []


class Model(eqx.Module):
    """Nondimensional gear-pair parameters (MODEL.md §2); an ``equinox.Module``.

    The equation is x'' + 2ζ x' + k(τ) f(x − Δ(τ)) = F_m + F̃(τ) with x in units of the
    half-backlash b, τ = ω_n t, f(u) = u − clip(u, −1, 1), k(τ) = 1 + Σ κ_n cos(nΩτ + φ_n),
    Δ(τ) = e(τ) + δ_k on mesh k, e(τ) = Σ e_n cos(nΩτ + ψ_n) and F̃(τ) = Σ f_n cos(nΩτ + χ_n).

    All numeric fields are JAX leaves, so a model passes through ``jit``, ``vmap`` and
    ``grad``. ``Zp``, ``Zg`` and the combination period ``r`` are static; ``r`` is
    computed from the deviations when the model is built (pass it explicitly when building
    a model from traced values). ``b`` [m], ``k0`` [N/m] and ``m_eq`` [kg] are the scales
    used by `Model.to_si`; a model built directly (not from a `GearPair`) has them all 1.
    """

    Zp: int = eqx.field(static=True)
    Zg: int = eqx.field(static=True)
    r: int = eqx.field(static=True)
    Omega: Float[Array, ""]
    zeta: Float[Array, ""]
    Fm: Float[Array, ""]
    kappa: Float[Array, " S"]
    phi: Float[Array, " S"]
    e: Float[Array, " E"]
    psi: Float[Array, " E"]
    f: Float[Array, " H"]
    chi: Float[Array, " H"]
    delta_p: Float[Array, " Zp"]
    delta_g: Float[Array, " Zg"]
    b: Float[Array, ""]
    k0: Float[Array, ""]
    m_eq: Float[Array, ""]

    def __init__(
        self,
        Zp: int = 21,
        Zg: int = 26,
        Omega=1.0,
        zeta=0.05,
        Fm=0.3,
        kappa=(0.2,),
        phi=None,
        e=(),
        psi=None,
        f=(),
        chi=None,
        delta_p=None,
        delta_g=None,
        b=1.0,
        k0=1.0,
        m_eq=1.0,
        r: int | None = None,
    ):
        self.Zp = v.teeth("Zp", Zp)
        self.Zg = v.teeth("Zg", Zg)
        if delta_p is None:
            delta_p = np.zeros(self.Zp)
        if delta_g is None:
            delta_g = np.zeros(self.Zg)
        values = (Omega, zeta, Fm, kappa, phi, e, psi, f, chi, delta_p, delta_g, b, k0, m_eq)
        if v.is_traced(values):
            if r is None:
                raise ValueError("r must be given when a Model is built from traced values")
            self.r = int(r)
            self.Omega, self.zeta, self.Fm = (jnp.asarray(x) for x in (Omega, zeta, Fm))
            self.kappa = jnp.atleast_1d(jnp.asarray(kappa))
            self.phi = jnp.zeros_like(self.kappa) if phi is None else jnp.asarray(phi)
            self.e = jnp.atleast_1d(jnp.asarray(e, dtype=float))
            self.psi = jnp.zeros_like(self.e) if psi is None else jnp.asarray(psi)
            self.f = jnp.atleast_1d(jnp.asarray(f, dtype=float))
            self.chi = jnp.zeros_like(self.f) if chi is None else jnp.asarray(chi)
            self.delta_p, self.delta_g = jnp.asarray(delta_p), jnp.asarray(delta_g)
            self.b, self.k0, self.m_eq = (jnp.asarray(x) for x in (b, k0, m_eq))
            return
        Omega = v.positive("Omega", Omega)
        zeta = v.nonnegative("zeta", zeta)
        Fm = float(v.finite_array("Fm", Fm, ndim=0))
        kappa, phi = v.harmonics("kappa", kappa, "phi", phi)
        v.stiffness_positive(kappa, phi, "kappa")
        e, psi = v.harmonics("e", e, "psi", psi)
        f, chi = v.harmonics("f", f, "chi", chi)
        dp = v.per_tooth("delta_p", delta_p, self.Zp, "Zp")
        dg = v.per_tooth("delta_g", delta_g, self.Zg, "Zg")
        r_found = _pitch.combination_period(dp, dg)
        if r is not None and int(r) != r_found:
            raise ValueError(f"r = {r!r} does not match the deviations' combination period "
                             f"{r_found}")
        self.r = r_found
        self.Omega = jnp.asarray(Omega, dtype=float)
        self.zeta = jnp.asarray(zeta, dtype=float)
        self.Fm = jnp.asarray(Fm, dtype=float)
        self.kappa, self.phi = jnp.asarray(kappa), jnp.asarray(phi)
        self.e, self.psi = jnp.asarray(e), jnp.asarray(psi)
        self.f, self.chi = jnp.asarray(f), jnp.asarray(chi)
        self.delta_p, self.delta_g = jnp.asarray(dp), jnp.asarray(dg)
        self.b = jnp.asarray(v.positive("b", b, "m"), dtype=float)
        self.k0 = jnp.asarray(v.positive("k0", k0, "N/m"), dtype=float)
        self.m_eq = jnp.asarray(v.positive("m_eq", m_eq, "kg"), dtype=float)

    # -- time-dependent coefficients, functions of the time s since the mesh began --------
    @property
    def T(self):
        """Mesh period 2π/Ω in nondimensional time τ."""
        return 2 * jnp.pi / self.Omega

    def stiffness(self, s):
        """k(s) = 1 + Σ κ_n cos(nΩs + φ_n) (relative to k0)."""
        return 1.0 + _harm(self.kappa, self.phi, s, self.Omega)

    def te(self, s):
        """Static transmission error e(s) in units of b."""
        return _harm(self.e, self.psi, s, self.Omega)

    def force(self, s):
        """Right-hand side F_m + F̃(s) in units of k0 b."""
        return self.Fm + _harm(self.f, self.chi, s, self.Omega)

    def mesh_error(self, k):
        """Composite pitch error δ_k of mesh k (units of b)."""
        return self.delta_p[k % self.Zp] - self.delta_g[k % self.Zg]

    # -- conversions -----------------------------------------------------------------------
    @property
    def omega_n(self):
        """Natural frequency sqrt(k0/m_eq) [rad/s]."""
        return jnp.sqrt(self.k0 / self.m_eq)

    def to_si(self, *, tau=None, x=None, xdot=None, Omega=None) -> SI:
        """Convert nondimensional results to SI: τ → t [s], x̄ → x [μm], x̄' → ẋ [μm/s],
        Ω → ω_m [rad/s]. Give any subset; the others come back ``None``."""
        wn = self.omega_n
        conv = lambda val, scale: None if val is None else jnp.asarray(val) * scale  # noqa: E731
        return SI(
            t=conv(tau, 1.0 / wn),
            x=conv(x, self.b * 1e6),
            xdot=conv(xdot, self.b * wn * 1e6),
            omega_m=conv(Omega, wn),
        )

    def to_gearpair(self):
        """Deprecated: use `gj.GearPair.from_model(model)` (the SI pair sits a layer above the
        nondimensional model, so the conversion lives with the pair)."""
        import warnings

        warnings.warn("Model.to_gearpair() is deprecated; use gj.GearPair.from_model(model)",
                      DeprecationWarning, stacklevel=2)
        return _FROM_MODEL[0](self)

    def replace(self, **fields) -> "Model":
        """A copy with some fields changed, validated again and with r recomputed."""
        names = [
            "Zp", "Zg", "Omega", "zeta", "Fm", "kappa", "phi", "e", "psi", "f", "chi",
            "delta_p", "delta_g", "b", "k0", "m_eq",
        ]  # fmt: skip
        unknown = set(fields) - set(names)
        if unknown:
            raise ValueError(f"unknown Model field(s) {sorted(unknown)}; allowed: {names}")
        scalars = {"Omega": v.positive, "zeta": v.nonnegative}
        if fields and set(fields) <= {"Omega", "zeta", "Fm"} \
                and not v.is_traced(tuple(fields.values())) and not v.is_traced(self):
            # only scalars that no other check involves: validate them alone (a diagram
            # builds hundreds of models; a full rebuild is ~3 ms each)
            new = copy.copy(self)
            for name, val in fields.items():
                val = (scalars[name](name, val) if name in scalars
                       else float(v.finite_array(name, val, ndim=0)))
                object.__setattr__(new, name, jnp.asarray(val, dtype=float))
            return new
        kw = {n: getattr(self, n) for n in names}
        kw.update(fields)
        return Model(**kw)
