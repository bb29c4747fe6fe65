"""Stability: Lyapunov spectra by JVP, periodic orbits by shooting, Floquet multipliers.

Everything here works on a map y → P(y): for a `gj.Model` the micro map (one mesh) and
its compositions (the macro map is r meshes); for a `gj.ForcedSystem` the map over one
forcing period. Tangent vectors are pushed through the map with ``jax.jvp`` — through the
exact engine, kinks included (the force is continuous at a kink, so no saltation term is
needed; MODEL.md §1) — and re-orthonormalised by Gram–Schmidt (Benettin's method).
"""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._core import engine as _engine
from .._core import validate as _validate
from .._core.engine import OK, Solver
from .._systems.base import as_system

__all__ = ["Lyapunov", "PeriodicOrbit", "Floquet", "lyapunov_spectrum", "largest_lyapunov",
           "find_periodic_orbit", "floquet"]


# ---------------------------------------------------------------------------------------
# The map, for either kind of system
# ---------------------------------------------------------------------------------------
def _prepare(system, solver):
    """(the `AbstractSystem`, step length in time units, state dimension or None)."""
    sys = as_system(system, solver)
    return sys, sys.step_time, sys.dim


def _states(y0, d=None):
    y0 = jnp.asarray(y0, dtype=jnp.result_type(float))
    if y0.ndim not in (1, 2) or (d is not None and y0.shape[-1] != d):
        want = f"({d},) or (B, {d})" if d else "(d,) or (B, d)"
        raise ValueError(f"y0 must have shape {want}; got {y0.shape}")
    return _engine.finite_single(y0)


_check_int = _validate.count


# ---------------------------------------------------------------------------------------
# Lyapunov exponents
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Lyapunov:
    """Lyapunov exponents, largest first.

    - ``exponents``: (m,) or (B, m); per unit τ for a gear model (per unit t for a
      `ForcedSystem`), or per map iteration when ``per == "iteration"``.
    - ``error``: the standard error of each exponent from the spread of its estimates over
      ``n_segments`` consecutive segments of the run (batch means).
    - ``running``: the running estimate of each exponent at the end of each segment,
      (n_segments, m) or (B, n_segments, m), to judge convergence.
    - ``status``: engine status (0 ok); exponents of failed trajectories are NaN.
    - ``steps``: map iterations used (after the transient); ``step_time``: time per step.
    - ``y``: the state at the end of the run.
    """

    exponents: np.ndarray
    error: np.ndarray
    running: np.ndarray
    status: np.ndarray
    per: str
    steps: int
    step_time: float
    y: np.ndarray

    @property
    def largest(self):
        return self.exponents[..., 0]


#: states recorded by `_tangents` (the first _REC blocks): enough for the orbit points of
#: the shooting checks, a fixed size so every use shares one compiled program
_REC = 128


@eqx.filter_jit
def _tangents_core(system, y0, V0, k0, n_blocks, every, renorm, n_seg):
    B, d = y0.shape
    m = V0.shape[-1]
    eye = jnp.eye(d, dtype=y0.dtype)[:, :m]

    def body(i, carry):
        y, V, S, seg, status, rec = carry
        k = k0 + i * every

        def g(yy):
            y1, st = system.block(yy, k, every)
            return y1, st

        def jv(v):
            y1, w, st = jax.jvp(g, (y,), (v,), has_aux=True)
            return y1, w, st

        y1, W, st = jax.vmap(jv, in_axes=2, out_axes=(None, 2, None))(V)
        status = jnp.where(status == OK, st, status)
        ok = status == OK
        rec = rec.at[jnp.minimum(i, _REC - 1)].set(y1)
        Q: list[jax.Array] = []
        norms: list[jax.Array] = []
        Wr = jnp.where(ok[:, None, None], W, eye)
        for j in range(m):  # modified Gram–Schmidt (no LAPACK call inside the loop)
            w = Wr[:, :, j]
            for q in Q:
                w = w - jnp.sum(q * w, axis=-1, keepdims=True) * q
            nrm = jnp.sqrt(jnp.sum(w * w, axis=-1))
            Q.append(w / nrm[:, None])
            norms.append(jnp.log(nrm))
        logs = jnp.where(ok[:, None] & renorm, jnp.stack(norms, axis=-1), 0.0)
        sidx = (i * n_seg) // n_blocks
        seg = seg.at[sidx].add(logs)
        y = jnp.where(ok[:, None] | ~renorm, y1, jnp.zeros_like(y1))
        return y, jnp.where(renorm, jnp.stack(Q, axis=-1), W), S + logs, seg, status, rec

    carry0 = (y0, V0, jnp.zeros((B, m), y0.dtype), jnp.zeros((n_seg, B, m), y0.dtype),
              jnp.full((B,), OK), jnp.full((_REC, B, d), jnp.nan, y0.dtype))
    return lax.fori_loop(0, n_blocks, body, carry0)


def _tangents(system, y0, V0, k0, n_blocks, every, renorm, n_seg=10):
    """``n_blocks`` blocks of ``every`` steps from step ``k0`` for states y0 (B, d), pushing
    tangent vectors V0 (B, d, m) through each block with ``jax.jvp``; with ``renorm`` they
    are re-orthonormalised (modified Gram–Schmidt) after every block and the logs of their
    growth summed (Benettin), without it they are the plain product (the Jacobian of the
    whole run applied to V0). Failed states are flagged in status (and, with ``renorm``,
    restarted from 0 so they cannot poison the batch).

    One compiled program serves the Lyapunov exponents of `gj.classify`, the Newton steps
    and Floquet multipliers of shooting, and the orbit points of its checks: the counts and
    the switch are traced arguments. Returns (y, V, S (B, m) summed logs, seg (n_seg, B, m)
    logs per segment, status (B,), rec (_REC, B, d): the state after each of the first
    _REC blocks)."""
    # jax sets its flags on Config at run time: its type stubs do not list them
    x64 = cast(Any, jax.config).jax_enable_x64
    i64 = lambda v: jnp.asarray(v, dtype=jnp.int64 if x64 else jnp.int32)  # noqa: E731
    return _tangents_core(system, y0, V0, i64(k0), i64(n_blocks), i64(every),
                          jnp.asarray(renorm, dtype=bool), int(n_seg))


_LOWERED = "/jax/core/compile/jaxpr_to_mlir_module_duration"


def prewarm_tangents(system, batch: int = 8, after: str | None = None):
    """Compile the tangent program (`_tangents`) for ``system`` and ``batch`` states in a
    background thread, while the caller goes on with other work (a diagram's sections): the
    Lyapunov and shooting checks of `classify_section` then find it compiled. With
    ``after`` (part of a program's name) the thread starts when that program has been
    lowered, i.e. while XLA compiles it (tracing is Python and would only compete for the
    interpreter). Returns ``start(cancel=False)``: starts the thread now if it has not
    started (call it once the awaited program has run), or with ``cancel`` stops waiting
    without starting it; either way the listener is removed. A failure in the thread is
    ignored: the real call compiles the program again and raises there. The thread is
    registered with `_background`, so a program that ends while it compiles waits for it
    (seconds) instead of aborting."""
    import threading

    import jax.monitoring as monitoring

    from .._core import background as _background

    sys = as_system(system)
    state: dict[str, Any] = {"started": False, "listener": None}
    lock = threading.Lock()

    def run():
        try:
            y = jnp.zeros((batch, sys.dim), jnp.result_type(float))
            jax.block_until_ready(_tangents(sys, y, _eye_batch(y), 0, 1, 1, True))
        except Exception:  # noqa: BLE001 (only a warm-up)
            pass

    def start(cancel=False):
        with lock:
            if state["listener"] is not None:
                monitoring.unregister_event_duration_listener(state["listener"])
                state["listener"] = None
            if state["started"] or sys.dim is None or cancel:
                state["started"] = True
                return
            state["started"] = True
        _background.start(run, "gearjax-prewarm", low_priority=True)

    if after is None:
        start()
    else:
        def listener(event: str, duration_secs: float, fun_name: Any = "", **kw: Any) -> None:
            if event == _LOWERED and after in str(fun_name) and not state["started"]:
                threading.Thread(target=start, daemon=True).start()  # not inside JAX's callback

        state["listener"] = listener
        monitoring.register_event_duration_secs_listener(listener)
    return start


def _eye_batch(y, m=None):
    d = y.shape[-1]
    return jnp.broadcast_to(jnp.eye(d, dtype=y.dtype)[:, : (d if m is None else m)],
                            y.shape + (d if m is None else m,))


#: seed of the fixed generic frame the Lyapunov tangent vectors start from
_FRAME_SEED = 20240611


def _generic_frame(y, m):
    """The first m columns of a fixed, generic orthonormal frame of R^d (the Q of a
    pseudo-random Gaussian matrix, fixed seed, signs fixed by diag R > 0), broadcast to
    (B, d, m). Not the identity: the coordinate axes are special for many systems. In a
    linear chain with real mode shapes the displacement axes span {(v1, 0), (v2, 0), …}, one
    direction of each mode plane, so the first two axes meet the slow mode plane in a
    single direction; the second tangent vector then reaches that plane only through
    rounding (~1e-16) and its exponent carries a one-off log deficit ln(1e-16) ≈ −37 that
    decays only as 37/(n T). A generic frame makes every leading j-dimensional subspace
    transversal to the Oseledets complements, as Benettin's method (and a QR iteration)
    assumes. Deterministic: the same bits every call."""
    d = y.shape[-1]
    g = np.random.default_rng(_FRAME_SEED).standard_normal((d, d))
    q, r = np.linalg.qr(g)
    q = q * np.where(np.diag(r) < 0, -1.0, 1.0)
    return jnp.broadcast_to(jnp.asarray(q[:, :m], dtype=y.dtype), y.shape + (m,))


def lyapunov_spectrum(system, y0, n_periods: int, *, transient: int = 100,
                      renormalise_every: int = 1, n_exponents: int | None = None,
                      per: str = "time", start: int = 0, n_segments: int = 10,
                      solver: Solver | None = None) -> Lyapunov:
    """Lyapunov exponents by Benettin's method, tangent vectors pushed with ``jax.jvp``.

    **Arguments:**
    - ``system``: a `gj.Model` (map = one mesh) or a `gj.ForcedSystem` (one period).
    - ``y0``: a state (d,) or a batch (B, d) (a batch of a gear model runs as one engine call).
    - ``n_periods``: map iterations averaged over (meshes, or forcing periods), after
      ``transient`` iterations that are discarded.
    - ``renormalise_every``: iterations between re-orthonormalisations (must divide
      ``n_periods``); ``n_exponents``: how many (default all, d).
    - ``per``: ``"time"`` (per unit τ, or t for a ForcedSystem) or ``"iteration"``.
    - ``n_segments``: segments for the error estimate.

    The tangent vectors start from a fixed generic orthonormal frame (not the coordinate
    axes, which can be non-generic: see `_generic_frame`) and are pushed and
    re-orthonormalised through the transient as well, so every exponent converges as O(1/n),
    at the rate of a QR iteration of the period map's Jacobian.

    The exponents of a gear model sum to −2ζ per unit τ exactly (the trace of the Jacobian
    of the field is −2ζ everywhere, kinks included): a check, not a constraint.
    """
    if per not in ("time", "iteration"):
        raise ValueError(f"per must be 'time' or 'iteration', got {per!r}")
    n_periods = _check_int("n_periods", n_periods, 1)
    transient = _check_int("transient", transient, 0)
    every = _check_int("renormalise_every", renormalise_every, 1)
    if n_periods % every:
        raise ValueError(f"renormalise_every ({every}) must divide n_periods ({n_periods})")
    n_seg = _check_int("n_segments", n_segments, 2)
    n_blocks = n_periods // every
    if n_blocks < n_seg:
        raise ValueError(f"n_periods / renormalise_every = {n_blocks} must be >= n_segments = "
                         f"{n_seg}")
    system, dt, d = _prepare(system, solver)
    y0 = _states(y0, d)
    single = y0.ndim == 1
    y = y0[None] if single else y0
    d = y.shape[-1]
    m = d if n_exponents is None else _check_int("n_exponents", n_exponents, 1)
    if m > d:
        raise ValueError(f"n_exponents must be <= the state dimension {d}, got {m}")
    status0 = jnp.full(y.shape[:1], OK)
    V = _generic_frame(y, m)
    if transient:
        # the transient aligns the tangent frame too (its logs are discarded): the frame
        # then starts the average on the Oseledets subspaces, not on an arbitrary frame.
        # The same compiled tangent program (counts are traced); failed states restart at 0.
        t_every = every if transient % every == 0 else 1
        y, V, _, _, status0, _ = _tangents(system, y, V, start, transient // t_every, t_every,
                                           True, n_seg)
        # plain (host) arrays again: the program's outputs carry the engine's batch sharding
        # when there are several devices, which would be a second cache key (a recompile)
        y, V = jnp.asarray(np.asarray(y)), jnp.asarray(np.asarray(V))
    y_end, _, S, seg, status, _ = _tangents(system, y, V, start + transient,
                                            n_blocks, every, True, n_seg)
    status = np.where(np.asarray(status0) == OK, np.asarray(status), np.asarray(status0))
    unit = float(dt) if per == "time" else 1.0
    S, seg = np.asarray(S), np.asarray(seg)
    counts = np.bincount((np.arange(n_blocks) * n_seg) // n_blocks, minlength=n_seg)
    seg_lam = seg / (counts[:, None, None] * every * unit)  # (n_seg, B, m)
    lam = S / (n_blocks * every * unit)
    err = seg_lam.std(axis=0, ddof=1) / np.sqrt(n_seg)
    running = np.cumsum(seg, axis=0) / (np.cumsum(counts)[:, None, None] * every * unit)
    running = np.moveaxis(running, 0, 1)  # (B, n_seg, m)
    bad = status != OK
    lam[bad], err[bad], running[bad] = np.nan, np.nan, np.nan
    y_end = np.where(bad[:, None], np.nan, np.asarray(y_end))
    if single:
        lam, err, running, status, y_end = lam[0], err[0], running[0], status[0], y_end[0]
    return Lyapunov(exponents=lam, error=err, running=running, status=status, per=per,
                    steps=n_periods, step_time=float(dt), y=y_end)


def largest_lyapunov(system, y0, n_periods: int, **kw) -> Lyapunov:
    """The largest Lyapunov exponent only (one tangent vector): `lyapunov_spectrum` with
    ``n_exponents=1``; ``result.largest`` is the exponent."""
    return lyapunov_spectrum(system, y0, n_periods, n_exponents=1, **kw)


# ---------------------------------------------------------------------------------------
# Periodic orbits by shooting
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PeriodicOrbit:
    """A periodic orbit of the period-n map (macro map for r > 1, micro map for r = 1,
    period map for a ForcedSystem), found by Newton shooting.

    - ``y``: the orbit's point on the section at step ``start``, (d,) or (B, d).
    - ``n``: the period in map iterations of the section; ``steps``: the underlying map
      steps per period (n·r meshes for a gear model).
    - ``residual``: max |P^n(y) − y|; ``converged``: residual ≤ tol·max(1, |y|).
    - ``iterations``: Newton iterations taken.
    """

    y: np.ndarray
    n: int
    steps: int
    start: int
    residual: np.ndarray
    converged: np.ndarray | bool
    iterations: np.ndarray | int


def _period_steps(sys, n):
    """Map steps in n iterations of the section map (n·r meshes for a gear model)."""
    return n * sys.r


def _G_and_J(system, y, start, steps):
    """G(y) = P^steps(y) − y, its Jacobian (B, d, d) (one jvp per direction, through
    `_tangents`: the same compiled program as the Lyapunov exponents), and status."""
    y = jnp.asarray(y)
    V0 = _eye_batch(y)
    y1, W, _, _, st, _ = _tangents(system, y, V0, start, 1, steps, False)
    return y1 - y, W - V0, st


def orbit_points(system, y, start, n):
    """The section points of the orbit through ``y`` (B, d) at steps start … start + n − 1
    (the states at the start of each step), (B, n, d); NaN where a trajectory failed. Runs
    in the tangent program (`_tangents`) when n − 1 ≤ _REC, so the shooting checks compile
    nothing new; through the plain engine otherwise."""
    sys = as_system(system)
    y = jnp.asarray(y)
    if n - 1 > _REC or n < 1:
        pts, _ = sys.section_points(y, start, n, 1)
        return np.asarray(pts)
    _, _, _, _, st, rec = _tangents(sys, y, _eye_batch(y), start, max(n - 1, 0), 1, True)
    pts = np.concatenate([np.asarray(y)[:, None], np.moveaxis(np.asarray(rec)[: n - 1], 0, 1)],
                         axis=1)
    pts[np.asarray(st) != OK] = np.nan
    return pts


def _expand(mask, like):
    """A per-state mask shaped to broadcast against ``like`` (B, …)."""
    return mask.reshape(mask.shape + (1,) * (np.ndim(like) - 1))


def _solve_small(J, g):
    """Solve J x = g for a batch of small systems (B, d, d) on the host."""
    out = np.full(g.shape, np.nan)
    ok = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(g), axis=1)
    if np.any(ok):
        try:
            out[ok] = np.linalg.solve(J[ok], g[ok][..., None])[..., 0]
        except np.linalg.LinAlgError:
            for i in np.nonzero(ok)[0]:
                out[i] = np.linalg.lstsq(J[i], g[i], rcond=None)[0]
    return out


def find_periodic_orbit(system, y_guess, n: int = 1, *, start: int = 0, tol: float = 1e-10,
                        max_iter: int = 40, solver: Solver | None = None) -> PeriodicOrbit:
    """Newton shooting for a fixed point of the period-n map, stable or unstable.

    The map is the macro map (r meshes) for a gear model with r > 1, the micro map when
    r = 1, the period map for a `gj.ForcedSystem`; n counts its iterations. The Jacobian
    is forward-mode (one ``jax.jvp`` per state direction, i.e. ``jax.jacfwd``), the step
    is damped by backtracking (halving up to 8 times) until the residual decreases, and
    the guesses of a batch (B, d) are solved together.
    """
    n = _check_int("n", n, 1)
    max_iter = _check_int("max_iter", max_iter, 1)
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol!r}")
    system, _, d = _prepare(system, solver)
    y = np.array(_states(y_guess, d), dtype=float)
    single = y.ndim == 1
    if single:
        y = y[None]
    d = y.shape[-1]
    steps = _period_steps(system, n)
    k0, ns = jnp.asarray(start), jnp.asarray(steps)
    alphas = 0.5 ** np.arange(9)
    res = np.full(len(y), np.inf)
    iters = np.zeros(len(y), int)
    active = np.ones(len(y), bool)

    def evaluate(yy):
        G, J, s = (np.asarray(a) for a in _G_and_J(system, jnp.asarray(yy), k0, ns))
        return G, J, s, np.where(s == OK, np.max(np.abs(G), axis=1), np.inf)

    Gv, J, st, res = evaluate(y)
    for it in range(max_iter + 1):
        active = ~(res <= tol * np.maximum(1.0, np.max(np.abs(y), axis=1))) & np.isfinite(res)
        if it == max_iter or not np.any(active):
            break
        iters = iters + active
        dy = -_solve_small(J, Gv)
        # backtracking, every guess at once: halve the step until the residual decreases
        # (the first such α), else take the trial with the least residual. Each round is one
        # call of the same compiled G-and-Jacobian program, and the accepted trial's G and
        # J serve the next Newton step.
        cand = [y.copy(), Gv, J, st, res]
        least = None
        todo = active.copy()
        for a in alphas:
            if not np.any(todo):
                break
            trial = y + a * dy
            trial = np.where(np.isfinite(trial), trial, y)
            trial = np.where(todo[:, None], trial, cand[0])
            ev = [trial, *evaluate(trial)]
            if least is None:
                least = [e.copy() for e in ev]
            else:
                lower = todo & (ev[4] < least[4])
                least = [np.where(_expand(lower, e), e, lo) for e, lo in zip(ev, least)]
            better = todo & (ev[4] < res)
            cand = [np.where(_expand(better, e), e, c) for e, c in zip(ev, cand)]
            todo &= ~better
        assert least is not None  # set by the first trial (some guess is active)
        cand = [np.where(_expand(todo, lo), lo, c) for lo, c in zip(least, cand)]
        keep = ~active
        y, Gv, J, st, res = (np.where(_expand(keep, old), old, new)
                             for old, new in zip((y, Gv, J, st, res), cand))
    converged = res <= tol * np.maximum(1.0, np.max(np.abs(y), axis=1))
    if single:
        return PeriodicOrbit(y=y[0], n=n, steps=steps, start=start, residual=res[0],
                             converged=bool(converged[0]), iterations=int(iters[0]))
    return PeriodicOrbit(y=y, n=n, steps=steps, start=start, residual=res, converged=converged,
                         iterations=iters)


# ---------------------------------------------------------------------------------------
# Floquet multipliers
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Floquet:
    """Floquet multipliers of a periodic orbit: the eigenvalues of the monodromy matrix
    (the Jacobian of the period-n map at the orbit), largest modulus first.

    - ``multipliers``: complex, (d,) or (B, d); ``monodromy``: (d, d) or (B, d, d).
    - ``stable``: all |μ| < 1; ``margin``: 1 − max |μ| (> 0 stable).
    - ``kind``: how stability is lost when the largest multiplier is within ``near`` of the
      unit circle: ``"fold"`` (μ ≈ +1, saddle-node or symmetry breaking), ``"period-doubling"``
      (μ ≈ −1, flip), ``"Neimark-Sacker"`` (complex pair on the circle), else ``""``.
    - ``unstable``: number of multipliers outside the unit circle.
    """

    multipliers: np.ndarray
    monodromy: np.ndarray
    stable: np.ndarray | bool
    margin: np.ndarray | float
    kind: np.ndarray | str
    unstable: np.ndarray | int


def _kind(mu, near):
    lead = mu[np.argmax(np.abs(mu))]
    if abs(abs(lead) - 1.0) > near:
        return ""
    if abs(lead.imag) > near * 0.5:
        return "Neimark-Sacker"
    return "fold" if lead.real > 0 else "period-doubling"


def floquet(system, orbit: PeriodicOrbit, *, near: float = 0.02,
            solver: Solver | None = None) -> Floquet:
    """Floquet multipliers of ``orbit`` (from `find_periodic_orbit`) by forward-mode
    differentiation of the period-n map through the exact engine."""
    system, _, d = _prepare(system, solver)
    y = np.asarray(orbit.y, dtype=float)
    single = y.ndim == 1
    yb = y[None] if single else y
    d = yb.shape[-1]
    steps = _period_steps(system, orbit.n)
    _, J, st = _G_and_J(system, jnp.asarray(yb), jnp.asarray(orbit.start),
                        jnp.asarray(steps))
    Mono = np.asarray(J) + np.eye(d)
    Mono[np.asarray(st) != OK] = np.nan
    mus = np.full(yb.shape, np.nan + 0j)
    kinds = np.empty(len(yb), dtype=object)
    for i in range(len(yb)):
        if np.all(np.isfinite(Mono[i])):
            mu = np.linalg.eigvals(Mono[i])
            mus[i] = mu[np.argsort(-np.abs(mu), kind="stable")]
            kinds[i] = _kind(mus[i], near)
        else:
            kinds[i] = "failed"
    mod = np.abs(mus)
    stable = np.all(mod < 1.0, axis=1)
    margin = 1.0 - mod.max(axis=1)
    unstable = np.sum(mod > 1.0, axis=1)
    if single:
        return Floquet(multipliers=mus[0], monodromy=Mono[0], stable=bool(stable[0]),
                       margin=float(margin[0]), kind=str(kinds[0]), unstable=int(unstable[0]))
    return Floquet(multipliers=mus, monodromy=Mono, stable=stable, margin=margin, kind=kinds,
                   unstable=unstable)
