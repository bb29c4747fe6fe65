"""The exact engine for clearance systems: several coordinates, any number of clearances.

What it integrates (MODEL.md §8)
--------------------------------
Coordinates q (n of them) with ``M q'' + C q' + Σ_j F_j = f_dir (F_m + F̃(τ))``, each F_j a
dead-zone force of one linear combination ``s_j = a_j·q``:
``F_j = a_j [k_j(τ) f_βj(s_j − Δ_j(τ)) + c_j s_j']``, ``f_β(u) = u − clip(u, −β, β)``. A
*meshed* clearance has the mesh's stiffness ``k_j(τ) = κ_j k̄(τ)`` and excitation
``Δ_j = e(τ) + δ_k``; any other one a constant stiffness and Δ_j = 0. A clearance with
β = 0 (a bearing without play) is a linear spring and is never searched.

How it is exact (the single mesh engine's method, for n coordinates)
------------------------------------------------------------------
Between switches the motion is linear, with coefficients that depend only on the time since
the mesh began and on which side of its clearance each s_j is (its *region* R_j: +1 closed
on the plus side, 0 free, −1 closed on the minus side). So, once per model, each mesh is cut
into ``substeps`` equal intervals and on each interval, for each of the 3^C combinations of
regions, the fundamental matrix Φ(t) of the first-order system z = (q, q') and its particular
solutions — p for the forcing and the static error, one column of Q per clearance for a unit
offset d_j = δ_j + R_j β_j — are found by Chebyshev collocation (degree 12, Lobatto nodes)
and stored as polynomials in the local time t ∈ [−1, 1]. A trajectory in regions ρ is
``z(t) = Φ_ρ(t) c + p_ρ(t) + Q_ρ(t) d``; each contact variable ``u_j = a_j·q − Δ_j`` is an
explicit polynomial with coefficients linear in c, and

- the Bernstein coefficients of every u_j (tabulated) bound it: when they all lie inside
  their regions the interval holds no switch (the cheap exact test every trajectory runs);
- otherwise every u_j is sampled with its slope at a few points, interior extrema refined,
  the earliest crossing of any clearance's boundary bracketed and found by Newton's method to
  machine precision; the state there is continuous (so are the forces), the new regions' c
  follows from it (a small linear solve), and the search goes on from there. Only the
  trajectories with a possible switch go through the search, compacted into a sub-batch.

No step crosses a switch of any clearance or a mesh boundary. Tangents (``jax.jvp``) pass
through the located switches: the flow does not depend on a switch time to first order
(the field is continuous there), so the search runs on values without tangents, as in the
single mesh engine.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import engine as _engine
from . import validate as _validate
from .engine import (
    _BERN,
    _D,
    _NEWTON,
    _ON,
    _S,
    _T,
    _VMINV,
    DIVERGED,
    EVENT_OVERFLOW,
    NONFINITE,
    OK,
    Solver,
    _gauss_jordan,
    _hz,
    _hz_d,
    _hz_dd,
    pow2ceil,
)
from .model import Model

__all__ = ["Form", "FormTables", "form_tables", "form_substeps", "form_iterate", "form_dense",
           "form_regions"]

_M = 4  # sampling subintervals per (rest of a) substep for locating switches
_COMPACT = 8  # sub-batch size B // _COMPACT for the switch passes


class Form(eqx.Module):
    """A clearance system as the engine sees it (MODEL.md §8), nondimensional.

    **Fields:** ``mesh`` (the `gj.Model` whose k̄(τ), e(τ), F(τ), δ_k and period the meshed
    clearances and the forcing use); ``mass`` (n,): the diagonal of M; ``a`` (C, n): the
    clearances' combinations; ``stiff`` (C,): κ_j (the mesh's k̄(τ) multiplies it where
    meshed); ``damp`` (C,): c_j; ``beta`` (C,): half-clearances; ``fdir`` (n,): where the
    force F_m + F̃(τ) acts. Static: ``meshed`` and ``switching`` (a tuple of bools per
    clearance; a clearance that does not switch is a linear spring, β unused) and ``names``.
    """

    mesh: Model
    mass: jax.Array
    a: jax.Array
    stiff: jax.Array
    damp: jax.Array
    beta: jax.Array
    fdir: jax.Array
    meshed: tuple = eqx.field(static=True)
    switching: tuple = eqx.field(static=True)
    names: tuple = eqx.field(static=True)

    @property
    def n(self) -> int:
        return int(self.a.shape[1])

    @property
    def C(self) -> int:
        return int(self.a.shape[0])


def form_regions(form: Form) -> np.ndarray:
    """Which clearances are closed in each combination the tables hold, (P, C) of 0/1:
    every switching clearance closed (on either side: the side enters through its offset
    d_j = δ_j + R_j β_j alone) or free, P = 2^(switching clearances); the flat index is
    ι = Σ_j [R_j ≠ 0] 2^j over them. A clearance that does not switch is always closed."""
    sw = [j for j in range(form.C) if form.switching[j]]
    out = []
    for combo in itertools.product((0, 1), repeat=len(sw)):
        on = np.ones(form.C, int)
        on[sw] = combo[::-1]  # the first switching clearance varies fastest
        out.append(on)
    return np.array(out, dtype=int)


def _flat(form: Form, R):
    """The flat index in `form_regions` of the regions R (C,)."""
    idx, w = jnp.zeros((), int), 1
    for j in range(form.C):
        if form.switching[j]:
            idx = idx + (R[j] != 0).astype(int) * w
            w *= 2
    return idx


def form_substeps(form: Form) -> int:
    """Substeps per mesh so that each spans at most one radian of the fastest motion of any
    region (and of the highest harmonic): a power of two, 4 … 4096 (concrete forms)."""
    if _validate.is_traced(form):
        raise ValueError("substeps: the form's values are traced (inside jit/vmap); pass "
                         "solver=gj.Solver(substeps=...) for the stiffest values")
    m = form.mesh
    Omega = float(np.asarray(m.Omega))
    kmax = 1.0 + float(np.sum(np.abs(np.asarray(m.kappa))))
    a, mass = np.asarray(form.a), np.asarray(form.mass)
    stiff = np.asarray(form.stiff) * np.where(np.asarray(form.meshed), kmax, 1.0)
    K = (a.T * stiff) @ a
    Cm = (a.T * np.asarray(form.damp)) @ a
    n = form.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-K / mass[:, None], -Cm / mass[:, None]]])
    w = float(np.max(np.abs(np.linalg.eigvals(A))))
    n_h = max(m.kappa.shape[0], m.e.shape[0], m.f.shape[0], 1)
    w_max = max(w, n_h * Omega)
    return int(min(max(pow2ceil(2 * math.pi / Omega * w_max), 4), 4096))


class FormTables(eqx.Module):
    """The coefficient tables of one mesh of a `Form` (`form_tables`), indexed (substep,
    region combination, …), polynomial coefficients in increasing powers along the last axis."""

    # W = 2n + 1 + C columns (c, 1, d) last: contractions reduce the minor axis
    Z: jax.Array  # (N, P, 2n, D, W): Φ, p, Q as polynomials
    Zend: jax.Array  # (N, P, 2n, W): the same at t = 1
    E: jax.Array  # (N, D): e(s) on each substep, for u_j = a_j·q − [meshed] (e + δ)
    B: jax.Array  # (N, P, C, D, W): Bernstein coefficients of U
    h: jax.Array  # substep length in τ
    e0: jax.Array  # e at the start of a mesh


def form_tables(form: Form, n_sub: int) -> FormTables:
    """The tables of one mesh of ``form`` in ``n_sub`` substeps (pure, traced with the form)."""
    dtype = jnp.result_type(float)
    m, n, C = form.mesh, form.n, form.C
    N2 = 2 * n
    on = jnp.asarray(form_regions(form), dtype)  # (P, C)
    h = m.T / n_sub
    t = jnp.asarray(_T, dtype)
    s = (jnp.arange(n_sub, dtype=dtype)[:, None] + (t[None, :] + 1.0) / 2.0) * h  # (N, D)
    meshed = jnp.asarray(form.meshed, dtype)
    kj = form.stiff * jnp.where(meshed > 0, m.stiffness(s)[..., None], 1.0)  # (N, D, C)
    ej = meshed * m.te(s)[..., None]  # (N, D, C)
    minv = 1.0 / form.mass
    MK = minv[:, None] * jnp.einsum("pc,ndc,ci,cj->pndij", on, kj, form.a, form.a)
    MC = minv[:, None] * jnp.einsum("c,ci,cj->ij", form.damp, form.a, form.a)
    fp = (form.fdir * m.force(s)[..., None])[None] + jnp.einsum(
        "pc,ndc,ci->pndi", on, kj * ej, form.a)  # (P, N, D, n)
    fq = jnp.einsum("pc,ndc,ci->pndic", on, kj, form.a)  # (P, N, D, n, C)
    f = jnp.concatenate([fp[..., None], fq], axis=-1) * minv[:, None]  # (P, N, D, n, 1 + C)
    # Collocation of q' = v, v' = −MK q − MC v + f: Q = q0 + S V and
    # V = v0 + S (−MK Q − MC V + f). Eliminating Q leaves D·n unknowns per column:
    # (I + S MK S + S MC) V = v0 − S MK q0 + S f, then Q = q0 + S V.
    S = (h / 2.0) * jnp.asarray(_S, dtype)
    P_, N_ = MK.shape[:2]
    SKS = jnp.einsum("lr,qnrij,rm->qnlimj", S, MK, S)
    SC = jnp.einsum("lm,ij->limj", S, MC)
    G = (jnp.eye(_D * n, dtype=dtype) + (SKS + SC[None, None]).reshape(P_, N_, _D * n, _D * n))
    # right-hand sides: q0 = e_i (n columns), v0 = e_i (n), the forcing (1 + C)
    rq = -jnp.einsum("lm,qnmij->qnlij", S, MK)  # (P, N, D, n, n): −S MK e_i
    rv = jnp.broadcast_to(jnp.eye(n, dtype=dtype), (P_, N_, _D, n, n))
    rf = jnp.einsum("lm,qnmic->qnlic", S, f)
    rhs = jnp.concatenate([rq, rv, rf], axis=-1).reshape(P_, N_, _D * n, N2 + 1 + C)
    V = _gauss_jordan(G, rhs).reshape(P_, N_, _D, n, N2 + 1 + C)
    q0 = jnp.concatenate([jnp.eye(n, dtype=dtype), jnp.zeros((n, n + 1 + C), dtype)], axis=1)
    Q = q0 + jnp.einsum("lm,qnmic->qnlic", S, V)
    vals = jnp.concatenate([Q, V], axis=-2)  # (P, N, D, 2n, cols)
    Z = jnp.einsum("kl,pnlic->npick", jnp.asarray(_VMINV, dtype), vals)  # (N, P, 2n, cols, D)
    ecoef = jnp.einsum("kl,nl->nk", jnp.asarray(_VMINV, dtype), m.te(s))  # (N, D)
    U = jnp.einsum("ci,npiwk->npcwk", form.a, Z[:, :, :n])
    U = U.at[:, :, :, N2, :].add(-meshed[None, None, :, None] * ecoef[:, None, None, :])
    Bm = jnp.asarray(_BERN, dtype)
    Bn = jnp.einsum("jk,npcwk->npcwj", Bm, U)
    last = lambda a: jnp.swapaxes(a, -1, -2)  # noqa: E731
    return FormTables(Z=last(Z), Zend=Z.sum(-1), E=ecoef, B=last(Bn), h=h, e0=m.te(0.0))


# ---------------------------------------------------------------------------------------
# One substep of one trajectory
# ---------------------------------------------------------------------------------------
def _hull_clear(Bc, R, beta, tc, sw, exempt_first):
    """Exact test that every switching u_j stays in its region on [tc, 1]: the Bernstein
    coefficients Bc (C, D) of u_j on [−1, 1], subdivided at tc (de Casteljau), must lie
    inside; the first, u_j(tc), may sit on the boundary (within _ON) where ``exempt_first``."""
    lam = (tc + 1.0) / 2.0
    b = [Bc[:, i] for i in range(_D)]
    right = [b[-1]]
    while len(b) > 1:
        b = [bi + lam * (bj - bi) for bi, bj in zip(b[:-1], b[1:])]
        right.append(b[-1])
    right = right[::-1]
    lo = jnp.min(jnp.stack(right[1:]), axis=0)
    hi = jnp.max(jnp.stack(right[1:]), axis=0)
    u0 = right[0]
    tol = jnp.where(exempt_first, 1e-10, 0.0)
    fwd = (lo > beta) & (u0 > beta - tol)
    back = (hi < -beta) & (u0 < -beta + tol)
    free = (lo > -beta) & (hi < beta) & (u0 > -beta - tol) & (u0 < beta + tol)
    ok = jnp.where(R == 1, fwd, jnp.where(R == -1, back, free))
    return jnp.all(ok | ~sw)


def _search(U, R, beta, sw, tc, last, last_lvl):
    """The earliest crossing of any switching clearance's boundary in (tc, 1]: (found, j,
    level sign (+1: the plus boundary), t). U (C, D): the u_j polynomials (no tangents).
    ``last``/``last_lvl``: the clearance (and boundary) just crossed at tc (−1: none); a
    boundary within _ON of u_j(tc) also counts as one the trajectory sits on. Such a
    boundary is searched on Q, u(t) − u(tc) = (t − tc) Q(t), as in the single mesh engine:
    the crossing just made is never found again, however shallow the episode."""
    span = 1.0 - tc
    C = U.shape[0]
    jj = jnp.arange(C)
    hq = [U[:, -1]]
    for i in range(_D - 2, -1, -1):
        hq.append(U[:, i] + tc * hq[-1])
    u_tc = hq[-1]
    Qa = jnp.stack(hq[-2::-1] + [jnp.zeros_like(tc) + 0 * u_tc], axis=1)  # (C, D)
    Ut = tuple(U[:, i] for i in range(_D))
    Qt = tuple(Qa[:, i] for i in range(_D - 1))
    # the samples and the refined interior extrema, shared by both boundaries
    knots = [tc + span * (m / _M) for m in range(_M + 1)]
    vals = [_hz_d(Ut, t) for t in knots]
    peaks = []
    for m in range(_M):
        (ua, da), (_, db) = vals[m], vals[m + 1]
        a, b = knots[m], knots[m + 1]
        ext = (da * db) < 0
        tpk = jnp.where(ext, a + (b - a) * da / jnp.where(ext, da - db, 1.0), 0.5 * (a + b))
        _, d1, d2 = _hz_dd(Ut, tpk)
        tpk = jnp.clip(tpk - d1 / jnp.where(d2 != 0, d2, 1.0), a, b)
        qpk = (tpk - tc) * _hz(Qt, tpk) if m == 0 else tpk  # (used on the first only)
        peaks.append((ext, tpk, d2, _hz(Ut, tpk), qpk))
    out = []
    for lvl_s, en, s_ in ((1.0, sw & (R >= 0), jnp.where(R == 1, -1.0, 1.0)),
                          (-1.0, sw & (R <= 0), jnp.where(R == 0, -1.0, 1.0))):
        lvl = lvl_s * beta
        on = en & (((jj == last) & (last_lvl == lvl_s))
                   | (jnp.abs(u_tc - lvl) <= _ON))
        has, lo_s, hi_s, t_s = (jnp.zeros(C, bool), jnp.ones(C), jnp.ones(C), jnp.ones(C))
        for m in range(_M - 1, -1, -1):  # last to first: the earliest crossing wins
            (ua, da), (ub, _) = vals[m], vals[m + 1]
            ext, tpk, d2, upk, qpk = peaks[m]
            a, b = knots[m], knots[m + 1]
            lo = a + (1e-12 if m == 0 else 0.0)
            wa, wb, wpk = s_ * (ua - lvl), s_ * (ub - lvl), s_ * (upk - lvl)
            if m == 0:
                wa = jnp.where(on, 0.0, wa)
                wpk = jnp.where(on, s_ * qpk, wpk)
            end_out = wb > 0
            pk_out = ext & (s_ * da > 0) & (wpk > 0) & ~end_out
            flag = en & (end_out | pk_out)
            hi = jnp.where(end_out, b, tpk)
            whi = jnp.where(end_out, wb, wpk)
            wlo = jnp.minimum(wa, 0.0)
            t_est = lo + (hi - lo) * (-wlo) / jnp.maximum(whi - wlo, 1e-300)
            t_par = tpk - jnp.sqrt(jnp.maximum(2.0 * wpk, 0.0) / jnp.maximum(-s_ * d2, 1e-300))
            t_est = jnp.where(pk_out, jnp.clip(t_par, lo, hi), t_est)
            has, lo_s = has | flag, jnp.where(flag, lo, lo_s)
            hi_s, t_s = jnp.where(flag, hi, hi_s), jnp.where(flag, t_est, t_s)
        out.append((has, lo_s, hi_s, t_s, on, s_, lvl))
    # the earliest over clearances and both boundaries
    tA = jnp.where(out[0][0], out[0][3], jnp.inf)
    tB = jnp.where(out[1][0], out[1][3], jnp.inf)
    useA_j = tA <= tB
    t_j = jnp.minimum(tA, tB)
    j = jnp.argmin(t_j)
    found = jnp.isfinite(t_j[j])
    useA = useA_j[j]
    pick = lambda i: jnp.where(useA, out[0][i][j], out[1][i][j])  # noqa: E731
    lo, hi, t, on, s_w, lvl = (pick(i) for i in (1, 2, 3, 4, 5, 6))
    Na = jnp.where(on, Qa[j], U[j] - lvl * (jnp.arange(_D) == 0))

    def newton(st):
        t, lo, hi, k, _ = st
        u, du = _hz_d(tuple(Na[i] for i in range(_D)), t)
        w = s_w * u
        lo = jnp.where(w <= 0, t, lo)
        hi = jnp.where(w > 0, t, hi)
        tn = t - w / (s_w * du)
        tn = jnp.where((tn >= lo) & (tn <= hi), tn, 0.5 * (lo + hi))
        return tn, lo, hi, k + 1, (jnp.abs(tn - t) > 1e-15) & (w != 0)

    t, *_ = lax.while_loop(lambda st: st[4] & (st[3] < _NEWTON), newton,
                           (t, lo, hi, jnp.asarray(0), found))
    return found, j, jnp.where(useA, 1.0, -1.0), jnp.clip(t, tc, 1.0)


def _contract(T, w):
    """Σ_w T[..., w] w[..., w] over the last axis, w broadcast over the axes between its
    batch axes and its last: unrolled products and sums (no dot_general: under vmap a
    batched dot of this size runs as many tiny matrix products on XLA:CPU, and a reduction
    over a short minor axis does not vectorise; unrolled, XLA fuses it into one loop)."""
    w = w.reshape(w.shape[:-1] + (1,) * (T.ndim - w.ndim) + w.shape[-1:])
    acc = T[..., 0] * w[..., 0]
    for k in range(1, T.shape[-1]):
        acc = acc + T[..., k] * w[..., k]
    return acc


def _solve_small(A, b):
    """A x = b for one small system (n ≤ ~8) by Gaussian elimination with partial
    pivoting, unrolled and elementwise (fuses under vmap; no LAPACK call, no batched dot)."""
    n = A.shape[-1]
    M = jnp.concatenate([A, b[..., None]], axis=-1)
    rows = jnp.arange(n)
    for j in range(n):
        col = jnp.where(rows >= j, jnp.abs(M[:, j]), -1.0)
        p = jnp.argmax(col)
        rj, rp = M[j], M[p]
        M = jnp.where((rows == p)[:, None], rj, jnp.where((rows == j)[:, None], rp, M))
        piv = M[j] / M[j, j]
        M = jnp.where((rows == j)[:, None], piv, M - M[:, j:j + 1] * piv * (rows != j)[:, None])
    return M[:, n]


def _poly_at(P, t):
    """Rows of polynomials P (..., D) at t (Horner over the last axis)."""
    return _hz(tuple(P[..., i] for i in range(_D)), t)


def _table_at(P, t):
    """Table rows P (..., D, W) at t: Horner over the degree axis, (…, W)."""
    return _hz(tuple(P[..., i, :] for i in range(_D)), t)


def _onehot_cols(R, dtype):
    """(C, 3) indicators of the column 1 − R_j each clearance is in (closed +, free, closed −)."""
    return ((1 - R)[:, None] == jnp.arange(3)).astype(dtype)


def _kink_body(form, Zi, Ei, h, dmesh, st):
    """One pass of the switch search for one trajectory: from tc to the next switch of any
    clearance (or the end of the substep), the new regions' coefficients there, and whether
    the rest of the substep is provably free of switches."""
    tc, c, R, done, nk, acc, imp, last, lastl = st
    dtype = c.dtype
    sw = jnp.asarray(form.switching)
    beta = form.beta
    n2 = 2 * form.n

    def wvec(c, R):
        d = dmesh + jnp.where(sw, R * beta, 0.0)
        return jnp.concatenate([c, jnp.ones(1, dtype), d])

    meshed = jnp.asarray(form.meshed, dtype)
    first = (jnp.arange(_D) == 0).astype(dtype)

    def contact_polys(Pz):
        """u_j (C, D) from the state's polynomials Pz (2n, D)."""
        ux = _contract(jnp.swapaxes(Pz[None, :form.n, :], -1, -2), form.a[:, None, :])
        return ux - meshed[:, None] * Ei[None, :] - dmesh[:, None] * first

    iota = _flat(form, R)
    w = wvec(c, R)
    Pz = _contract(Zi[iota], w)  # z(t) = Φ c + p + Q d as polynomials (2n, D)
    U = lax.stop_gradient(contact_polys(Pz))
    found, j, lvl_s, t_star = _search(U, R, beta, sw, tc, last, lastl)
    t_star = lax.stop_gradient(t_star)
    z_star = _poly_at(Pz, t_star)
    Rj = R[j]
    new_j = jnp.where(lvl_s > 0, jnp.where(Rj == 1, 0, 1), jnp.where(Rj == -1, 0, -1))
    R_new = jnp.where(jnp.arange(form.C) == j, new_j, R)
    iota_n = _flat(form, R_new)
    Zn = _table_at(Zi[iota_n], t_star)  # (2n, W)
    d_n = wvec(jnp.zeros(n2, dtype), R_new)[n2:]
    rhs = z_star - Zn[:, n2] - _contract(Zn[:, n2 + 1:], d_n[1:])
    c_new = _solve_small(Zn[:, :n2], rhs)
    t_end = jnp.where(found, t_star, 1.0)
    acc = acc + (t_end - tc) * h / 2.0 * _onehot_cols(R, dtype)
    imp = imp + (found & (Rj == 0) & (jnp.arange(form.C) == j)).astype(imp.dtype)
    Un = contact_polys(_contract(Zi[iota_n], lax.stop_gradient(wvec(c_new, R_new))))
    Bn = _contract(jnp.asarray(_BERN, dtype)[None], Un[:, None, :])
    clear = found & _hull_clear(Bn, R_new, beta, t_star, sw, True)
    acc = acc + jnp.where(clear, (1.0 - t_star) * h / 2.0, 0.0) * _onehot_cols(R_new, dtype)
    return (jnp.where(found, t_star, tc), jnp.where(found, c_new, c),
            jnp.where(found, R_new, R), ~found | clear, nk + found.astype(nk.dtype), acc, imp,
            jnp.where(found, j, last), jnp.where(found, lvl_s, lastl))


def _substep(form, xs, h, dmesh, z, R, max_kinks):
    """One substep of a batch: (z_end (B, 2n), R_end (B, C), time (B, C, 3), impacts (B, C),
    overflow (B,)). Every trajectory first takes the hull test; those with a possible switch
    go through `_kink_body`, compacted into sub-batches of B // _COMPACT."""
    Zi, Zend_i, Ei, Bi = xs
    dtype = z.dtype
    B, n2 = z.shape
    C = form.C
    sw = jnp.asarray(form.switching)
    iota = jax.vmap(lambda r: _flat(form, r))(R)
    d = dmesh + jnp.where(sw, R * form.beta, 0.0)
    w = jnp.concatenate([z, jnp.ones((B, 1), dtype), d], axis=1)
    Bc = _contract(Bi[iota], lax.stop_gradient(w)) - dmesh[..., None]
    lo, hi = jnp.min(Bc, axis=-1), jnp.max(Bc, axis=-1)
    beta = form.beta
    inside = jnp.where(R == 1, lo > beta, jnp.where(R == -1, hi < -beta,
                                                     (lo > -beta) & (hi < beta)))
    safe = jnp.all(inside | ~sw, axis=-1)
    acc0 = (h * safe)[:, None, None] * jax.vmap(lambda r: _onehot_cols(r, dtype))(R)
    st = (jnp.full(B, -1.0, dtype), z, R, safe, jnp.zeros(B, int), acc0,
          jnp.zeros((B, C), int), jnp.full(B, -1), jnp.zeros(B, dtype))
    K = max(1, B // _COMPACT)
    vbody = jax.vmap(lambda dm, s: _kink_body(form, Zi, Ei, h, dm, s))

    def pending(st):
        return (~st[3]) & (st[4] < max_kinks)

    def bstep(st):
        idx = jnp.nonzero(pending(st), size=K, fill_value=B)[0]
        sub = jax.tree_util.tree_map(lambda a: a.at[idx].get(mode="fill", fill_value=0), st)
        dm = dmesh.at[idx].get(mode="fill", fill_value=0)
        new = vbody(dm, sub)
        return jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b, mode="drop"), st, new)

    st = lax.while_loop(lambda st: jnp.any(pending(st)), bstep, st)
    _, c, R, done, _, acc, imp, _, _ = st
    d = dmesh + jnp.where(sw, R * form.beta, 0.0)
    w = jnp.concatenate([c, jnp.ones((B, 1), dtype), d], axis=1)
    iota = jax.vmap(lambda r: _flat(form, r))(R)
    z_end = _contract(Zend_i[iota], w)
    return z_end, R, acc, imp, ~done


def _start_regions(form, tab, z, dmesh, R_prev):
    """The regions at the start of a mesh from the state (with the mesh's new δ), except on
    a boundary (within _ON), where the previous region stays if it is one of its sides."""
    meshed = jnp.asarray(form.meshed, z.dtype)
    u0 = jnp.sum(z[:, None, :form.n] * form.a, axis=-1) - meshed * tab.e0 - dmesh
    beta = form.beta
    R = jnp.where(u0 > beta, 1, jnp.where(u0 < -beta, -1, 0))
    on = (((jnp.abs(u0 - beta) <= _ON) & (R_prev != -1))
          | ((jnp.abs(u0 + beta) <= _ON) & (R_prev != 1)))
    R = jnp.where(on, R_prev, R)
    return jnp.where(jnp.asarray(form.switching), R, 1)


def _mesh(form, tab, z, k, R_prev, max_kinks, record=False):
    """One mesh of a batch z (B, 2n) from mesh k (B,): (z, R, time (B, C, 3), impacts (B, C),
    overflow (B,)[, (states, regions) at every substep start])."""
    delta = form.mesh.mesh_error(k)  # (B,)
    dmesh = jnp.asarray(form.meshed, z.dtype) * delta[:, None]
    R0 = _start_regions(form, tab, z, dmesh, R_prev)
    imp0 = ((R_prev == 0) & (R0 != 0)).astype(int)

    def sub(carry, xs):
        z, R, acc, imp, ovf = carry
        z1, R1, a1, i1, o1 = _substep(form, xs, tab.h, dmesh, z, R, max_kinks)
        return (z1, R1, acc + a1, imp + i1, ovf | o1), ((z, R) if record else None)

    B = z.shape[0]
    carry0 = (z, R0, jnp.zeros((B, form.C, 3), z.dtype), imp0, jnp.zeros(B, bool))
    out, rec = lax.scan(sub, carry0, (tab.Z, tab.Zend, tab.E, tab.B))
    return (*out, rec) if record else out


def _update(status, z1, ovf, bound):
    finite = jnp.all(jnp.isfinite(z1), axis=-1)
    big = jnp.any(jnp.abs(z1) > bound, axis=-1)
    new = jnp.where(~finite, NONFINITE, jnp.where(big, DIVERGED,
                                                  jnp.where(ovf, EVENT_OVERFLOW, OK)))
    return jnp.where(status == OK, new, status)


def form_iterate(form: Form, tab: FormTables, z0, start, n: int, solver: Solver,
                 last_only: bool = True):
    """n meshes of a batch z0 (B, 2n) from mesh ``start`` (scalar or (B,)): (z, status,
    contact, impacts). With ``last_only``: z (B, 2n) after n meshes, contact (B, C, 3) the
    time fractions over the n meshes, impacts (B, C) in all; else per mesh: z (B, n, 2n)
    (the states after each mesh), contact (B, n, C, 3), impacts (B, n, C). A failed
    trajectory is NaN from its failure on, flagged in status, and never touches the rest."""
    B = z0.shape[0]
    start = jnp.broadcast_to(jnp.asarray(start), (B,))
    T = form.mesh.T
    st0 = jnp.where(jnp.all(jnp.isfinite(z0), axis=-1), OK, NONFINITE)
    R0 = jnp.ones((B, form.C), int)

    def step(carry, i):
        z, R, st, acc, imp = carry
        zin = jnp.where((st == OK)[:, None], z, 0.0)
        z1, R1, a1, i1, o1 = _mesh(form, tab, zin, start + i, R, solver.max_kinks)
        st = _update(st, z1, o1, solver.bound)
        z1 = jnp.where((st == OK)[:, None], z1, jnp.nan)
        carry = (z1, R1, st, acc + a1, imp + i1)
        return carry, (None if last_only else (z1, a1 / T, i1))

    carry0 = (z0, R0, st0, jnp.zeros((B, form.C, 3), z0.dtype), jnp.zeros((B, form.C), int))
    if last_only:  # a traced trip count: one compiled loop serves every n
        z, _, st, acc, imp = lax.fori_loop(0, n, lambda i, c: step(c, i)[0], carry0)
        return z, st, acc / (jnp.maximum(n, 1) * T), imp
    (z, _, st, acc, imp), per = lax.scan(step, carry0, jnp.arange(n))
    zs, fr, im = per
    return jnp.moveaxis(zs, 0, 1), st, jnp.moveaxis(fr, 0, 1), jnp.moveaxis(im, 0, 1)


def form_dense(form: Form, tab: FormTables, z0, start, n: int, solver: Solver):
    """States and regions at the start of every substep of n meshes of a batch z0 (B, 2n):
    (z (B, n·N, 2n), R (B, n·N, C), status (B,), z_end (B, 2n)) with N the substeps."""
    B = z0.shape[0]
    start = jnp.broadcast_to(jnp.asarray(start), (B,))
    st0 = jnp.where(jnp.all(jnp.isfinite(z0), axis=-1), OK, NONFINITE)

    def step(carry, i):
        z, R, st = carry
        zin = jnp.where((st == OK)[:, None], z, 0.0)
        z1, R1, _, _, o1, (zs, Rs) = _mesh(form, tab, zin, start + i, R, solver.max_kinks,
                                           record=True)
        st = _update(st, z1, o1, solver.bound)
        z1 = jnp.where((st == OK)[:, None], z1, jnp.nan)
        return (z1, R1, st), (zs, Rs)

    (z, _, st), (zs, Rs) = lax.scan(step, (z0, jnp.ones((B, form.C), int), st0), jnp.arange(n))
    # (n, N, B, ·) -> (B, n·N, ·)
    zs = jnp.moveaxis(zs.reshape((-1,) + zs.shape[2:]), 0, 1)
    Rs = jnp.moveaxis(Rs.reshape((-1,) + Rs.shape[2:]), 0, 1)
    return zs, Rs, st, z


def single_form(model: Model) -> Form:
    """The single mesh of MODEL.md §2 as a clearance system: one coordinate, one clearance
    (the specialised engine of `gearjax._core.engine` is faster; the tests check the two
    against each other)."""
    one = jnp.ones(1, dtype=jnp.result_type(float))
    return Form(mesh=model, mass=one, a=one[None], stiff=one, damp=2 * model.zeta * one,
                beta=one, fdir=one, meshed=(True,), switching=(True,), names=("mesh",))


def iterate_system(obj, y0, n: int, start=0, last_only: bool = False, solver=None):
    """`gj.iterate` for a clearance system of several coordinates (``obj.form()``: a
    `gj.RotorBearing`): y0 (2n,) or (B, 2n) at the start of mesh ``start``; returns a
    `gj.Iterates` with states (…, [n,] 2n), status, contact (…, [n,] C, 3) and impacts
    (…, [n,] C), one row per clearance that switches (a clearance without play has none)."""
    from .engine import Iterates

    form = obj.form()
    solver = Solver() if solver is None else solver
    if solver.switch != "exact":
        raise ValueError(f"solver.switch = {solver.switch!r}: a {type(obj).__name__} has the "
                         "exact clearance engine only ('exact')")
    if solver.substeps is None:
        solver = dataclasses.replace(solver, substeps=form_substeps(form))
    y0 = jnp.asarray(y0, dtype=jnp.result_type(float))
    d = 2 * form.n
    if y0.shape[-1:] != (d,) or y0.ndim not in (1, 2):
        raise ValueError(f"y0 must be a state of a {type(obj).__name__} of shape ({d},) or a "
                         f"batch (B, {d}); got shape {y0.shape}")
    if y0.ndim == 1 and not _validate.is_traced(y0) and not np.all(np.isfinite(y0)):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0)}")
    single = y0.ndim == 1
    yb = y0[None] if single else y0
    z, st, fr, imp = iterate_jit(form, yb, jnp.asarray(start),
                                  jnp.asarray(n) if last_only else int(n), bool(last_only),
                                  solver)
    sel = np.flatnonzero(form.switching)
    fr, imp = fr[..., sel, :], imp[..., sel]
    out = (z, st, fr, imp)
    if single:
        out = tuple(a[0] for a in out)
    return Iterates(*out)


@eqx.filter_jit
def iterate_jit(form, y, start, n, last_only, solver):
    """`form_iterate` with its tables, compiled; the batch y (B, 2n) (and a start per
    trajectory (B,)) spread over the devices (`gearjax._core.engine.sharded`: each device
    builds the tables and runs its slice, so results equal the one-device run)."""
    from .engine import sharded

    traced_n = (n,) if isinstance(n, jax.Array) else ()

    def run(yy, ss, form_, *nn):
        tab = form_tables(form_, solver.substeps)
        return form_iterate(form_, tab, yy, ss, nn[0] if nn else n, solver, last_only)

    # the start of each trajectory travels with it (one value or one per trajectory)
    return sharded(run, (y, jnp.broadcast_to(start, y.shape[:1])), (form, *traced_n))


_engine._CLEARANCE[:] = [iterate_system]  # `gj.iterate` and `gj.mesh_map` hand a pair here
