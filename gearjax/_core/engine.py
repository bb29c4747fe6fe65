"""The mesh-to-mesh integrator: micro map, macro map, iterates and dense trajectories.

How the exact switch is made fast (MODEL.md §1–3)
-------------------------------------------------
Between kinks the equation is *linear*: in forward (R = +1) and back-side (R = −1) contact

    x'' + 2ζx' + k(s) x = F(s) + k(s) e(s) + k(s) (δ_k + R),

and in lost contact (R = 0) x'' + 2ζx' = F(s). Its coefficients depend only on the time
s since the mesh began and on the model, not on the state, and they repeat every mesh.
So each mesh is cut into ``substeps`` equal intervals and, once per model, the
fundamental matrix Φ(s) and two particular solutions (p for the forcing F + k e, q for
the unit load k) of both linear systems are computed on each interval by Chebyshev
collocation and stored as degree-12 polynomials in the local time t ∈ [−1, 1]. The state
of a trajectory in region R is then y(t) = Φ_R(t) c + p_R(t) + (δ_k + R) q_R(t) for a
coefficient vector c; the contact variable u = x − e − δ_k is an explicit polynomial, and
the first time it reaches a region boundary (u = ±1) is found by sampling u and u' at a
few points, refining any interior extremum, and a bracketed Newton iteration to machine
precision. For a batch of states, a cheap exact test runs first on every trajectory: the
Bernstein coefficients of u on the interval (linear in the state, tabulated) bound u, and
when they all lie inside the current region the interval holds no kink; only the others go
through the kink search, compacted into a sub-batch. After a kink the same hull, subdivided at
the kink time (de Casteljau), proves the rest of the interval kink-free in most cases, so a
trajectory needs one search pass per kink rather than one more to find nothing. At a kink
the state is continuous (the force is), so the new region's c follows from the state there;
no step ever crosses a kink or a mesh boundary. The
per-trajectory work is a few short polynomial evaluations per interval, shared
coefficient tables serve the whole batch, and the result is exact to the collocation
accuracy (about 1e-12).

The smoothed switch (``Solver(switch="smooth")``) replaces f by f_ε and integrates the
now smooth, nonlinear equation with a fixed-step diffrax solver, which is reverse-mode
differentiable (for ``jax.grad`` with respect to the model).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import validate as _validate
from .model import Model
from .status import Status

__all__ = ["Solver", "Iterates", "Trajectory", "mesh_map", "iterate", "macro_map", "simulate",
           "auto_substeps"]
# the engine's internal API: what the other layers (the systems, the analyses, the fit) build
# on, re-exported with the rest of it by `gearjax.internal` (may change between minor versions)
__internal__ = ["Tables", "tables", "resolve", "check_state", "finite_single", "iterate_jit",
                "iterate_impl", "mesh_count", "window", "dense", "dense_smooth", "sharded",
                "devices", "inside_manual_mesh", "pow2ceil"]

# status codes, per trajectory: plain ints in the device programs, named by `Status`
OK, DIVERGED, NONFINITE, EVENT_OVERFLOW = (int(Status.OK), int(Status.DIVERGED),
                                           int(Status.NONFINITE), int(Status.EVENT_OVERFLOW))

FORWARD, LOST, BACK = 1, 0, -1

_DEG = 12
_D = _DEG + 1
_M = 4  # sampling subintervals per substep for locating kinks
_NEWTON = 60  # most Newton iterations for one kink (bisections of [−1, 1] to 1e-15: 51)
_ON = 1e-12  # u within this of a boundary at the start of a kink search: on it (see `_substep`)
_COMPACT = 4  # sub-batch size B // _COMPACT for the extra kink passes

# Chebyshev–Lobatto nodes on [-1, 1] (ascending) and the maps nodes <-> monomial coefficients.
_T = -np.cos(np.pi * np.arange(_D) / _DEG)
_VMINV = np.linalg.inv(np.vander(_T, _D, increasing=True))
# Picard integration matrix: S[i, l] = ∫_{-1}^{t_i} ℓ_l(t) dt for the Lagrange basis ℓ_l.
_POW_INT = np.array([[(ti ** (m + 1) - (-1.0) ** (m + 1)) / (m + 1) for m in range(_D)]
                     for ti in _T])
_S = _POW_INT @ _VMINV

# Monomial coefficients in t ∈ [−1, 1] -> Bernstein coefficients on the same interval; the
# Bernstein coefficients bound the polynomial (convex hull), which gives a cheap, exact
# test that a substep holds no kink.
_BERN = np.array([[sum(math.comb(j, k) / math.comb(_DEG, k) * math.comb(i, k) * 2.0 ** k
                       * (-1.0) ** (i - k)
                       for k in range(min(i, j) + 1)) for i in range(_D)] for j in range(_D)])

_TRACES = {"iterate": 0, "simulate": 0}  # tracing counter, for the no-retrace tests
# filled by gearjax._core.clearance on import: its `iterate_system`, which `iterate` hands a
# clearance system of several coordinates (kept out of this module's imports: the clearance
# engine imports this one)
_CLEARANCE: list = []


class Solver(eqx.Module):
    """How the engine integrates. All fields are static (changing them recompiles).

    **Fields:**
    - ``switch``: ``"exact"`` (default; kinks located, exact to ~1e-12) or ``"smooth"``
      (the smoothed switch f_ε of MODEL.md §1, for reverse-mode gradients).
    - ``substeps``: intervals per mesh for the exact switch; ``None`` picks a power of two
      from Ω and the highest harmonic so each interval spans at most one radian of the
      fastest motion (8 for the seed case at Ω = 1). Give it explicitly when Ω is traced or
      swept widely (e.g. under ``vmap`` over Ω use the value for the smallest Ω).
    - ``smooth_width``: ε of the smoothed switch, in units of b.
    - ``smooth_steps``: fixed steps per mesh of the smooth-switch solver (Tsit5).
    - ``bound``: a state with |x̄| or |x̄'| above this is flagged diverged.
    - ``max_kinks``: most kinks located within one substep before the trajectory is flagged.
    """

    switch: str = eqx.field(static=True, default="exact")
    substeps: int | None = eqx.field(static=True, default=None)
    smooth_width: float = eqx.field(static=True, default=0.05)
    smooth_steps: int = eqx.field(static=True, default=128)
    bound: float = eqx.field(static=True, default=1e6)
    max_kinks: int = eqx.field(static=True, default=16)

    def __check_init__(self):
        if self.switch not in ("exact", "smooth"):
            raise ValueError(f"switch must be 'exact' or 'smooth', got {self.switch!r}")
        if self.substeps is not None and (int(self.substeps) != self.substeps or self.substeps < 1):
            raise ValueError(f"substeps must be a positive integer or None, got {self.substeps!r}")
        if not self.smooth_width > 0:
            raise ValueError(f"smooth_width must be > 0 (units of b), got {self.smooth_width!r}")
        if int(self.smooth_steps) != self.smooth_steps or self.smooth_steps < 1:
            raise ValueError(f"smooth_steps must be a positive integer, got {self.smooth_steps!r}")
        if not self.bound > 0:
            raise ValueError(f"bound must be > 0, got {self.bound!r}")


class Iterates(NamedTuple):
    """Micro-section states and what happened on the way.

    - ``y``: states y_{start+1} … y_{start+n}, shape (n, 2) (x̄, x̄'); or the last one, (2,).
      States from the mesh where a trajectory failed onwards are NaN.
    - ``status``: a `gj.Status` code per trajectory: 0 ok, 1 diverged, 2 non-finite, 3 too
      many kinks in one substep (`gj.status_names` gives the words).
    - ``contact``: fraction of each mesh's time in (forward, lost, back-side) contact,
      shape (n, 3); with ``last_only`` the fractions over all n meshes, (3,).
    - ``impacts``: entries into contact (lost → forward or back) per mesh, (n,); or total.
    """

    y: jax.Array
    status: jax.Array
    contact: jax.Array
    impacts: jax.Array


class Trajectory(NamedTuple):
    """A dense trajectory: ``tau`` (nondimensional time), ``x`` (x̄), ``v`` (x̄'),
    ``contact`` (+1 forward, 0 lost, −1 back-side) per sample, ``mesh`` index per sample,
    ``status`` as in `Iterates`."""

    tau: jax.Array
    x: jax.Array
    v: jax.Array
    contact: jax.Array
    mesh: jax.Array
    status: jax.Array


def pow2ceil(x: float) -> int:
    """The smallest power of two >= x (1 for x <= 1): padded batch sizes, few shapes."""
    return 1 << max(0, math.ceil(math.log2(max(x, 1.0))))


def auto_substeps(model: Model) -> int:
    """Substeps per mesh chosen from Ω and the harmonics (see `Solver.substeps`)."""
    if _validate.is_traced((model.Omega, model.kappa)):
        warnings.warn(
            "Solver.substeps=None with a traced Ω or κ (the model is an argument of jit/vmap): "
            "using 64 substeps per mesh, which is safe but slow. Pass "
            "solver=gj.Solver(substeps=...) (e.g. gj.auto_substeps(model) for the smallest Ω) "
            "or close over a concrete model.", stacklevel=4)
        return 64
    # numpy, not jnp: inside an outer jax.jit even concrete leaves would be staged out
    Omega = float(np.asarray(model.Omega))
    kmax = 1.0 + float(np.sum(np.abs(np.asarray(model.kappa))))
    n_h = max(model.kappa.shape[0], model.e.shape[0], model.f.shape[0], 1)
    w_max = max(math.sqrt(kmax), n_h * Omega)
    T = 2 * math.pi / Omega
    return int(min(max(pow2ceil(T * w_max / 1.0), 4), 4096))


def resolve(model: Model, solver: Solver | None) -> tuple[Model, Solver]:
    """(the engine's view of ``model``, the solver with its substeps chosen): ``solver``
    defaults to `Solver()`; a `gj.Model` is required (a TypeError otherwise); a concrete
    model's leaves lose their weak types (new values never retrace); r is set to 0 (see
    `_engine_view`)."""
    if solver is None:
        solver = Solver()
    if not isinstance(model, Model):
        raise TypeError("model must be a gj.Model (use GearPair.nondim()), got "
                        f"{type(model).__name__}")
    if not _validate.is_traced(model):
        # strip weak types (a leaf set from a Python float) so new values never retrace
        model = jax.tree_util.tree_map(
            lambda x: x if isinstance(x, jax.Array) and not x.weak_type
            else jnp.asarray(x, dtype=jnp.result_type(x)), model)
    if solver.switch == "exact" and solver.substeps is None:
        solver = dataclasses.replace(solver, substeps=auto_substeps(model))
    return _engine_view(model), solver


def _engine_view(model: Model) -> Model:
    """The model with its static combination period set to 0. The integrator never uses r
    (the mesh errors come from Zp, Zg and the deviations), so models that differ only in r
    share one compiled engine."""
    if model.r == 0:
        return model
    view = copy.copy(model)
    object.__setattr__(view, "r", 0)
    return view


# ---------------------------------------------------------------------------------------
# Coefficient tables (shared by every trajectory of a model)
# ---------------------------------------------------------------------------------------
class Tables(NamedTuple):
    """The coefficient tables of a model's mesh (`tables`): shared by every trajectory."""

    rows: jax.Array  # (N, 2, 8, D): [lost, contact] × (Φ00 Φ01 Φ10 Φ11 p0 p1 q0 q1) coefficients
    end: jax.Array  # (N, 2, 8): the same rows at t = 1
    ecoef: jax.Array  # (N, D): e(s) coefficients
    bern: jax.Array  # (N, 2, 4, D): Bernstein coefficients of the x rows Φ00, Φ01, p0, q0
    ebern: jax.Array  # (N, D): Bernstein coefficients of e(s)
    h: jax.Array  # substep length in τ
    e0: jax.Array  # e at the start of a mesh


def _gauss_jordan(A, B):
    """Solve A X = B for small dense systems batched over leading axes, with partial pivoting.

    Plain XLA operations on purpose: in one executable with the kink loops, the LAPACK
    custom call behind ``jnp.linalg.solve`` was seen to deadlock XLA:CPU intermittently
    (jax 0.10.2, 2 cores).
    """
    n = A.shape[-1]
    M = jnp.concatenate([A, B], axis=-1)
    rows = jnp.arange(n)
    at = lambda X, j, axis: lax.dynamic_index_in_dim(X, j, axis=axis, keepdims=False)  # noqa: E731

    def step(j, M):  # a loop, not unrolled: one copy of the step to compile, same numbers
        col = jnp.abs(at(M, j, -1)) * (rows >= j)
        p = jnp.argmax(col, axis=-1)
        onehot_p = (rows == p[..., None]).astype(M.dtype)
        onehot_j = (rows == j).astype(M.dtype)
        row_p = jnp.einsum("...r,...rc->...c", onehot_p, M)
        row_j = at(M, j, -2)
        # swap rows j and p
        M = (M + onehot_j[..., :, None] * (row_p - row_j)[..., None, :]
             + onehot_p[..., :, None] * (row_j - row_p)[..., None, :]
             * (1 - onehot_j[..., :, None]))
        Mj = at(M, j, -2)
        pivot = Mj / at(Mj, j, -1)[..., None]
        factor = at(M, j, -1) - onehot_j
        M = M - factor[..., :, None] * pivot[..., None, :]
        return lax.dynamic_update_index_in_dim(M, pivot, j, axis=-2)

    M = lax.fori_loop(0, n, step, M)
    return M[..., n:]


def tables(model: Model, n_sub: int) -> Tables:
    """The coefficient tables of one mesh of ``model`` in ``n_sub`` substeps (pure, traced
    with the model): build them once before a loop of many `iterate_impl` or `dense` calls."""
    dtype = jnp.result_type(float)
    h = model.T / n_sub
    t = jnp.asarray(_T, dtype)
    s = (jnp.arange(n_sub, dtype=dtype)[:, None] + (t[None, :] + 1.0) / 2.0) * h  # (N, D)
    k = model.stiffness(s)
    e = model.te(s)
    F = model.force(s)
    S = (h / 2.0) * jnp.asarray(_S, dtype)
    eye = jnp.eye(_D, dtype=dtype)
    ones = jnp.ones((n_sub, _D), dtype)
    zeros = jnp.zeros((n_sub, _D), dtype)

    def system(K, forcing_p, forcing_q):
        # Picard collocation: X = x0 + S V,  V = v0 + S(−2ζ V − K X + b). Eliminating X,
        # (I + 2ζ S + S K S) V = v0 1 − x0 S K 1 + S b, then X = x0 1 + S V.
        SK = S[None] * K[:, None, :]  # (N, D, D)
        A = eye + 2 * model.zeta * S + jnp.einsum("nil,lm->nim", SK, S)
        Sb = lambda b: jnp.einsum("il,nl->ni", S, b)  # noqa: E731
        rhs = jnp.stack([-SK.sum(-1), ones, Sb(forcing_p), Sb(forcing_q)], axis=-1)  # (N, D, 4)
        return A, rhs

    def rows_of(V):
        x0 = jnp.asarray([1.0, 0.0, 0.0, 0.0], dtype)
        X = x0 + jnp.einsum("il,nlc->nic", S, V)
        vals = jnp.stack([X[..., 0], X[..., 1], V[..., 0], V[..., 1],
                          X[..., 2], V[..., 2], X[..., 3], V[..., 3]], axis=1)  # (N, 8, D)
        return jnp.einsum("ml,nrl->nrm", jnp.asarray(_VMINV, dtype), vals)

    # both regions' systems in one elimination (one copy of it to compile; the pivoting is
    # elementwise and its row selection exact, so the numbers are those of two)
    (Ac, bc), (Al, bl) = system(k, F + k * e, k), system(zeros, F, zeros)
    V = _gauss_jordan(jnp.stack([Ac, Al]), jnp.stack([bc, bl]))
    contact, lost = rows_of(V[0]), rows_of(V[1])
    rows = jnp.stack([lost, contact], axis=1)
    ecoef = jnp.einsum("ml,nl->nm", jnp.asarray(_VMINV, dtype), e)
    B = jnp.asarray(_BERN, dtype)
    bern = jnp.einsum("jm,nrcm->nrcj", B, rows[:, :, jnp.array([0, 1, 4, 6]), :])
    return Tables(rows=rows, end=rows.sum(-1), ecoef=ecoef, bern=bern,
                  ebern=jnp.einsum("jm,nm->nj", B, ecoef), h=h, e0=model.te(0.0))


# ---------------------------------------------------------------------------------------
# Polynomials in t ∈ [−1, 1], coefficients in increasing powers along the last axis
# ---------------------------------------------------------------------------------------
def _region(u):
    return jnp.where(u > 1.0, FORWARD, jnp.where(u < -1.0, BACK, LOST))


# ---------------------------------------------------------------------------------------
# One substep, one trajectory, exact switch
# ---------------------------------------------------------------------------------------
def _hz(c, t):
    """Horner on a polynomial stored as a tuple of coefficients (scalars per trajectory)."""
    y = c[-1]
    for ci in c[-2::-1]:
        y = y * t + ci
    return y


def _hz_d(c, t):
    y, dy = c[-1], 0.0
    for ci in c[-2::-1]:
        dy = dy * t + y
        y = y * t + ci
    return y, dy


def _hz_dd(c, t):
    y, dy, ddy = c[-1], 0.0, 0.0
    for ci in c[-2::-1]:
        ddy = ddy * t + 2.0 * dy
        dy = dy * t + y
        y = y * t + ci
    return y, dy, ddy


def _rest_is_clear(bern_j, ebern_j, delta, c0, c1, R, t0, tol=1e-10):
    """Exact test that u stays inside region R on (t0, 1] of a substep, for a trajectory
    that has just entered R at t0 (so u(t0) sits on a boundary, within ``tol``).

    The Bernstein coefficients of u on [−1, 1] (linear in c, tabulated) are subdivided at
    t0 by de Casteljau's algorithm; those of [t0, 1] bound u there (convex hull). The first
    of them is u(t0) itself, allowed on the boundary; all others must lie strictly inside.
    """
    isL = R == LOST
    sig = delta + R
    bl = lambda r, i: jnp.where(isL, bern_j[0, r, i], bern_j[1, r, i])  # noqa: E731
    b = [bl(0, i) * c0 + bl(1, i) * c1 + bl(2, i) + sig * bl(3, i) - ebern_j[i] - delta
         for i in range(_D)]
    lam = (t0 + 1.0) / 2.0
    right = [b[-1]]
    while len(b) > 1:
        b = [bi + lam * (bj - bi) for bi, bj in zip(b[:-1], b[1:])]
        right.append(b[-1])
    right = right[::-1]  # right[0] = u(t0), right[-1] = u(1)
    lo, hi = right[1], right[1]
    for r in right[2:]:
        lo, hi = jnp.minimum(lo, r), jnp.maximum(hi, r)
    u0 = right[0]
    fwd = (lo > 1.0) & (u0 > 1.0 - tol)
    back = (hi < -1.0) & (u0 < -1.0 + tol)
    lost = (lo > -1.0) & (hi < 1.0) & (u0 > -1.0 - tol) & (u0 < 1.0 + tol)
    return jnp.where(R == FORWARD, fwd, jnp.where(R == BACK, back, lost))


def _substep(rows_j, end_j, ecoef_j, bern_j, ebern_j, h, delta, y, R, max_kinks, batched=False):
    """Advance one trajectory over one substep; returns (y_end, R_end, time[3], impacts, overflow).

    Written with scalars and Python-unrolled loops on purpose: under ``vmap`` every
    quantity becomes one flat array over the batch, which XLA fuses into a few loops.
    It is one function (and its ``body`` one loop body) of more than 80 lines on purpose:
    the kink search, the region switch and the polynomial updates share dozens of scalars
    per trajectory that would otherwise travel between functions as tuples through the
    while loop's carry; the engine is the product's hot path (its accuracy and batch rate
    are pinned by tests/test_engine.py and benchmarks/engine.py), so it stays one piece.
    """
    dtype = y.dtype

    def sel(isL, r):
        """Row r of the region's table as a tuple of coefficients."""
        return tuple(jnp.where(isL, rows_j[0, r, i], rows_j[1, r, i]) for i in range(_D))

    def combo(isL, row, c0, c1, sig):
        """Coefficients of x (row 0) or x' (row 1): Φ_{row,0} c0 + Φ_{row,1} c1 + p + σ q.
        In lost contact the q rows are zero, so σ drops out there."""
        f0, f1, p, q = (sel(isL, r) for r in (2 * row, 2 * row + 1, 4 + row, 6 + row))
        return tuple(f0[i] * c0 + f1[i] * c1 + p[i] + sig * q[i] for i in range(_D))

    def cond(st):
        tc, c0, c1, R, done, n, acc, imp = st
        return (~done) & (n < max_kinks)

    def body(st):
        tc, c0, c1, R, done, n, acc, imp = st
        isL = R == LOST
        sig = delta + R
        # u(t) = x(t) − e(t) − δ as a polynomial in t. The kink search runs on values without
        # tangents: the state after a kink does not depend on the kink time to first order
        # (the force is continuous there, so both regions' solutions have the same slope at
        # the kink), and differentiating through the search is ill-conditioned at grazing.
        ux_s = combo(isL, 0, lax.stop_gradient(c0), lax.stop_gradient(c1), lax.stop_gradient(sig))
        U = tuple(lax.stop_gradient(ux_s[i] - ecoef_j[i] - (delta if i == 0 else 0.0))
                  for i in range(_D))
        # materialise U once: otherwise XLA re-derives it inside every fused consumer
        Ua = jnp.stack(U)
        Uc = lambda: tuple(Ua[i] for i in range(_D))  # noqa: E731  (read inside loops)
        span = 1.0 - tc
        enA, sA = R >= 0, jnp.where(R == FORWARD, -1.0, 1.0)
        enB, sB = R <= 0, jnp.where(R == LOST, -1.0, 1.0)
        # The boundary the trajectory sits on at tc (it has just crossed it, or the substep
        # starts on it) is searched on Q, u(t) − u(tc) = (t − tc) Q(t) (synthetic division
        # at tc): next to tc, u − 1 is at rounding level and its sign noise (u at tc from
        # the new region's coefficients is off the boundary by ~1e-15, and the crossing
        # just made is re-found 1e-15/|u'| later, very late near a grazing, where u' → 0),
        # while Q(tc) = u'(tc) says which way the trajectory moves. The roots of Q are those
        # of u − u(tc) other than tc itself: the crossing just made is never found again,
        # and a shallow contact episode is one entry and one exit, however shallow.
        hq = [U[-1]]
        for ci in U[-2::-1]:
            hq.append(ci + tc * hq[-1])
        Qa = jnp.stack(hq[-2::-1] + [jnp.zeros_like(tc)])  # Q's coefficients, padded to _D
        # (after a kink, n > 0: the boundary just crossed, the nearer one)
        dA = enA & (((n > 0) & (hq[-1] > 0)) | (jnp.abs(hq[-1] - 1.0) <= _ON))  # hq[-1] = u(tc)
        dB = enB & (((n > 0) & (hq[-1] < 0)) | (jnp.abs(hq[-1] + 1.0) <= _ON))

        # subintervals from the last to the first, so that the earliest crossing wins
        def scan_sub(i, st):
            ub, db, hasA, loA, hiA, tA, hasB, loB, hiB, tB = st
            m = _M - 1 - i
            a = tc + span * (m / _M)
            b = tc + span * ((m + 1) / _M)
            Uloc = Uc()
            ua, da = _hz_d(Uloc, a)
            ext = (da * db) < 0
            tpk = a + (b - a) * da / jnp.where(ext, da - db, 1.0)
            tpk = jnp.where(ext, tpk, 0.5 * (a + b))
            _, d1, d2 = _hz_dd(Uloc, tpk)
            tpk = jnp.clip(tpk - d1 / jnp.where(d2 != 0, d2, 1.0), a, b)
            upk = _hz(Uloc, tpk)
            # u(tpk) − u(tc) without cancellation, for the boundary at tc on the first
            # subinterval (the one that starts at tc)
            qpk = (tpk - tc) * _hz(tuple(Qa[j] for j in range(_D - 1)), tpk)
            lo = a + jnp.where(m == 0, 1e-12, 0.0)
            out = []
            for en, s_, lvl, dfl, has_, lo_, hi_, t_ in ((enA, sA, 1.0, dA, hasA, loA, hiA, tA),
                                                         (enB, sB, -1.0, dB, hasB, loB, hiB, tB)):
                wa, wb, wpk = s_ * (ua - lvl), s_ * (ub - lvl), s_ * (upk - lvl)
                on = dfl & (m == 0)
                wa = jnp.where(on, 0.0, wa)
                wpk = jnp.where(on, s_ * qpk, wpk)
                end_out = wb > 0
                pk_out = ext & (s_ * da > 0) & (wpk > 0) & ~end_out
                flag = en & (end_out | pk_out)
                hi = jnp.where(end_out, b, tpk)
                whi = jnp.where(end_out, wb, wpk)
                wlo = jnp.minimum(wa, 0.0)
                t_est = lo + (hi - lo) * (-wlo) / jnp.maximum(whi - wlo, 1e-300)
                # an excursion past the boundary at an extremum: the parabola through the
                # extremum, whose root is close when the excursion is shallow (there the
                # secant point sits next to the extremum, where u' → 0 and Newton's steps
                # leave the bracket)
                t_par = tpk - jnp.sqrt(jnp.maximum(2.0 * wpk, 0.0) / jnp.maximum(-s_ * d2, 1e-300))
                t_est = jnp.where(pk_out, jnp.clip(t_par, lo, hi), t_est)
                out += [has_ | flag, jnp.where(flag, lo, lo_), jnp.where(flag, hi, hi_),
                        jnp.where(flag, t_est, t_)]
            return (ua, da, *out)

        u1, d1 = _hz_d(U, 1.0)
        one = jnp.ones_like(tc)
        st = (u1, d1, jnp.asarray(False), one, one, one, jnp.asarray(False), one, one, one)
        _, _, hasA, loA, hiA, tA, hasB, loB, hiB, tB = lax.fori_loop(0, _M, scan_sub, st)
        useA = hasA & (~hasB | (tA <= tB))
        has = hasA | hasB
        s_w = jnp.where(useA, sA, sB)
        lvl = jnp.where(useA, 1.0, -1.0)
        lo = jnp.where(useA, loA, loB)
        hi = jnp.where(useA, hiA, hiB)
        t = jnp.where(useA, tA, tB)
        # Newton on u − 1 (or u + 1), or on Q for the boundary at tc
        dfl = jnp.where(useA, dA, dB)
        Na = jnp.where(dfl, Qa, Ua - lvl * (jnp.arange(_D) == 0))

        # bracketed Newton (a step leaving the bracket is a bisection) to convergence: a
        # crossing next to a tangency is a near-double root, where Newton's steps only halve
        def newton(st):
            t, lo, hi, k, _ = st
            u, du = _hz_d(tuple(Na[i] for i in range(_D)), t)
            w = s_w * u
            lo = jnp.where(w <= 0, t, lo)
            hi = jnp.where(w > 0, t, hi)
            tn = t - w / (s_w * du)
            tn = jnp.where((tn >= lo) & (tn <= hi), tn, 0.5 * (lo + hi))
            return tn, lo, hi, k + 1, (jnp.abs(tn - t) > 1e-15) & (w != 0)

        t, lo, hi, _, _ = lax.while_loop(lambda st: st[4] & (st[3] < _NEWTON), newton,
                                         (t, lo, hi, jnp.asarray(0), has))
        t_star = lax.stop_gradient(jnp.clip(t, tc, 1.0))

        # state at the kink, then the new region's coefficients
        x_star = _hz(combo(isL, 0, c0, c1, sig), t_star)
        v_star = _hz(combo(isL, 1, c0, c1, sig), t_star)
        R_new = jnp.where(useA, jnp.where(R == FORWARD, LOST, FORWARD),
                          jnp.where(R == BACK, LOST, BACK))
        isLn = R_new == LOST
        f00, f01, f10, f11, p0, p1, q0, q1 = (_hz(sel(isLn, r), t_star) for r in range(8))
        sig_n = delta + R_new
        r0 = x_star - (p0 + sig_n * q0)
        r1 = v_star - (p1 + sig_n * q1)
        det = f00 * f11 - f01 * f10
        n0 = (f11 * r0 - f01 * r1) / det
        n1 = (-f10 * r0 + f00 * r1) / det

        t_end = jnp.where(has, t_star, 1.0)
        dt = (t_end - tc) * h / 2.0
        acc = acc + dt * jnp.stack([R == FORWARD, R == LOST, R == BACK]).astype(dtype)
        imp = imp + (has & (R == LOST)).astype(imp.dtype)
        # Is the rest of the interval, [t*, 1] in the new region, provably free of kinks?
        # Then this trajectory is done now instead of after one more search pass that would
        # find nothing (same state, same time fractions, bit for bit).
        clear = has & _rest_is_clear(bern_j, ebern_j, delta, lax.stop_gradient(n0),
                                     lax.stop_gradient(n1), R_new, t_star)
        acc = acc + jnp.where(clear, (1.0 - t_star) * h / 2.0, 0.0) * jnp.stack(
            [R_new == FORWARD, R_new == LOST, R_new == BACK]).astype(dtype)
        return (jnp.where(has, t_star, tc), jnp.where(has, n0, c0), jnp.where(has, n1, c1),
                jnp.where(has, R_new, R), ~has | clear, n + has.astype(n.dtype), acc, imp)

    if not batched:
        st0 = (jnp.asarray(-1.0, dtype), y[0], y[1], R, jnp.asarray(False), jnp.asarray(0),
               jnp.zeros(3, dtype), jnp.asarray(0, int))
        st = lax.while_loop(cond, body, st0)
    else:
        # A batch of states sharing one model: the first pass runs on every trajectory;
        # further passes only on those still inside the interval, compacted into a
        # sub-batch of size K, so a kink costs work only where it happens.
        B = y.shape[0]
        K = max(1, B // _COMPACT)
        def quick(c0, c1, R):
            """Exact no-kink test on the whole substep from the Bernstein hull of u."""
            isL = R == LOST
            sig = delta + R
            bl = lambda r, i: jnp.where(isL, bern_j[0, r, i], bern_j[1, r, i])  # noqa: E731
            ub = [bl(0, i) * c0 + bl(1, i) * c1 + bl(2, i) + sig * bl(3, i) - ebern_j[i] - delta
                  for i in range(_D)]
            lo, hi = ub[0], ub[0]
            for b in ub[1:]:
                lo, hi = jnp.minimum(lo, b), jnp.maximum(hi, b)
            return jnp.where(R == FORWARD, lo > 1.0, jnp.where(R == BACK, hi < -1.0,
                                                                 (lo > -1.0) & (hi < 1.0)))

        safe = jax.vmap(quick)(y[:, 0], y[:, 1], R)
        acc0 = (h * safe)[:, None] * (R[:, None] == jnp.array([FORWARD, LOST, BACK])).astype(dtype)
        st = (jnp.full(B, -1.0, dtype), y[:, 0], y[:, 1], R, safe,
              jnp.zeros(B, int), acc0, jnp.zeros(B, int))
        vbody = jax.vmap(body)

        def bcond(st):
            return jnp.any((~st[4]) & (st[5] < max_kinks))

        def bstep(st):
            pending = (~st[4]) & (st[5] < max_kinks)
            idx = jnp.nonzero(pending, size=K, fill_value=B)[0]
            sub = jax.tree_util.tree_map(lambda a: a.at[idx].get(mode="fill", fill_value=0), st)
            new = vbody(sub)
            return jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b, mode="drop"), st, new)

        st = lax.while_loop(bcond, bstep, st)
    tc, c0, c1, R, done, n, acc, imp = st
    isL = (R == LOST)[..., None]
    e_rows = jnp.where(isL, end_j[0], end_j[1])
    sig = delta + R
    y_end = jnp.stack([
        e_rows[..., 0] * c0 + e_rows[..., 1] * c1 + e_rows[..., 4] + sig * e_rows[..., 6],
        e_rows[..., 2] * c0 + e_rows[..., 3] * c1 + e_rows[..., 5] + sig * e_rows[..., 7],
    ], axis=-1)
    return y_end, R, acc, imp, ~done


def _mesh_exact(tab: Tables, model: Model, y, k, R_prev, max_kinks, record=False, n_sub=None):
    """One mesh of the exact engine: returns (y_next, R_end, time[3], impacts, overflow[, rec]).

    ``n_sub`` (traced, optional): the substeps to run, the first ``n_sub`` rows of tables
    that may be padded beyond them (one compiled program for every substep count; the same
    arithmetic as the scan over exact-size tables)."""
    delta = model.mesh_error(k)
    u0 = y[..., 0] - tab.e0 - delta
    # the region from u, except on a boundary (within _ON), where the previous mesh's region
    # stays if it is one of the two sides: without a jump of δ, u sits there by rounding
    # after a kink at the very end of the previous mesh, and re-deriving the region from
    # its sign would count that entry into contact twice (or switch back without a kink)
    on = (((jnp.abs(u0 - 1.0) <= _ON) & (R_prev != BACK))
          | ((jnp.abs(u0 + 1.0) <= _ON) & (R_prev != FORWARD)))
    R0 = jnp.where(on, R_prev, _region(u0))
    imp0 = ((R_prev == LOST) & (R0 != LOST)).astype(int)

    def sub(carry, xs):
        y, R, acc, imp, ovf = carry
        rows_j, end_j, ecoef_j, bern_j, ebern_j = xs
        y1, R1, a1, i1, o1 = _substep(rows_j, end_j, ecoef_j, bern_j, ebern_j, tab.h, delta, y, R,
                                      max_kinks,
                                      batched=y.ndim == 2)
        out = (y, R) if record else None
        return (y1, R1, acc + a1, imp + i1, ovf | o1), out

    carry0 = (y, R0, jnp.zeros(y.shape[:-1] + (3,), y.dtype), imp0, jnp.zeros(y.shape[:-1], bool))
    xs = (tab.rows, tab.end, tab.ecoef, tab.bern, tab.ebern)
    if n_sub is not None and not record:
        y1, R1, acc, imp, ovf = lax.fori_loop(
            0, n_sub, lambda j, c: sub(c, tuple(lax.dynamic_index_in_dim(a, j, keepdims=False)
                                                for a in xs))[0], carry0)
        return y1, R1, acc, imp, ovf
    (y1, R1, acc, imp, ovf), rec = lax.scan(sub, carry0, xs)
    if record:
        return y1, R1, acc, imp, ovf, rec
    return y1, R1, acc, imp, ovf


# ---------------------------------------------------------------------------------------
# Smoothed switch (diffrax, fixed steps): differentiable in reverse mode
# ---------------------------------------------------------------------------------------
def smooth_force(u, width):
    """f_ε(u) in units of b: ε [softplus((u − 1)/ε) − softplus((−u − 1)/ε)]."""
    return width * (jax.nn.softplus((u - 1.0) / width) - jax.nn.softplus((-u - 1.0) / width))


def _mesh_smooth(model: Model, y, k, solver: Solver):
    delta = model.mesh_error(k)

    def field(s, y, args):
        x, v = y[0], y[1]
        u = x - model.te(s) - delta
        a = (model.force(s) - 2 * model.zeta * v
             - model.stiffness(s) * smooth_force(u, solver.smooth_width))
        return jnp.stack([v, a])

    T = model.T
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), diffrax.Tsit5(), t0=0.0, t1=T, dt0=T / solver.smooth_steps, y0=y,
        stepsize_controller=diffrax.ConstantStepSize(), saveat=diffrax.SaveAt(t1=True),
        max_steps=solver.smooth_steps + 1, throw=False,
    )
    y1 = sol.ys[0]
    u1 = y1[0] - model.te(T) - delta
    R1 = _region(u1)
    return y1, R1


def dense_smooth(model: Model, y0, start, n_meshes: int, spm: int, solver: Solver):
    """`dense` for the smoothed switch: fixed Tsit5 steps (``solver.smooth_steps`` per mesh,
    a multiple of ``spm`` so every sample is a step end), reverse-mode differentiable."""
    T = model.T
    ts = T * jnp.arange(1, spm + 1) / spm

    def step(y, k):
        delta = model.mesh_error(k)

        def field(s, y, args):
            u = y[0] - model.te(s) - delta
            a = (model.force(s) - 2 * model.zeta * y[1]
                 - model.stiffness(s) * smooth_force(u, solver.smooth_width))
            return jnp.stack([y[1], a])

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Tsit5(), t0=0.0, t1=T, dt0=T / solver.smooth_steps,
            y0=y, stepsize_controller=diffrax.ConstantStepSize(), saveat=diffrax.SaveAt(ts=ts),
            max_steps=solver.smooth_steps + 1, throw=False)
        ys = jnp.concatenate([y[None], sol.ys[:-1]], axis=0)
        u = ys[:, 0] - model.te(ts - ts[0]) - delta
        return sol.ys[-1], (ys, _region(u))

    ks = start + jnp.arange(n_meshes)
    y_end, (ys, Rs) = lax.scan(step, y0, ks)
    ok = jnp.all(jnp.isfinite(ys)) & jnp.all(jnp.abs(ys) <= solver.bound)
    return ys, Rs, jnp.where(ok, OK, DIVERGED), y_end


# ---------------------------------------------------------------------------------------
# Public maps
# ---------------------------------------------------------------------------------------
def check_state(y0, allow_batch=True):
    """``y0`` as a float array, after checking its shape ((2,), or (B, 2) where
    ``allow_batch``; a ValueError otherwise) and that a single state is finite."""
    y0 = jnp.asarray(y0)
    ok = y0.ndim == 1 or (allow_batch and y0.ndim == 2)
    if y0.shape[-1:] != (2,) or not ok:
        allowed = "(2,) or a batch (B, 2)" if allow_batch else "(2,)"
        raise ValueError(
            f"y0 must be a state (x̄, x̄') of shape {allowed}; got shape {y0.shape}. "
            "For other batch shapes use jax.vmap"
        )
    return finite_single(jnp.asarray(y0, dtype=jnp.result_type(float)))


def finite_single(y0):
    """A single concrete state must be finite (a ValueError naming y0 and its value); in a
    batch a non-finite state is flagged in the status instead, so it cannot stop the rest."""
    # numpy, not jnp: inside a jit trace every jnp operation is traced, constants included
    if (y0.ndim == 1 and not isinstance(y0, jax.core.Tracer)
            and not np.all(np.isfinite(np.asarray(y0)))):
        raise ValueError(f"y0 must be finite (no NaN or infinity), got {np.asarray(y0).tolist()}; "
                         "a non-finite state inside a batch (B, d) is flagged, not refused")
    return y0


def _update_status(status, y1, ovf, bound):
    """Status after a mesh: the first failure sticks; a trajectory already failed stays so."""
    finite = jnp.all(jnp.isfinite(y1), axis=-1)
    big = jnp.any(jnp.abs(y1) > bound, axis=-1)
    new = jnp.where(~finite, NONFINITE,
                    jnp.where(big, DIVERGED, jnp.where(ovf, EVENT_OVERFLOW, OK)))
    return jnp.where(status == OK, new, status)


def devices():
    """The devices a batch is spread over: all of JAX's default backend (several GPUs, or
    CPU devices made with ``XLA_FLAGS=--xla_force_host_platform_device_count=N``)."""
    return jax.devices()


def inside_manual_mesh():
    """Whether we are inside a shard_map already (the caller's own, or ours): then the
    batch is a device's slice and is not split again."""
    try:
        return bool(jax.sharding.get_abstract_mesh().manual_axes)
    except AttributeError:  # an older jax without abstract meshes
        return False


def sharded(fn, batched, shared):
    """``fn(*batched, *shared)`` with the leading (batch) axis of every array in ``batched``
    split across `devices` (``jax.shard_map``), ``shared`` replicated; the batch is padded
    by repeating its last element to a multiple of the device count and cut back after.
    Every output leaf carries the batch axis first. With one device, or a batch smaller than
    the device count, it is just ``fn``. The per-device programs are the one-device program
    on a slice, so results equal the one-device run."""
    devs = devices()
    D = len(devs)
    B = jax.tree_util.tree_leaves(batched)[0].shape[0]
    if D == 1 or B < D or inside_manual_mesh():
        return fn(*batched, *shared)
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    pad = -B % D
    if pad:
        batched = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), batched)
    mesh = Mesh(np.array(devs), ("batch",))
    f = jax.shard_map(lambda b, s: fn(*b, *s), mesh=mesh,
                      in_specs=(P("batch"), P()), out_specs=P("batch"), check_vma=False)
    out = f(tuple(batched), tuple(shared))
    return jax.tree_util.tree_map(lambda a: a[:B], out) if pad else out


@eqx.filter_jit
def iterate_jit(model, y0, start, n, last_only, solver):
    """`iterate` without its checks, compiled (``eqx.filter_jit``): a resolved model and
    solver (`resolve`), a checked state (`check_state`), ``n`` as `mesh_count` gives it; a
    batch (B, 2) is spread over the devices (`sharded`)."""
    if y0.ndim == 2 and len(devices()) > 1:
        # a Python-int n shapes the output and stays closed over; a traced one is shared
        traced_n = (n,) if isinstance(n, jax.Array) else ()
        return sharded(lambda y, m, s, *nn: iterate_impl(m, y, s, nn[0] if nn else n, last_only,
                                                         solver),
                       (y0,), (model, start, *traced_n))
    return iterate_impl(model, y0, start, n, last_only, solver)


def iterate_impl(model, y0, start, n, last_only, solver, tab=None):
    """`iterate_jit`'s body; ``tab``: the coefficient tables made elsewhere (once, before a
    loop of many calls), else here."""
    _TRACES["iterate"] += 1
    dtype = y0.dtype
    bs = y0.shape[:-1]  # () for one state, (B,) for a batch sharing the model
    exact = solver.switch == "exact"
    if exact and tab is None:
        tab = tables(model, solver.substeps)

    def step(carry, k):
        y, R_prev, status, acc_tot, imp_tot = carry
        safe = status == OK
        y_in = jnp.where(safe[..., None], y, jnp.zeros_like(y))
        if exact:
            y1, R1, acc, imp, ovf = _mesh_exact(tab, model, y_in, k, R_prev, solver.max_kinks)
        else:
            smooth = lambda yy: _mesh_smooth(model, yy, k, solver)  # noqa: E731
            y1, R1 = jax.vmap(smooth)(y_in) if bs else smooth(y_in)
            acc = jnp.full(bs + (3,), jnp.nan, dtype)
            imp = jnp.zeros(bs, int)
            ovf = jnp.zeros(bs, bool)
        status = _update_status(status, y1, ovf, solver.bound)
        ok = (status == OK)[..., None]
        y_out = jnp.where(ok, y1, jnp.nan)
        frac = acc / model.T
        carry = (jnp.where(ok, y1, jnp.zeros_like(y1)), R1, status,
                 acc_tot + frac, imp_tot + imp)
        out = None if last_only else (y_out, frac, imp)
        return carry, out

    carry0 = (y0, jnp.full(bs, FORWARD), jnp.full(bs, OK), jnp.zeros(bs + (3,), dtype),
              jnp.zeros(bs, int))
    if last_only and exact:
        # a traced trip count: one compiled loop serves every n
        carry = lax.fori_loop(0, n, lambda i, c: step(c, start + i)[0], carry0)
        y_last, _, status, acc_tot, imp_tot = carry
        outs = None
    else:
        ks = start + jnp.arange(n)
        (y_last, _, status, acc_tot, imp_tot), outs = lax.scan(step, carry0, ks)
    if last_only:
        y_last = jnp.where((status == OK)[..., None], y_last, jnp.nan)
        return Iterates(y=y_last, status=status, contact=acc_tot / n, impacts=imp_tot)
    assert outs is not None  # the scan's records (only last_only leaves them out)
    ys, fr, imps = (jnp.moveaxis(a, 0, len(bs)) for a in outs)
    return Iterates(y=ys, status=status, contact=fr, impacts=imps)


def iterate(model: Model, y0, n: int, start=0, *, last_only: bool = False,
            solver: Solver | None = None) -> Iterates:
    """Iterate the micro map: the micro-section states y_{start+1} … y_{start+n}.

    **Arguments:**
    - ``model``: a `gj.Model` (or a clearance system of several coordinates, a
      `gj.RotorBearing`: its exact engine, states (…, 6), contact (…, C, 3) and impacts
      (…, C) per clearance with play, see `gearjax._core.clearance.iterate_system`).
      ``y0``: the state (x̄, x̄') at the start of mesh ``start``,
      shape (2,); or a batch of states sharing the model, shape (B, 2) — the fastest way
      to run many initial conditions (trajectories with a kink in an interval are compacted
      into a sub-batch; results equal those of ``jax.vmap``).
    - ``n``: number of meshes (static). ``start``: index of the first mesh (may be traced).
    - ``last_only``: keep only y_{start+n} (memory O(1) in n).
    - ``solver``: a `gj.Solver`; default exact switch.

    **Returns:** an `Iterates` (states in units of b and b·ω_n; see its fields; a batch
    adds a leading axis B to every field). Pure and
    jit-able; batch with ``jax.vmap`` over ``y0``, over models, or both. A trajectory that
    diverges or turns non-finite is flagged in ``status`` and NaN from then on; it never
    affects other trajectories of a batch.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n (number of meshes) must be a positive integer, got {n!r}")
    if not isinstance(model, Model) and hasattr(model, "form") and _CLEARANCE:
        # a clearance system of several coordinates (a gj.RotorBearing): its exact engine
        return _CLEARANCE[0](model, y0, int(n), start, last_only, solver)
    model, solver = resolve(model, solver)
    y0 = check_state(y0)
    args = (model, y0, jnp.asarray(start), mesh_count(n, last_only, solver), bool(last_only),
            solver)
    if y0.ndim == 1 and solver.switch == "exact":
        return _iterate_one(*args)
    return iterate_jit(*args)


def _iterate_one(model, y0, start, n, last_only, solver):
    """`iterate_jit` for one state, with a batching rule: ``jax.vmap`` over the state alone
    (model, start and n shared) runs the batch path, which shares the coefficient tables and
    compacts the kink search, with the same results bit for bit; any other batching falls
    back to plain ``vmap``. Exact switch only (``custom_vmap`` has no reverse mode, which
    the smoothed switch is for; forward mode passes through)."""
    dyn, static = eqx.partition(model, eqx.is_array)
    n_static = None if isinstance(n, jax.Array) else int(n)  # a Python int shapes the output

    def one(dyn, y0, start, n):
        return iterate_jit(eqx.combine(dyn, static), y0, start, n if n_static is None else n_static,
                           last_only, solver)

    f = jax.custom_batching.custom_vmap(one)

    @f.def_vmap
    def rule(axis_size, in_batched, dyn, y0, start, n):
        b_dyn, b_y, b_start, b_n = in_batched
        others = any(jax.tree_util.tree_leaves((b_dyn, b_start, b_n)))
        if b_y and not others:
            out = one(dyn, y0, start, n)
        elif not (b_y or others):
            out = one(dyn, y0, start, n)
            return out, jax.tree_util.tree_map(lambda _: False, out)
        else:
            axes = jax.tree_util.tree_map(lambda b: 0 if b else None, tuple(in_batched))
            out = jax.vmap(one, in_axes=axes)(dyn, y0, start, n)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return f(dyn, y0, start, jnp.asarray(0) if n_static is not None else n)


def window(model, y0, start, n_skip, n_keep: int, solver, tab=None, n_sub=None):
    """``n_skip`` meshes (may be traced) and then ``n_keep`` recorded ones, for a batch of
    states (B, 2), exact switch, in *one* loop (one copy of the mesh step to compile, where
    a transient `iterate_jit` and a recording one compile two). Returns (states at the start of
    meshes start + n_skip … start + n_skip + n_keep − 1 (B, n_keep, 2), status (B,), contact
    fractions per kept mesh (B, n_keep, 3), impacts per kept mesh (B, n_keep)), the numbers
    of `gj.poincare` (transient, then a fresh recording run). ``tab``, ``n_sub``: tables
    made elsewhere, padded beyond ``n_sub`` substeps (traced; see `_mesh_exact`)."""
    bs = y0.shape[:-1]
    tab = tables(model, solver.substeps) if tab is None else tab
    dtype = y0.dtype

    def body(i, carry):
        y, R_prev, status, buf, cbuf, ibuf = carry
        rec = i >= n_skip
        j = jnp.clip(i - n_skip, 0, n_keep - 1)
        # the recording run starts afresh: all ok, previous region forward
        status = jnp.where(i == n_skip, OK, status)
        R_prev = jnp.where(i == n_skip, FORWARD, R_prev)
        safe = status == OK
        y_in = jnp.where(safe[..., None], y, jnp.zeros_like(y))
        y1, R1, acc, imp, ovf = _mesh_exact(tab, model, y_in, start + i, R_prev, solver.max_kinks,
                                            n_sub=n_sub)
        st1 = _update_status(status, y1, ovf, solver.bound)
        ok = (st1 == OK)[..., None]
        buf = buf.at[:, j].set(jnp.where(rec, y, buf[:, j]))
        cbuf = cbuf.at[:, j].set(jnp.where(rec, acc / model.T, cbuf[:, j]))
        ibuf = ibuf.at[:, j].set(jnp.where(rec, imp, ibuf[:, j]))
        return (jnp.where(ok, y1, jnp.zeros_like(y1)), R1, st1, buf, cbuf, ibuf)

    carry0 = (y0, jnp.full(bs, FORWARD), jnp.full(bs, OK), jnp.zeros(bs + (n_keep, 2), dtype),
              jnp.zeros(bs + (n_keep, 3), dtype), jnp.zeros(bs + (n_keep,), int))

    # the status of the transient, kept aside when the recording run resets it
    def full(i, st):
        carry, st_T = st
        st_T = jnp.where(i == n_skip, carry[2], st_T)
        return body(i, carry), st_T

    (y, _, status, buf, cbuf, ibuf), st_T = lax.fori_loop(0, n_skip + n_keep, full,
                                                         (carry0, jnp.full(bs, OK)))
    status = jnp.where(st_T == OK, status, st_T)
    return buf, status, cbuf, ibuf


def mesh_count(n, last_only, solver):
    """The mesh count as `iterate_jit` takes it: traced (no recompile per n) where it can be."""
    if last_only and solver.switch == "exact":
        return jnp.asarray(n)  # may already be traced
    return int(n)


def mesh_map(model: Model, y, k=0, *, solver: Solver | None = None):
    """The micro map M_k: the state at the start of mesh k → the state at the start of mesh k+1.

    Returns the new state (x̄, x̄'); NaN if the trajectory failed (see `iterate` for status).
    """
    return iterate(model, y, 1, k, last_only=True, solver=solver).y


def macro_map(model: Model, y, n: int = 1, *, start=0, solver: Solver | None = None):
    """n combination cycles of r meshes: Y → M_{r−1} ∘ … ∘ M_0 (Y), applied n times.

    Uses the model's static combination period ``model.r``. Returns the state after n·r meshes.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n (number of combination cycles) must be a positive integer, got {n!r}")
    return iterate(model, y, int(n) * model.r, start, last_only=True, solver=solver).y


def dense(tab: Tables, model: Model, y0, start, n_meshes: int, spm: int, solver: Solver):
    """States at ``spm`` equally spaced samples in each of ``n_meshes`` meshes from mesh
    ``start`` (the first sample at the mesh start), for coefficient tables ``tab`` built with
    ``solver.substeps`` (a multiple of ``spm``) intervals per mesh. One trajectory; pure, and
    differentiable in forward mode (also with respect to the model, through ``tab``).

    Returns ``(ys (n, spm, 2), contact (n, spm), status, y_end)``: samples after a failure
    are NaN; ``y_end`` is the state at the end of the last mesh.
    """
    assert solver.substeps is not None  # (a resolved solver: `resolve` chose them)
    q = solver.substeps // spm

    def step(carry, k):
        y, R_prev, status = carry
        safe = status == OK
        y_in = jnp.where(safe, y, jnp.zeros_like(y))
        y1, R1, acc, imp, ovf, (ys, Rs) = _mesh_exact(tab, model, y_in, k, R_prev,
                                                     solver.max_kinks, record=True)
        ys = jnp.where(safe, ys[::q], jnp.nan)
        status = _update_status(status, y1, ovf, solver.bound)
        return (jnp.where(status == OK, y1, jnp.zeros_like(y1)), R1, status), (ys, Rs[::q])

    ks = start + jnp.arange(n_meshes)
    carry0 = (y0, jnp.asarray(FORWARD), jnp.asarray(OK))
    (y_end, _, status), (ys, Rs) = lax.scan(step, carry0, ks)
    return ys, Rs, status, jnp.where(status == OK, y_end, jnp.nan)


@eqx.filter_jit
def _simulate(model, y0, start, n_meshes, spm, solver):
    _TRACES["simulate"] += 1
    tab = tables(model, solver.substeps)
    ys, Rs, status, _ = dense(tab, model, y0, start, n_meshes, spm, solver)
    ks = start + jnp.arange(n_meshes)
    T = model.T
    j = jnp.arange(spm)
    tau = (ks[:, None] + j[None, :] / spm) * T
    mesh = jnp.broadcast_to(ks[:, None], (n_meshes, spm))
    return Trajectory(tau=tau.reshape(-1), x=ys[..., 0].reshape(-1), v=ys[..., 1].reshape(-1),
                      contact=Rs.reshape(-1), mesh=mesh.reshape(-1), status=status)


def simulate(model: Model, y0, n_meshes: int, samples_per_mesh: int = 32, start=0, *,
             solver: Solver | None = None) -> Trajectory:
    """A dense trajectory over ``n_meshes`` meshes from mesh ``start``, ``samples_per_mesh``
    equally spaced samples per mesh (the first at the mesh start), exact switch.

    **Returns:** a `Trajectory` with τ, x̄, x̄' and contact state per sample (flattened over
    meshes, length n_meshes·samples_per_mesh). Convert with ``model.to_si``.
    """
    for name, val in (("n_meshes", n_meshes), ("samples_per_mesh", samples_per_mesh)):
        if isinstance(val, bool) or int(val) != val or val < 1:
            raise ValueError(f"{name} must be a positive integer, got {val!r}")
    model, solver = resolve(model, solver)
    if solver.switch != "exact":
        raise ValueError("simulate uses the exact switch; got solver.switch = 'smooth'")
    spm = int(samples_per_mesh)
    check_state(y0, allow_batch=False)
    assert solver.substeps is not None  # (`resolve` chose them)
    n_sub = spm * max(1, math.ceil(solver.substeps / spm))
    solver = dataclasses.replace(solver, substeps=n_sub)
    y0 = check_state(y0)
    return _simulate(model, y0, jnp.asarray(start), int(n_meshes), spm, solver)
