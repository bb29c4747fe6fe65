"""Identification (MODEL.md §5): fit a `GearPair` to a measured transmission-error record.

The method
----------
- **Multiple shooting.** The record is cut into segments; each is integrated by the exact
  engine from its own start state (x̄, x̄'), a fit variable next to the pair's free
  parameters, initialised from the data (a local quadratic fit of 7 samples at the segment
  start). Segments do not have to join up: each is a short, well-conditioned
  single-shooting problem, so a multi-stable or chaotic record cannot make the loss a
  rugged function of the parameters, and the parameters are shared by every segment. The
  defects where consecutive segments meet are reported (`Fit.continuity`) as a check.
- **Segment lengths grow** 1 → 2 → 4 → … → ``segment_meshes`` meshes (``schedule``), each
  stage starting from the previous one's parameters and start states; a stage that fits
  worse (loss up by 20 %) is undone and the shorter segments kept. All stages share one
  compiled shape: the record is integrated in groups of ``segment_meshes`` meshes side by
  side, and inside a group a segment starts wherever a reset flag (data) is set.
- **Loss.** ½ Σ (record − model)², in units of the template's half-backlash b₀, always with
  the exact switch for what is reported.
- **Gradients.** Forward mode (`jax.jvp`) through the exact engine, kinks included (the
  force is continuous, so no saltation). The Jacobian has P + 2 tangent directions for P
  parameters: every segment depends only on its own start state, so one tangent that moves
  every start state's x̄ (and one for x̄') gives all the state columns at once.
- **Optimiser.** `optax.lbfgs` in whitened variables: at the start of each round the
  variables are transformed by the Cholesky factor of the Gauss–Newton matrix JᵀJ, so the
  first L-BFGS step of a round is a Gauss–Newton step and the problem is nearly isotropic.
  Gradients come from the Jacobian (exact switch) or from reverse mode through the
  smoothed switch (``gradient="smooth"``, widths ``smooth_widths`` reduced towards zero);
  the line search is optax's backtracking search from the full step, on loss values. With
  the smoothed switch the reported loss, residual and standard errors are still those of
  the exact switch.
- **Bounds** by reparameterisation: ζ, b, k₀, m_eq and a harmonic amplitude fitted alone
  are exp(·) of a free variable; a harmonic fitted with its phase is fitted as its
  Cartesian pair (κ cos φ, κ sin φ), which keeps κ ≥ 0 and has no singularity at κ = 0.
- **Gauge.** Only δ_k = δ_p,i − δ_g,j enters the model. With both gears' deviations free,
  the gear deviations are constrained to sum to zero (``gauge="delta_g"``, the default; or
  the pinion's with ``gauge="delta_p"``), by fitting them in an orthonormal basis of the
  zero-sum subspace.
- **Uncertainty.** Covariance s² (JᵀJ)⁻¹ at the optimum (Gauss–Newton), with
  s² = Σ r² / (N − n) the residual variance, over all variables (parameters and segment
  states); the parameter block is mapped to the reported quantities by the Jacobian of the
  reparameterisation (delta method).
- **First guess** (``initial="linear"``, no optimisation): linear least squares on the
  forward-contact linearisation x̄ = 1 + F̄ + w, w'' + 2ζw' + w = Δ(τ) − 1 − F̄ − F̄ Σκ cos(…),
  discretised exactly for the piecewise-constant δ_k; its per-mesh levels give δ_k (and
  with it δ_p, δ_g) and its within-mesh harmonics, divided by the linear frequency response,
  the stiffness (or static-error) harmonics. For Ω ≪ 1 this is the quasi-static estimate
  (per-mesh means give δ_k plus the mean deflection, the within-mesh shape gives κ_n).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._core import engine as _engine
from .._core.engine import Solver
from .._core.gearpair import GearPair
from .._core.model import Model
from .record import TERecord

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Fit", "fit", "first_guess", "FREE_FIELDS"]

#: GearPair fields that `fit` can free, with their units.
FREE_FIELDS = {
    "stiffness_harmonics": "-", "stiffness_phases": "rad",
    "te_harmonics": "m", "te_phases": "rad",
    "force_harmonics": "N", "force_phases": "rad",
    "delta_p": "m", "delta_g": "m",
    "zeta": "-", "Fm": "N", "backlash": "m", "k0": "N/m", "m_eq": "kg",
}  # fmt: skip
_HARMONIC_PAIRS = {"stiffness_harmonics": "stiffness_phases", "te_harmonics": "te_phases",
                   "force_harmonics": "force_phases"}
_SCALE = {  # the unit each field is fitted in: multiples of the template's scales
    "stiffness_harmonics": "1", "stiffness_phases": "1", "te_harmonics": "b", "te_phases": "1",
    "force_harmonics": "kb", "force_phases": "1", "delta_p": "b", "delta_g": "b",
    "zeta": "1", "Fm": "kb", "backlash": "2b", "k0": "k", "m_eq": "m",
}
_LOG = {"zeta", "backlash", "k0", "m_eq"}  # positive: fitted as exp(variable)


# ---------------------------------------------------------------------------------------
# The problem: data, segments and the parameter layout (static) with the template (leaves)
# ---------------------------------------------------------------------------------------
class _Problem(eqx.Module):
    Zp: int = eqx.field(static=True)
    Zg: int = eqx.field(static=True)
    blocks: tuple = eqx.field(static=True)  # (kind, field, phase_field | None, size)
    L: int = eqx.field(static=True)  # meshes per group (the longest segment)
    spm: int = eqx.field(static=True)  # samples per mesh
    substeps: int = eqx.field(static=True)
    te_model: bool = eqx.field(static=True)  # the model output adds e(t) (a te record, e free)
    tpl: dict  # template fields in SI (jnp)
    scales: dict  # b, kb, 2b, k, m, 1
    omega_m: jax.Array
    basis: jax.Array  # (Zg or Zp, Z − 1) orthonormal zero-sum basis for the gauged field
    data: jax.Array  # (S, L, spm) in units of b0
    mask: jax.Array  # (S, L, spm) 1 where the record has a sample
    ks: jax.Array  # (S,) first mesh of each group
    reset: jax.Array  # (S, L) True where a segment starts (its start state is a variable)

    @property
    def n_params(self):
        return sum(b[3] for b in self.blocks)


def _si(prob: _Problem, theta):
    """All GearPair fields in SI from the internal parameter vector (traceable)."""
    out = dict(prob.tpl)
    i = 0
    for kind, field, pfield, size in prob.blocks:
        z = theta[i:i + size]
        i += size
        sc = prob.scales[_SCALE[field]]
        if kind == "polar":  # z = (a_1..a_n, c_1..c_n): amplitude·(cos φ, sin φ)
            n = size // 2
            a, c = z[:n], z[n:]
            r2 = a * a + c * c
            pos = r2 > 0
            a_s, c_s = jnp.where(pos, a, 1.0), jnp.where(pos, c, 0.0)
            out[field] = sc * jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)
            out[pfield] = jnp.where(pos, jnp.arctan2(c_s, a_s), 0.0)
        elif kind == "log":
            out[field] = sc * jnp.exp(z)
        elif kind == "gauge":
            out[field] = sc * (prob.basis @ z)
        else:
            out[field] = sc * z
        if out[field].ndim == 1 and size == 1 and field in ("zeta", "Fm", "backlash", "k0", "m_eq"):
            out[field] = out[field][0]
    return out


def _model(prob: _Problem, si) -> Model:
    b = si["backlash"] / 2
    k0, m = si["k0"], si["m_eq"]
    return Model(prob.Zp, prob.Zg, Omega=prob.omega_m / jnp.sqrt(k0 / m), zeta=si["zeta"],
                 Fm=si["Fm"] / (k0 * b), kappa=si["stiffness_harmonics"],
                 phi=si["stiffness_phases"], e=si["te_harmonics"] / b, psi=si["te_phases"],
                 f=si["force_harmonics"] / (k0 * b), chi=si["force_phases"],
                 delta_p=si["delta_p"] / b, delta_g=si["delta_g"] / b, b=b, k0=k0, m_eq=m, r=0)


def _predict(prob: _Problem, theta, states, smooth=None):
    """Model samples (S, L, spm) in units of b0, contact state, failure flag and the state at
    the end of every mesh (S, L, 2).

    The record is cut into S groups of L meshes (integrated side by side); inside a group a
    segment starts wherever ``prob.reset`` is set, from its start state in ``states``
    (S, L, 2; units of b0 and b0 ω_n of the model; entries where no segment starts are
    unused). So one compiled shape serves every segment length that divides L.
    ``smooth``: None for the exact switch, else (width, steps) of the smoothed one.
    """
    si = _si(prob, theta)
    model = _model(prob, si)
    rb = (si["backlash"] / 2) / prob.scales["b"]  # b / b0
    y0 = states / rb
    if smooth is None:
        solver = Solver(substeps=prob.substeps)
        tab = _engine.tables(model, prob.substeps)
        mesh = lambda y, k: _engine.dense(tab, model, y, k, 1, prob.spm, solver)  # noqa: E731
    else:
        solver = Solver(switch="smooth", smooth_width=smooth[0], smooth_steps=smooth[1])
        mesh = lambda y, k: _engine.dense_smooth(model, y, k, 1, prob.spm, solver)  # noqa: E731

    def group(st, rs, k0):
        def step(carry, inp):
            y, bad = carry
            s_i, r_i, k = inp
            y = jnp.where(r_i, s_i, y)
            ys, R, status, y_end = mesh(y, k)
            bad = jnp.where(r_i, False, bad) | (status != _engine.OK)
            return (y_end, bad), (ys[0], R[0], bad, y_end)

        ks = k0 + jnp.arange(prob.L)
        _, out = jax.lax.scan(step, (st[0], jnp.asarray(False)), (st, rs, ks))
        return out

    ys, R, bad, y_end = jax.vmap(group)(y0, prob.reset, prob.ks)
    out = ys[..., 0] * rb
    if prob.te_model:
        s = model.T * jnp.arange(prob.spm) / prob.spm
        out = out + model.te(s) * rb
    return out, R, bad, y_end * rb


def _masked(prob, out):
    """record − model on the record's samples; a failed segment counts as model 0."""
    r = (prob.data - out) * prob.mask
    return jnp.where(jnp.isfinite(r), r, prob.data * prob.mask)


def _residual(prob, theta, states, smooth=None):
    return _masked(prob, _predict(prob, theta, states, smooth)[0])


def _owner(prob):
    """For every mesh (flattened S·L), the flat index of the mesh where its segment starts."""
    flat = prob.reset.reshape(-1)
    idx = jnp.arange(flat.shape[0])
    return jax.lax.cummax(jnp.where(flat, idx, 0))


def _jacobian(prob, theta, states):
    """Residual (S, L, spm) and its Jacobian: J_θ (P, S, L, spm) and the state columns
    J_s (2, S, L, spm) — each sample's derivative with respect to the start state of its own
    segment — from P + 2 forward-mode tangents (one tangent moves every start state's x̄,
    one every x̄': segments do not interact)."""
    P = theta.shape[0]
    t_th = jnp.concatenate([jnp.eye(P), jnp.zeros((2, P))])
    t_st = jnp.concatenate([jnp.zeros((P,) + states.shape),
                            jnp.broadcast_to(jnp.eye(2)[:, None, None, :], (2,) + states.shape)])
    f = lambda th, st: _residual(prob, th, st)  # noqa: E731
    r, jac = jax.vmap(lambda a, b: jax.jvp(f, (theta, states), (a, b)),
                      out_axes=(None, 0))(t_th, t_st)
    jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
    return r, jac[:P], jac[P:]


def _normal(prob, theta, states):
    """Residual, loss, gradient g and Gauss–Newton matrix N = JᵀJ over w = (θ, states);
    rows and columns of unused states (no segment starts there) carry the identity."""
    r, Jt, Js = _jacobian(prob, theta, states)
    P = Jt.shape[0]
    n_m = prob.reset.size
    owner = _owner(prob)
    A = Jt.reshape(P, -1)
    rf = r.reshape(-1)
    Jtm = Jt.reshape(P, n_m, -1)
    Jsm = Js.reshape(2, n_m, -1)
    rm = r.reshape(n_m, -1)
    seg = lambda x: jax.ops.segment_sum(x, owner, num_segments=n_m)  # noqa: E731
    Nts = seg(jnp.einsum("pmn,cmn->mpc", Jtm, Jsm))  # (n_m, P, 2)
    Nts = jnp.transpose(Nts, (1, 0, 2)).reshape(P, 2 * n_m)
    unused = (~prob.reset.reshape(-1)).astype(r.dtype)
    Nss_blocks = seg(jnp.einsum("amn,bmn->mab", Jsm, Jsm)) + unused[:, None, None] * jnp.eye(2)
    N = jnp.block([[A @ A.T, Nts], [Nts.T, _block_diag(Nss_blocks)]])
    # J here is the Jacobian of the residual itself, so the gradient of ½ r·r is Jᵀ r
    g = jnp.concatenate([A @ rf, seg(jnp.einsum("cmn,mn->mc", Jsm, rm)).reshape(-1)])
    return r, 0.5 * jnp.sum(rf * rf), g, N


def _block_diag(blocks):
    S = blocks.shape[0]
    eye = jnp.eye(S)
    return jnp.einsum("st,sab->satb", eye, blocks).reshape(2 * S, 2 * S)


_normal_jit = eqx.filter_jit(_normal)
_predict_jit = eqx.filter_jit(_predict)


def _split(prob, w):
    P = prob.n_params
    return w[:P], w[P:].reshape(prob.reset.shape + (2,))


def _loss(prob, smooth, w):
    """½ Σ r² over the flat variables w = (θ, states)."""
    th, st = _split(prob, w)
    r = _residual(prob, th, st, smooth)
    return 0.5 * jnp.sum(r * r)


# L-BFGS in whitened variables. Its gradients come from outside the step (the forward-mode
# Jacobian for the exact switch, reverse mode for the smoothed one), so the line search
# needs only loss values: a backtracking (Armijo) search from the full step, which in the
# whitened variables is the Gauss–Newton step.
_OPT = optax.lbfgs(memory_size=10, scale_init_precond=False,
                   linesearch=optax.scale_by_backtracking_linesearch(
                       max_backtracking_steps=30, decrease_factor=0.5, store_grad=False))


@eqx.filter_jit
def _lbfgs_step(prob, smooth, w0, M, z, state, value, grad_w):
    f = lambda z: _loss(prob, smooth, w0 + M @ z)  # noqa: E731
    grad = M.T @ grad_w
    updates, state = _OPT.update(grad, state, z, value=value, grad=grad, value_fn=f)
    return z + updates, state


@eqx.filter_jit
def _smooth_value_and_grad(prob, smooth, w):
    return jax.value_and_grad(lambda w: _loss(prob, smooth, w))(w)


def _cholesky(N):
    """Jacobi scaling d and Cholesky factor of the scaled normal matrix (a hair of ridge)."""
    N = np.asarray(N)
    d = np.sqrt(np.maximum(np.diag(N), 1e-300))
    return d, np.linalg.cholesky(N / d[:, None] / d[None, :] + 1e-10 * np.eye(len(d)))


def _whiten(factor):
    """M with w = w0 + M z making Mᵀ N M = I, from ``_cholesky(N)``."""
    d, Lc = factor
    return jnp.asarray(np.linalg.solve(Lc.T, np.eye(len(d))) / d[:, None])


def _gn_decrease(factor, g):
    """½ gᵀ N⁻¹ g: the decrease a Gauss–Newton step would bring."""
    d, Lc = factor
    z = np.linalg.solve(Lc, np.asarray(g) / d)
    return 0.5 * float(z @ z)


# ---------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Fit:
    """The result of `gj.fit`.

    - ``pair``: the fitted `GearPair` (free fields fitted, gauge applied; others the template's).
    - ``table``: a pandas DataFrame, one row per free parameter (``delta_p[3]``, …) with
      ``value``, ``se`` (standard error) and ``unit`` (SI).
    - ``covariance``: covariance of the table's values (rows and columns in table order).
    - ``loss_history``: the exact-switch loss ½ Σ r² (units of b₀²) after each iteration.
    - ``t``, ``record``, ``model``, ``residual``: record times [s], the record, the fitted
      model and record − model [m] (``quantity`` says DTE or TE). Samples outside the
      whole meshes used are NaN in ``model`` and ``residual``.
    - ``sigma``: the residual standard deviation s [m] that scales the covariance.
    - ``converged``: the last Gauss–Newton step predicted a decrease below ``tol`` · s²
      (smoothed switch: the smoothed loss's whitened gradient is that small at the last width).
    - ``gauge``: how the common pitch-deviation offset was fixed (``None`` when not needed).
    - ``first_mesh``: the mesh at t = 0 (found when the record's was ``None``);
      ``phase_scores``: the first-guess loss of every candidate phase when it was searched.
    - ``continuity``: per segment join, |x̄_end − x̄_start| of consecutive segments [m].
    - ``contact_lost``: fraction of model samples out of forward contact.
    - ``failed_segments``: segments whose integration failed at the optimum (their samples
      count as misfit).
    - ``gradient``: ``"exact"`` or ``"smooth"``; ``iterations``, ``evaluations``, ``wall_s``.
    - ``notes``: what the fit decided on its own (initial guess, rank deficiency, …).
    """

    pair: GearPair
    table: pd.DataFrame
    covariance: np.ndarray
    loss_history: np.ndarray
    t: np.ndarray
    record: np.ndarray
    model: np.ndarray
    residual: np.ndarray
    quantity: str
    sigma: float
    converged: bool
    gauge: str | None
    first_mesh: int
    phase_scores: np.ndarray | None
    continuity: np.ndarray
    contact_lost: float
    failed_segments: tuple
    free: tuple
    gradient: str
    segment_meshes: int
    iterations: int
    evaluations: int
    wall_s: float
    notes: tuple

    @property
    def gauge_field(self) -> str | None:
        """The field whose sum was fixed to zero (``"delta_g"`` or ``"delta_p"``), or None."""
        if not self.gauge:
            return None
        return "delta_p" if self.gauge.startswith("sum of delta_p") else "delta_g"

    def value(self, field):
        """The fitted value(s) of a free ``field`` as a numpy array (SI)."""
        return self._rows(field)["value"].to_numpy()

    def se(self, field):
        """The standard error(s) of a free ``field`` (SI)."""
        return self._rows(field)["se"].to_numpy()

    def _rows(self, field):
        if field not in self.free:
            raise ValueError(f"{field!r} was not fitted; free fields: {list(self.free)}")
        idx = [n for n in self.table.index if n == field or n.startswith(field + "[")]
        return self.table.loc[idx]

    def save(self, directory):
        """Write ``pair.json`` (`GearPair.from_json` reads it), ``parameters.csv`` (the
        table), ``residual.npz`` (t, record, model, residual, loss_history, covariance,
        continuity), ``fit.json`` (the scalars and notes) and ``summary.txt`` into
        ``directory``; returns the paths. `Fit.load` reads the directory back."""
        import json
        from pathlib import Path

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.pair.to_json(out / "pair.json")
        self.table.to_csv(out / "parameters.csv")
        np.savez(out / "residual.npz", t=self.t, record=self.record, model=self.model,
                 residual=self.residual, loss_history=self.loss_history,
                 covariance=self.covariance, names=np.asarray(self.table.index, dtype=str),
                 continuity=self.continuity,
                 phase_scores=np.asarray([] if self.phase_scores is None else self.phase_scores))
        meta = {k: getattr(self, k) for k in _SCALARS}
        meta["free"], meta["failed_segments"], meta["notes"] = \
            list(self.free), list(self.failed_segments), list(self.notes)
        meta["phase_scores"] = self.phase_scores is not None
        (out / "fit.json").write_text(json.dumps(meta, indent=1) + "\n")
        (out / "summary.txt").write_text(self.summary() + "\n")
        return [out / n for n in ("pair.json", "parameters.csv", "residual.npz", "fit.json",
                                  "summary.txt")]

    @classmethod
    def load(cls, directory) -> "Fit":
        """A `Fit` from a directory written by `Fit.save` (bit for bit the saved values)."""
        import json
        from pathlib import Path

        import pandas as pd

        d = Path(directory)
        need = [n for n in ("pair.json", "parameters.csv", "residual.npz", "fit.json")
                if not (d / n).exists()]
        if need:
            raise ValueError(f"{str(d)!r} is not a saved gj.Fit (Fit.save): {need} missing")
        meta = json.loads((d / "fit.json").read_text())
        table = pd.read_csv(d / "parameters.csv", index_col="parameter")
        with np.load(d / "residual.npz", allow_pickle=False) as z:
            arr = {k: z[k] for k in z.files}
        if list(arr["names"]) != list(table.index):
            raise ValueError(f"{str(d)!r}: parameters.csv and residual.npz name different "
                             "parameters")
        return cls(pair=GearPair.from_json(d / "pair.json"), table=table,
                   covariance=arr["covariance"], loss_history=arr["loss_history"], t=arr["t"],
                   record=arr["record"], model=arr["model"], residual=arr["residual"],
                   phase_scores=arr["phase_scores"] if meta.pop("phase_scores") else None,
                   continuity=arr["continuity"], free=tuple(meta.pop("free")),
                   failed_segments=tuple(meta.pop("failed_segments")),
                   notes=tuple(meta.pop("notes")), **meta)

    def summary(self) -> str:
        lines = [f"gearjax fit: {len(self.table)} parameters, {len(self.record)} samples, "
                 f"{self.segment_meshes}-mesh segments, gradient {self.gradient}",
                 f"converged: {self.converged} after {self.iterations} iterations "
                 f"({self.evaluations} Jacobians, {self.wall_s:.1f} s); residual s = "
                 f"{self.sigma * 1e6:.4g} um; first mesh {self.first_mesh}",
                 f"gauge: {self.gauge}" if self.gauge else "gauge: not needed"]
        lines += [f"note: {n}" for n in self.notes]
        for name, row in self.table.iterrows():
            lines.append(f"  {name:<24s} {row['value']: .6g} ± {row['se']:.3g} {row['unit']}")
        return "\n".join(lines)

    def __repr__(self):
        return (f"Fit({len(self.table)} parameters, converged={self.converged}, "
                f"sigma={self.sigma * 1e6:.3g} um, free={list(self.free)})")


_SCALARS = ("quantity", "sigma", "converged", "gauge", "first_mesh", "contact_lost", "gradient",
            "segment_meshes", "iterations", "evaluations", "wall_s")


# ---------------------------------------------------------------------------------------
# Setting up
# ---------------------------------------------------------------------------------------
def _check_free(free, template):
    if isinstance(free, str):
        free = tuple(s.strip() for s in free.split(",") if s.strip())
    try:
        free = tuple(free)
    except TypeError:
        raise ValueError(f"free must be a sequence of GearPair field names, got {free!r}") from None
    if not free:
        raise ValueError(f"free must name at least one field; allowed: {list(FREE_FIELDS)}")
    for f in free:
        if f == "omega_m":
            raise ValueError("free: omega_m cannot be fitted; the mesh frequency is the record's "
                             "omega_m (the time base of the samples)")
        if f not in FREE_FIELDS:
            raise ValueError(f"free: {f!r} is not a numeric GearPair field that can be fitted; "
                             f"allowed: {list(FREE_FIELDS)}")
    dup = sorted({f for f in free if free.count(f) > 1})
    if dup:
        raise ValueError(f"free: {dup} given more than once")
    for amp, ph in _HARMONIC_PAIRS.items():
        for f in (amp, ph):
            if f in free and np.asarray(getattr(template, amp)).size == 0:
                raise ValueError(f"free: {f!r} but the template has no {amp}; give the template "
                                 f"the number of harmonics to fit, e.g. {amp}=(0.0, 0.0)")
    return free


def _blocks(free, template, gauge):
    blocks: list[tuple[str, str, str | None, int]] = []
    done = set()
    for f in free:
        if f in done:
            continue
        if f in _HARMONIC_PAIRS and _HARMONIC_PAIRS[f] in free:
            n = np.asarray(getattr(template, f)).size
            blocks.append(("polar", f, _HARMONIC_PAIRS[f], 2 * n))
            done |= {f, _HARMONIC_PAIRS[f]}
            continue
        if f in _HARMONIC_PAIRS.values():
            amp = next(a for a, p in _HARMONIC_PAIRS.items() if p == f)
            if amp in free:
                continue  # handled with its amplitude
        size = int(np.asarray(getattr(template, f)).size)
        if f in ("delta_p", "delta_g") and gauge == f:
            blocks.append(("gauge", f, None, size - 1))
        elif f in _LOG or (f in _HARMONIC_PAIRS):
            blocks.append(("log", f, None, size))
        else:
            blocks.append(("lin", f, None, size))
        done.add(f)
    return tuple(blocks)


def _zero_sum_basis(Z):
    """Orthonormal basis (Z, Z−1) of the vectors with zero sum (Helmert)."""
    H = np.zeros((Z, Z - 1))
    for j in range(1, Z):
        H[:j, j - 1] = 1.0 / math.sqrt(j * (j + 1))
        H[j, j - 1] = -j / math.sqrt(j * (j + 1))
    return H


def _pack(prob: _Problem, si: dict) -> np.ndarray:
    """Internal parameter vector from SI field values (numpy)."""
    parts = []
    for kind, field, pfield, size in prob.blocks:
        sc = float(prob.scales[_SCALE[field]])
        val = np.atleast_1d(np.asarray(si[field], dtype=float))
        if kind == "polar":
            ph = np.atleast_1d(np.asarray(si[pfield], dtype=float))
            parts += [val * np.cos(ph) / sc, val * np.sin(ph) / sc]
            # (0, 0) is where (κ, φ) is not smooth: start a hair away so gradients exist
            zero = (val == 0)
            parts[-2] = np.where(zero, 1e-9, parts[-2])
        elif kind == "log":
            parts.append(np.log(np.maximum(val / sc, 1e-6)))
        elif kind == "gauge":
            parts.append(np.asarray(prob.basis).T @ (val / sc))
        else:
            parts.append(val / sc)
    return np.concatenate(parts) if parts else np.zeros(0)


def _template_si(pair: GearPair) -> dict:
    names = ["m_eq", "k0", "zeta", "backlash", "Fm", "stiffness_harmonics", "stiffness_phases",
             "te_harmonics", "te_phases", "force_harmonics", "force_phases", "delta_p", "delta_g"]
    return {n: jnp.asarray(getattr(pair, n), dtype=float) for n in names}


def mesh_layout(record: TERecord, first_mesh: int):
    """(samples per mesh, index of the first sample of the first whole mesh, whole meshes)."""
    spm_f = record.samples_per_mesh
    spm = int(round(spm_f))
    if abs(spm_f - spm) > 1e-6 * spm or spm < 2:
        raise ValueError(f"record: {spm_f:.6g} samples per mesh; the fit needs an integer number "
                         f">= 2 of samples per mesh (resample with record.resample(n))")
    off = record.t[0] / record.dt
    if abs(off - round(off)) > 1e-6:
        raise ValueError("record: t[0] is not a whole number of sample steps after the start of "
                         f"mesh first_mesh (t[0] / dt = {off:.6g}); t = 0 must fall on a sample")
    off = int(round(off))  # samples since t = 0, the start of mesh first_mesh
    i0 = (-off) % spm  # first sample at a mesh start
    mesh0 = first_mesh + (off + i0) // spm
    n_whole = (len(record) - i0) // spm
    if n_whole < 2:
        raise ValueError(f"record: {n_whole} whole meshes; the fit needs at least 2")
    return spm, i0, mesh0, n_whole


def _data(record: TERecord, template: GearPair, spm, i0, n_whole, e_free):
    """Whole-mesh samples (M, spm) in units of b0, DTE-equivalent unless the model adds e."""
    b0 = template.backlash / 2
    x = record.values[i0:i0 + n_whole * spm].reshape(n_whole, spm) / b0
    te_model = record.quantity == "te" and e_free
    if record.quantity == "te" and not e_free:
        m = template.nondim()
        s = float(m.T) * np.arange(spm) / spm
        x = x - np.asarray(m.te(s))[None, :]  # TE − e(t) = DTE (e is the template's, known)
    return x, te_model


def _segment_states(x, spm, L, n_seg, h):
    """Start state of each segment from the data: a local quadratic fit over 7 samples."""
    flat = x.reshape(-1)
    fin = np.flatnonzero(np.isfinite(flat))  # the 7 nearest samples that are not missing
    out = np.zeros((n_seg, 2))
    for i in range(n_seg):
        j = i * L * spm
        pos = int(np.searchsorted(fin, j))
        lo = max(0, min(pos - 3, len(fin) - 7))
        idx = fin[lo:lo + 7]
        c = np.polyfit((idx - j) * h, flat[idx], 2)
        out[i] = c[2], c[1]
    return out


def _linear_guess(x, template, free, first, spm, gauge):
    """The first guess from the forward-contact linearisation (see the module docstring).

    Returns SI values for the free fields it estimates (deviations, harmonics, F_m); the
    others keep the template's values."""
    m = template.nondim()
    b0 = template.backlash / 2
    Om, zeta, Fb = float(m.Omega), float(m.zeta), float(m.Fm)
    M = x.shape[0]
    T = 2 * np.pi / Om
    h = T / spm
    Ad, Bd = _zoh(zeta, h)
    k = first + np.arange(M)
    ip, ig = k % template.Zp, k % template.Zg
    dev_fields, Uall, known = _deviation_inputs(template, m, free, ip, ig)
    G, g_known, free_resp = _responses(Ad, Bd, Uall, known, spm)
    harm, n_h = _harmonic_columns(template, M, spm)
    Fm_free = "Fm" in free
    gcols, T_map = _gauge_columns(G, template, dev_fields, gauge)
    design = [gcols, free_resp, harm]
    rhs = x.reshape(-1) - g_known
    if Fm_free:
        design.append(np.ones((M * spm, 1)))
    else:
        rhs = rhs - (1.0 + Fb)
    D = np.concatenate(design, axis=1)
    have = np.isfinite(rhs)  # missing samples are left out
    coef, *_ = np.linalg.lstsq(D[have], rhs[have], rcond=None)
    resid = rhs[have] - D[have] @ coef
    out = {}
    nd = gcols.shape[1]
    dev = T_map @ coef[:nd]
    off = 0
    for f in dev_fields:
        Z = template.Zp if f == "delta_p" else template.Zg
        out[f] = dev[off:off + Z] * b0
        off += Z
    hc = coef[nd + 2:nd + 2 + 2 * n_h]
    X = hc[0::2] - 1j * hc[1::2]  # Σ a cos + b sin = Re[(a − i b) e^{i n θ}]
    w = np.arange(1, n_h + 1) * Om
    H = 1.0 / (1.0 - w**2 + 2j * zeta * w)
    Fb_hat = (coef[-1] - 1.0) if Fm_free else Fb
    if Fm_free:
        out["Fm"] = Fb_hat * template.k0 * b0
    out.update(_harmonics_from_response(template, free, X, H, Fb_hat))
    # second order: the stiffness ripple raises the mean deflection by
    # F̄ Σ κ_n² Re H(nΩ) / 2 (mean of −ε w₁); the per-mesh levels put it into δ_k
    kap = np.asarray(template.stiffness_harmonics)
    c2 = _ripple_deflection(np.asarray(out.get("stiffness_harmonics", kap)), Fb_hat, H, n_h)
    if not Fm_free:
        if "delta_p" in out and gauge != "delta_p":
            out["delta_p"] = out["delta_p"] - c2 * b0
        elif "delta_g" in out:
            out["delta_g"] = out["delta_g"] + c2 * b0
    return out, float(np.sqrt(np.mean(resid**2)))


def _zoh(zeta, h):
    """(Ad, Bd): y' = A y + B u discretised exactly over one sample of a held input."""
    A = np.array([[0.0, 1.0], [-1.0, -2 * zeta]])
    from scipy.linalg import expm

    E = expm(np.block([[A, np.array([[0.0], [1.0]])], [np.zeros((1, 3))]]) * h)
    return E[:2, :2], E[:2, 2]


def _deviation_inputs(template, m, free, ip, ig):
    """(free deviation fields, their per-mesh input columns (M, ΣZ), the known deviations'
    per-mesh input (M,)) in units of b0."""
    M = ip.shape[0]
    # pitch-deviation columns: response of x to a unit δ on the teeth of each mesh
    dev_fields = [f for f in ("delta_p", "delta_g") if f in free]
    U = []
    for f in dev_fields:
        Z = template.Zp if f == "delta_p" else template.Zg
        ind = np.zeros((M, Z))
        ind[np.arange(M), ip if f == "delta_p" else ig] = 1.0 if f == "delta_p" else -1.0
        U.append(ind)
    Uall = np.concatenate(U, axis=1) if U else np.zeros((M, 0))
    # the deviations not fitted are known: their response is subtracted as data
    known = np.zeros(M)
    if "delta_p" not in free:
        known += np.asarray(m.delta_p)[ip]
    if "delta_g" not in free:
        known -= np.asarray(m.delta_g)[ig]
    return dev_fields, Uall, known


def _responses(Ad, Bd, Uall, known, spm):
    """(G, g_known, free_resp): the sampled responses (M·spm, ·) of x to the free deviation
    inputs, to the known ones, and to the start state (y0 = e_1, e_2)."""
    M = Uall.shape[0]
    from scipy.signal import lfilter, ss2tf

    # x_n of y_{n+1} = Ad y_n + Bd u_n, x = y[0], zero start: a discrete transfer function
    num, den = ss2tf(Ad, Bd[:, None], np.array([[1.0, 0.0]]), np.zeros((1, 1)))

    def respond(u_mesh):  # (M, c) inputs per mesh -> (M*spm, c) responses, zero start
        return lfilter(num[0], den, np.repeat(u_mesh, spm, axis=0), axis=0)

    resp = respond(np.concatenate([Uall, known[:, None]], axis=1))
    G, g_known = resp[:, :-1], resp[:, -1]
    # free response x_n = [Ad^n y0]_0 from the unknown start state (y0 = e_1, e_2): it obeys
    # the recurrence of the denominator, so it is the impulse response of
    # (x_0 + (x_1 + a_1 x_0) z⁻¹) / den(z)
    impulse = np.zeros(M * spm)
    impulse[0] = 1.0
    free_resp = np.stack([lfilter([e[0], (Ad @ e)[0] + den[1] * e[0]], den, impulse)
                          for e in np.eye(2)], axis=1)
    return G, g_known, free_resp


def _harmonic_columns(template, M, spm):
    """(columns (M·spm, 2 n_h) of cos, sin of the mesh harmonics 1..n_h, n_h)."""
    jj = np.tile(np.arange(spm), M)
    n_h = max(np.asarray(template.stiffness_harmonics).size,
              np.asarray(template.te_harmonics).size, 1)
    harm = []
    for n in range(1, n_h + 1):
        harm += [np.cos(2 * np.pi * n * jj / spm), np.sin(2 * np.pi * n * jj / spm)]
    return np.stack(harm, axis=1), n_h


def _gauge_columns(G, template, dev_fields, gauge):
    """(deviation columns in the gauged coordinates, T_map back to one column per tooth)."""
    if gauge in dev_fields:
        off = 0 if gauge == "delta_p" or "delta_p" not in dev_fields else template.Zp
        Zgau = template.Zp if gauge == "delta_p" else template.Zg
        basis = _zero_sum_basis(Zgau)
        full = np.eye(G.shape[1])
        T_map = np.concatenate([full[:, :off], full[:, off:off + Zgau] @ basis,
                                full[:, off + Zgau:]], axis=1)
        return G @ T_map, T_map
    return G, np.eye(G.shape[1])


def _harmonics_from_response(template, free, X, H, Fb_hat):
    """The free stiffness (or, failing that, static-error) harmonics in SI from the response
    harmonics X, divided by the linear frequency response H."""
    b0 = template.backlash / 2
    out = {}
    kap = np.asarray(template.stiffness_harmonics)
    E_t = (np.asarray(template.te_harmonics) / b0) * np.exp(1j * np.asarray(template.te_phases))
    if ("stiffness_harmonics" in free or "stiffness_phases" in free) and abs(Fb_hat) > 1e-12:
        nk = kap.size
        Et = np.zeros(nk, complex)
        Et[:min(nk, E_t.size)] = E_t[:nk]
        K = (Et - X[:nk] / H[:nk]) / Fb_hat
        if "stiffness_harmonics" in free:
            out["stiffness_harmonics"] = np.abs(K)
        if "stiffness_phases" in free:
            out["stiffness_phases"] = np.angle(K)
    elif "te_harmonics" in free or "te_phases" in free:
        ne = E_t.size
        Kt = np.zeros(ne, complex)
        nk = min(ne, kap.size)
        Kt[:nk] = kap[:nk] * np.exp(1j * np.asarray(template.stiffness_phases)[:nk])
        Ehat = X[:ne] / H[:ne] + Fb_hat * Kt
        if "te_harmonics" in free:
            out["te_harmonics"] = np.abs(Ehat) * b0
        if "te_phases" in free:
            out["te_phases"] = np.angle(Ehat)
    return out


def _ripple_deflection(kap, Fb_hat, H, n_h):
    """The mean deflection F̄ Σ κ_n² Re H(nΩ) / 2 (units of b0) the stiffness ripple κ adds."""
    nk = min(kap.size, n_h)
    return Fb_hat * float(np.sum(kap[:nk] ** 2 * H[:nk].real)) / 2


def _known_period(template, free):
    """The period (in meshes) of the known deviations: candidate phases for first_mesh=None."""
    from .._core.pitch import combination_period

    dp = np.asarray(template.delta_p) if "delta_p" not in free else np.zeros(template.Zp)
    dg = np.asarray(template.delta_g) if "delta_g" not in free else np.zeros(template.Zg)
    return combination_period(dp, dg)


# ---------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------
def fit(record: TERecord, template: GearPair,
        free=("stiffness_harmonics", "stiffness_phases", "delta_p", "delta_g"), *,
        gauge: str = "delta_g", segment_meshes: int = 8, initial: str = "auto",
        gradient: str = "exact", smooth_widths=(0.1, 0.03, 0.01), smooth_steps: int | None = None,
        schedule=None, max_iterations: int = 200, round_iterations: int = 6, tol: float = 1e-4,
        progress=False) -> Fit:
    """Fit the free fields of ``template`` to a transmission-error ``record``.

    **Arguments:**
    - ``record``: a `gj.TERecord` (DTE or TE) with an integer number of samples per mesh.
      ``record.first_mesh = None``: the phase of the combination cycle is searched (every
      candidate phase of the known deviations is scored by the first guess, the best few by
      the exact model); it needs the deviations of at least one gear to be known (not free).
    - ``template``: a `gj.GearPair` with the fixed fields and the starting values; its
      ``omega_m`` is replaced by the record's.
    - ``free``: field names (a sequence or a comma-separated string), from `FREE_FIELDS`.
    - ``gauge``: ``"delta_g"`` (default: the gear deviations sum to zero) or ``"delta_p"``;
      used when both deviations are free.
    - ``segment_meshes``: meshes per multiple-shooting segment.
    - ``initial``: ``"linear"`` (the linearised first guess), ``"template"`` (the template's
      values) or ``"auto"`` (whichever has the smaller exact loss).
    - ``gradient``: ``"exact"`` (forward mode through the exact switch) or ``"smooth"``
      (reverse mode through the smoothed switch at ``smooth_widths`` in units of b, with
      ``smooth_steps`` fixed Tsit5 steps per mesh).
    - ``max_iterations``: L-BFGS iterations in all; ``round_iterations`` per whitening round.
    - ``tol``: converged when a Gauss–Newton step would lower the loss by less than
      ``tol`` · s² (s² the residual variance), i.e. by far less than the noise resolves, or
      than 1e-22 per sample (units of b₀²: the engine's own accuracy, for noise-free records).
    - ``progress``: True prints one line per iteration to stderr; a callable gets
      ``(iteration, loss)``.

    **Returns:** a `gj.Fit`.
    """
    t_start = time.perf_counter()
    free, widths = _check_arguments(record, template, free, gauge, initial, gradient,
                                    segment_meshes, max_iterations, round_iterations, tol,
                                    smooth_widths)
    gauge_used = gauge if ("delta_p" in free and "delta_g" in free) else None
    lay = _layout(record, template.replace(omega_m=record.omega_m), free, gauge_used,
                  segment_meshes, schedule)
    notes: list[str] = []
    first, phase_scores = record.first_mesh, None
    if first is None:
        first, phase_scores = _search_phase(lay, notes)
    prob, theta, states = _starting_point(lay, first, initial, notes)
    opt = dict(gradient=gradient, widths=widths, smooth_steps=smooth_steps, tol=tol,
               round_iterations=round_iterations, n_obs=lay.n_obs, report=_reporter(progress))
    prob, w, (r, val, g, N), done, history, it, evals = _run_schedule(
        lay, first, prob, theta, states, max_iterations, opt, notes)
    if gradient == "smooth":
        notes.append(f"smoothed switch, widths {list(widths)} (units of b); loss_history holds "
                     "the smoothed loss, the table and residual are from the exact switch")
    L_used = _segment_length(prob, lay.L_final)
    if len(lay.schedule) > 1:
        notes.append(f"segment lengths {' -> '.join(map(str, lay.schedule))} meshes scheduled; "
                     f"final {L_used}")
    dof = lay.n_obs - prob.n_params - 2 * int(np.asarray(prob.reset).sum())
    # -- the result, exact switch ---------------------------------------------------------
    s2 = 2 * float(val) / dof
    th, st = _split(prob, w)
    values, se, cov, converged = _covariance(prob, th, N, g, s2, done, free, gradient=gradient,
                                             tol=tol, n_obs=lay.n_obs, notes=notes)
    table = _table(prob, free, values, se)
    si = _si(prob, th)
    fitted = lay.template.replace(**{f: np.asarray(si[f]) for f in free})
    pred = _predict_jit(prob, th, st)  # the optimum's integration, once for both
    model_vals = _model_on_record(record, lay, prob, pred[0])
    cont, lost, failed = _segments_at_optimum(prob, st, pred, lay, notes)
    b0 = float(prob.scales["b"])
    return Fit(pair=fitted, table=table, covariance=cov, loss_history=np.asarray(history),
               t=record.t, record=record.values, model=model_vals,
               residual=record.values - model_vals, quantity=record.quantity,
               sigma=float(np.sqrt(s2) * b0), converged=converged,
               gauge=(f"sum of {gauge_used} = 0 (the common offset of delta_p and delta_g is not "
                      "observable)") if gauge_used else None,
               first_mesh=int(first), phase_scores=phase_scores, continuity=cont,
               contact_lost=lost, failed_segments=failed, free=free, gradient=gradient,
               segment_meshes=L_used, iterations=it, evaluations=evals,
               wall_s=time.perf_counter() - t_start, notes=tuple(notes))


def _check_arguments(record, template, free, gauge, initial, gradient, segment_meshes,
                     max_iterations, round_iterations, tol, smooth_widths):
    """(the checked free fields, the smoothing widths as floats); raises on a bad argument."""
    if not isinstance(record, TERecord):
        raise TypeError("record must be a gj.TERecord (see gj.load_record), got "
                        f"{type(record).__name__}")
    if not isinstance(template, GearPair):
        raise TypeError(f"template must be a gj.GearPair, got {type(template).__name__}")
    free = _check_free(free, template)
    if gauge not in ("delta_g", "delta_p"):
        raise ValueError(f"gauge must be 'delta_g' or 'delta_p', got {gauge!r}")
    if initial not in ("auto", "linear", "template"):
        raise ValueError(f"initial must be 'auto', 'linear' or 'template', got {initial!r}")
    if gradient not in ("exact", "smooth"):
        raise ValueError(f"gradient must be 'exact' or 'smooth', got {gradient!r}")
    for name, val, lo in (("segment_meshes", segment_meshes, 1),
                          ("max_iterations", max_iterations, 1),
                          ("round_iterations", round_iterations, 1)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
    if not (isinstance(tol, (int, float)) and tol > 0):
        raise ValueError(f"tol must be > 0, got {tol!r}")
    widths = tuple(float(w) for w in np.atleast_1d(smooth_widths))
    if gradient == "smooth" and (not widths or any(not w > 0 for w in widths)):
        raise ValueError("smooth_widths must be positive widths (units of b), got "
                         f"{smooth_widths!r}")
    return free, widths


@dataclasses.dataclass(frozen=True)
class _Layout:
    """What every stage of one fit shares: the record in whole meshes, cut into S groups of
    L_final meshes (padded), the parameter layout and the template (omega_m the record's)."""

    template: GearPair
    free: tuple
    gauge: str | None
    omega_m: float
    spm: int
    i0: int  # first sample of the first whole mesh
    mesh0_rel: int  # that mesh, counted from first_mesh
    n_whole: int
    x_all: np.ndarray  # (n_whole, spm) in units of b0
    te_model: bool
    m0: Model
    h: float  # sample step, template time units
    L_final: int
    schedule: tuple
    blocks: tuple
    n_sub: int
    scales: dict
    basis: np.ndarray
    S: int
    data: np.ndarray  # (S, L_final, spm)
    mask: np.ndarray
    real: np.ndarray  # (S, L_final) True on meshes of the record
    states_data: np.ndarray  # (S, L_final, 2) start states from the data at every mesh

    @property
    def n_samples(self):
        """Samples in the whole meshes used (missing ones included)."""
        return self.n_whole * self.spm

    @property
    def n_obs(self):
        """Samples that count in the loss (whole meshes, not missing)."""
        return int(self.mask.sum())

    def problem(self, first_mesh, L):
        """The `_Problem` with segments of L meshes, mesh ``first_mesh`` at t = 0."""
        reset = (np.arange(self.L_final)[None, :] % L == 0) & self.real
        ks = first_mesh + self.mesh0_rel + self.L_final * np.arange(self.S)
        tpl = self.template
        return _Problem(Zp=tpl.Zp, Zg=tpl.Zg, blocks=self.blocks, L=self.L_final, spm=self.spm,
                        substeps=self.n_sub, te_model=self.te_model, tpl=_template_si(tpl),
                        scales={k: jnp.asarray(v) for k, v in self.scales.items()},
                        omega_m=jnp.asarray(self.omega_m), basis=jnp.asarray(self.basis),
                        data=jnp.asarray(self.data), mask=jnp.asarray(self.mask),
                        ks=jnp.asarray(ks), reset=jnp.asarray(reset))

    def start_values(self, first_mesh):
        """(template SI values, linear-guess SI values, the linear guess's rms misfit)."""
        guess, rms = _linear_guess(self.x_all, self.template, self.free,
                                   first_mesh + self.mesh0_rel, self.spm, self.gauge)
        si_t = {k: np.asarray(v) for k, v in _template_si(self.template).items()}
        si_l = dict(si_t)
        si_l.update(guess)
        return si_t, si_l, rms


def _layout(record, template, free, gauge_used, segment_meshes, schedule):
    """The `_Layout` of a fit of ``record``; raises when the record cannot carry the fit."""
    e_free = "te_harmonics" in free or "te_phases" in free
    spm, i0, mesh0_rel, n_whole = mesh_layout(record, 0)  # meshes counted from first_mesh
    x_all, te_model = _data(record, template, spm, i0, n_whole, e_free)
    L_final = int(min(segment_meshes, n_whole))
    schedule = _schedule(schedule, L_final)
    blocks = _blocks(free, template, gauge_used)
    _check_length(template, free, blocks, n_whole, spm, schedule, int(np.isfinite(x_all).sum()))
    m0 = template.nondim()
    n_sub = spm * max(1, math.ceil(_engine.auto_substeps(m0) / spm))
    if "k0" in free or "m_eq" in free:
        n_sub *= 2  # Ω may move: keep a margin on the substep length
    b0 = template.backlash / 2
    scales = {"1": 1.0, "b": b0, "2b": 2 * b0, "kb": template.k0 * b0, "k": template.k0,
              "m": template.m_eq}
    basis = _zero_sum_basis(template.Zg if gauge_used == "delta_g" else template.Zp) \
        if gauge_used else np.zeros((1, 0))
    h = float(m0.T) / spm
    x_dte = x_all - (np.asarray(m0.te(h * np.arange(spm)))[None, :] if te_model else 0.0)

    S = -(-n_whole // L_final)
    pad = S * L_final - n_whole
    have = np.isfinite(x_all)  # missing samples (dropouts) carry no weight
    data = np.concatenate([np.where(have, x_all, 0.0),
                           np.zeros((pad, spm))]).reshape(S, L_final, spm)
    mask = np.concatenate([have.astype(float), np.zeros((pad, spm))]).reshape(S, L_final, spm)
    real = np.arange(S * L_final).reshape(S, L_final) < n_whole
    states_data = np.concatenate([_segment_states(x_dte, spm, 1, n_whole, h),
                                  np.zeros((pad, 2))]).reshape(S, L_final, 2)
    return _Layout(template=template, free=free, gauge=gauge_used, omega_m=record.omega_m,
                   spm=spm, i0=i0, mesh0_rel=mesh0_rel, n_whole=n_whole, x_all=x_all,
                   te_model=te_model, m0=m0, h=h, L_final=L_final, schedule=schedule,
                   blocks=blocks, n_sub=n_sub, scales=scales, basis=basis, S=S, data=data,
                   mask=mask, real=real, states_data=states_data)


def _schedule(schedule, L_final):
    """The segment lengths of the stages (a tuple of ints, increasing, dividing L_final)."""
    if schedule is None:
        schedule = [1]
        for q in range(2, L_final + 1):
            if L_final % q == 0 and q >= 2 * schedule[-1]:
                schedule.append(q)
        if schedule[-1] != L_final:
            schedule.append(L_final)
    schedule = tuple(schedule)
    if (not schedule or any(isinstance(q, bool) or int(q) != q or q < 1 or L_final % int(q)
                            for q in schedule) or list(schedule) != sorted(set(schedule))):
        raise ValueError(f"schedule must be increasing segment lengths that divide "
                         f"segment_meshes = {L_final}, got {schedule!r}")
    return tuple(int(q) for q in schedule)


def _check_length(template, free, blocks, n_whole, spm, schedule, n_obs=None):
    """None; raises when the record has too few samples, or meshes, for what is free."""
    n_params = sum(b[3] for b in blocks)
    n_obs = n_whole * spm if n_obs is None else n_obs
    S1 = -(-n_whole // schedule[0])
    if n_obs <= n_params + 2 * S1:
        # each mesh of the first stage adds spm samples and 2 / schedule[0] states
        per_mesh = spm * n_obs / max(n_whole * spm, 1) - 2 / schedule[0]
        need = math.ceil((n_params + 1) / per_mesh) if per_mesh > 0 else None
        how = (f"needs a record of at least {need} meshes (it has {n_whole}): use a longer "
               "record" if need else "gets no more samples than states from a mesh: use a "
               "longer record with more samples per mesh")
        raise ValueError(f"record: {n_obs} samples in whole meshes for {n_params} parameters and "
                         f"{2 * S1} segment states; the fit {how}, or a schedule that starts "
                         "with longer segments")
    # every free deviation must mesh in the record
    short = [f"{f} ({Z} teeth)" for f, Z in (("delta_p", template.Zp), ("delta_g", template.Zg))
             if f in free and n_whole < Z]
    if short:
        need = max(Z for f, Z in (("delta_p", template.Zp), ("delta_g", template.Zg)) if f in free)
        raise ValueError(f"record: only {n_whole} whole meshes, so some teeth never mesh; "
                         f"free {', '.join(short)} needs a record of at least {need} meshes "
                         "(one mesh per tooth)")


def _search_phase(lay, notes):
    """(first_mesh, the first-guess score of every candidate phase) for first_mesh=None."""
    free = lay.free
    if "delta_p" in free and "delta_g" in free:
        raise ValueError("record.first_mesh is None, but with delta_p and delta_g both free "
                         "the phase of the combination cycle only relabels the teeth; give "
                         "first_mesh or fix one gear's deviations")
    period = _known_period(lay.template, free)
    scores = np.array([lay.start_values(p)[2] for p in range(period)])
    best = np.argsort(scores)[: min(3, period)]
    exact = []
    for p in best:
        prob_p = lay.problem(int(p), lay.schedule[0])
        si_t, si_l, _ = lay.start_values(int(p))
        exact.append(min(_exact_loss(prob_p, _pack(prob_p, si), lay.states_data)
                         for si in (si_t, si_l)))
    first = int(best[int(np.argmin(exact))])
    notes.append(f"first_mesh searched over {period} phases of the known deviations: {first}")
    return first, scores


def _starting_point(lay, first, initial, notes):
    """(the first stage's `_Problem`, the starting parameters θ, the starting states)."""
    prob = lay.problem(first, lay.schedule[0])
    si_t, si_l, _ = lay.start_values(first)
    th_t, th_l = _pack(prob, si_t), _pack(prob, si_l)
    st0 = lay.states_data
    if initial == "auto":
        lt = _exact_loss(prob, th_t, st0)
        ll = _exact_loss(prob, th_l, st0)
        initial_used = "linear" if ll <= lt else "template"
        notes.append(f"initial guess: {initial_used} (exact loss {0.5 * min(ll, lt):.4g} against "
                     f"{0.5 * max(ll, lt):.4g})")
    else:
        initial_used = initial
    theta = jnp.asarray(th_l if initial_used == "linear" else th_t)
    return prob, theta, jnp.asarray(st0)


def _run_schedule(lay, first, prob, theta, states, max_iterations, opt, notes):
    """(prob, w, (r, loss, g, N) at w, done, loss history, iterations, Jacobian evaluations)
    of the last stage kept of the segment-length schedule."""
    schedule = lay.schedule
    history, it, evals = [], 0, 0
    w: Any = None  # the stage's results (arrays), set by the first stage
    kept = r = val = g = N = done = w
    for q, L in enumerate(schedule):
        if q > 0:
            # the new segments start where old ones did: their start states carry over
            prob = lay.problem(first, L)
            kept = (w, (r, val, g, N), schedule[q - 1], done)
        budget = max_iterations - it if q == len(schedule) - 1 else \
            max(1, (max_iterations - it) // (len(schedule) - q))
        w, (r, val, g, N), hist, n_it, n_ev, done = _optimise(
            prob, jnp.concatenate([theta, states.reshape(-1)]), budget, it, **opt)
        theta, states = _split(prob, w)
        history += hist
        it += n_it
        evals += n_ev
        if kept is not None and float(val) > 1.2 * float(kept[1][1]):
            # longer segments fit worse: sensitive dynamics; keep the shorter ones
            w, (r, val, g, N), L_back, done = kept
            prob = lay.problem(first, L_back)
            history.append(float(val))
            notes.append(f"{L}-mesh segments fit worse than {L_back}-mesh ones (loss "
                         f"{float(hist[-1]):.4g} against {float(val):.4g}): the dynamics are too "
                         f"sensitive for long segments; kept {L_back}-mesh segments")
            break
    return prob, w, (r, val, g, N), done, history, it, evals


def _segment_length(prob, L_final):
    """The segment length (meshes) of ``prob``'s layout."""
    reset = np.asarray(prob.reset)
    return int(np.diff(np.nonzero(reset.reshape(-1))[0][:2])[0]) \
        if int(reset.sum()) > 1 else L_final


def _covariance(prob, th, N, g, s2, done, free, *, gradient, tol, n_obs, notes):
    """(values, standard errors, covariance) of the reported quantities at θ = th, and
    whether the fit converged."""
    Nn = np.asarray(N)
    d = np.sqrt(np.maximum(np.diag(Nn), 1e-300))
    Nd = Nn / d[:, None] / d[None, :]
    ev, V = np.linalg.eigh(Nd)
    small = ev < 1e-12 * ev.max()
    if np.any(small):
        notes.append(f"Gauss–Newton matrix rank-deficient ({int(small.sum())} directions): some "
                     "parameters are not identifiable from this record; their standard errors "
                     "are infinite")
    inv_ev = np.where(small, 0.0, 1.0 / np.where(small, 1.0, ev))
    Ninv = (V * inv_ev) @ V.T / d[:, None] / d[None, :]
    Cw = Ninv * s2
    if gradient == "exact":
        pred = 0.5 * float(np.asarray(g) @ Ninv @ np.asarray(g))
        converged = bool(pred <= tol * s2 + 1e-22 * n_obs)
    else:
        converged = bool(done)  # the smoothed loss is flat at the last width
    P = prob.n_params
    C_th = Cw[:P, :P]
    rep = lambda t: _reported(prob, t, free)  # noqa: E731
    values = np.asarray(rep(th))
    G = np.asarray(jax.jacfwd(rep)(th))
    cov = G @ C_th @ G.T
    if np.any(small):
        # directions with no information: infinite variance on what they touch
        Vs = V[:, small][:P] / d[:P, None]
        touched = np.any(np.abs(G @ Vs) > 1e-8 * (np.abs(G).max() + 1e-300), axis=1)
        cov[touched, :] = np.nan
        cov[:, touched] = np.nan
    se = np.sqrt(np.where(np.isfinite(np.diag(cov)), np.maximum(np.diag(cov), 0.0), np.inf))
    return values, se, cov, converged


def _table(prob, free, values, se):
    """The parameter table: a DataFrame of value, se and unit, one row per free parameter."""
    names, units = _names_units(prob, free)
    import pandas as pd

    return pd.DataFrame({"value": values, "se": se, "unit": units},
                        index=pd.Index(names, name="parameter"))


def _model_on_record(record, lay, prob, out):
    """The fitted model [m] on the record's samples from the prediction ``out`` (units of
    b0; NaN outside the whole meshes used; computed at missing samples too)."""
    b0 = float(prob.scales["b"])
    out_b0 = np.asarray(out).reshape(-1)[:lay.n_samples]
    body = out_b0 * b0
    if record.quantity == "te" and not lay.te_model:
        body = body + np.tile(np.asarray(lay.m0.te(lay.h * np.arange(lay.spm))), lay.n_whole) * b0
    model_vals = np.full(len(record), np.nan)
    model_vals[lay.i0:lay.i0 + lay.n_samples] = body
    return model_vals


def _segments_at_optimum(prob, st, pred, lay, notes):
    """(continuity defects [m] at the segment joins, fraction of samples out of forward
    contact, the segments that failed to integrate) at the optimum, from its prediction
    ``pred`` (`_predict`'s output) and start states ``st``."""
    b0 = float(prob.scales["b"])
    _, R, bad, y_end = pred
    starts = np.nonzero(np.asarray(prob.reset).reshape(-1))[0]
    ye = np.asarray(y_end).reshape(-1, 2)
    sf = np.asarray(st).reshape(-1, 2)
    cont = np.abs(ye[starts[1:] - 1, 0] - sf[starts[1:], 0]) * b0
    lost = float(np.mean(np.asarray(R).reshape(-1)[:lay.n_samples] != 1))
    owner = np.asarray(_owner(prob))
    bad_m = np.asarray(bad).reshape(-1)[:lay.n_whole]
    failed = tuple(int(np.searchsorted(starts, o)) for o in np.unique(owner[:lay.n_whole][bad_m]))
    if failed:
        notes.append(f"segments {list(failed)} failed to integrate at the optimum")
    return cont, lost, failed


def _strong(tree):
    """Strip weak types (the optimiser state after init has some, after update none), so
    the L-BFGS step compiles once."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x)), tree)


def first_guess(record: TERecord, template: GearPair,
                free=("stiffness_harmonics", "stiffness_phases", "delta_p", "delta_g"), *,
                gauge: str = "delta_g") -> GearPair:
    """The first guess of `fit`, needing no optimisation: linear least squares on the
    forward-contact linearisation (see `gj.fit`); for Ω ≪ 1 the quasi-static estimate
    (per-mesh levels give δ_k plus the mean deflection, the within-mesh shape gives the
    stiffness harmonics). Fields it does not estimate (ζ, b, k₀, m_eq) keep the
    template's values. ``record.first_mesh`` must be known.

    **Returns:** a `gj.GearPair` (gauge applied when both deviations are free).
    """
    if not isinstance(record, TERecord):
        raise TypeError(f"record must be a gj.TERecord, got {type(record).__name__}")
    if not isinstance(template, GearPair):
        raise TypeError(f"template must be a gj.GearPair, got {type(template).__name__}")
    if record.first_mesh is None:
        raise ValueError("record.first_mesh is None: first_guess needs the mesh at t = 0 "
                         "(gj.fit searches it)")
    free = _check_free(free, template)
    if gauge not in ("delta_g", "delta_p"):
        raise ValueError(f"gauge must be 'delta_g' or 'delta_p', got {gauge!r}")
    gauge_used = gauge if ("delta_p" in free and "delta_g" in free) else None
    template = template.replace(omega_m=record.omega_m)
    spm, i0, mesh0, n_whole = mesh_layout(record, record.first_mesh)
    x, _ = _data(record, template, spm, i0, n_whole, "te_harmonics" in free or "te_phases" in free)
    guess, _ = _linear_guess(x, template, free, mesh0, spm, gauge_used)
    return template.replace(**{k: v for k, v in guess.items()})


def _optimise(prob, w, budget, it0, *, gradient, widths, smooth_steps, tol, round_iterations,
              n_obs, report):
    """Minimise the loss of one segment layout from w; returns (w, (r, loss, g, N) at w with
    the exact switch, the loss history, iterations, Jacobian evaluations)."""
    r, val, g, N = _normal_jit(prob, *_split(prob, w))
    history, it, evals = [float(val)], 0, 1
    dof = n_obs - prob.n_params - 2 * int(np.asarray(prob.reset).sum())

    def small(val, g, factor):
        return _gn_decrease(factor, g) <= tol * 2 * float(val) / dof + 1e-22 * n_obs

    if gradient == "exact":
        factor = _cholesky(N)
        done = small(val, g, factor)
        while it < budget and not done:
            M = _whiten(factor)  # a new round: whiten at the current point
            w0, z = w, jnp.zeros(w.shape[0])
            state = _strong(_OPT.init(z))
            for _ in range(round_iterations):
                z, state = _lbfgs_step(prob, None, w0, M, z, state, val, g)
                w = w0 + M @ z
                r, val, g, N = _normal_jit(prob, *_split(prob, w))
                it, evals = it + 1, evals + 1
                history.append(float(val))
                report(it0 + it, history[-1])
                factor = _cholesky(N)
                done = small(val, g, factor)
                if done or it >= budget:
                    break
        return w, (r, val, g, N), history, it, evals, done
    spm = prob.spm
    steps = smooth_steps or spm * max(1, math.ceil(128 / spm))
    if steps % spm:
        raise ValueError(f"smooth_steps must be a multiple of the samples per mesh ({spm}), "
                         f"got {steps}")
    per_width = max(1, budget // len(widths))
    for wd in widths:
        smooth = (wd, int(steps))
        n_it = 0
        while n_it < per_width:
            M = _whiten(_cholesky(N))  # whitened by the exact Gauss–Newton matrix
            w0, z = w, jnp.zeros(w.shape[0])
            state = _strong(_OPT.init(z))
            flat = False
            for _ in range(round_iterations):
                vs, gs = _smooth_value_and_grad(prob, smooth, w0 + M @ z)
                gz = np.asarray(M.T @ gs)
                if 0.5 * float(gz @ gz) <= tol * 2 * float(vs) / dof + 1e-22 * n_obs:
                    flat = True
                    break
                z, state = _lbfgs_step(prob, smooth, w0, M, z, state, vs, gs)
                it, n_it, evals = it + 1, n_it + 1, evals + 1
                history.append(float(vs))
                report(it0 + it, history[-1])
                if n_it >= per_width:
                    break
            w = w0 + M @ z
            r, val, g, N = _normal_jit(prob, *_split(prob, w))
            if flat:
                break
    return w, (r, val, g, N), history, it, evals, flat


def _exact_loss(prob, theta, states):
    """Σ r² with the exact switch (through the compiled `_predict`)."""
    r = _masked(prob, _predict_jit(prob, jnp.asarray(theta), jnp.asarray(states))[0])
    return float(jnp.sum(r * r))


def _reported(prob, theta, free):
    si = _si(prob, theta)
    return jnp.concatenate([jnp.atleast_1d(si[f]) for f in free])


def _names_units(prob, free):
    names, units = [], []
    for f in free:
        size = int(np.atleast_1d(np.asarray(prob.tpl[f])).size)
        if size == 1 and f in ("zeta", "Fm", "backlash", "k0", "m_eq"):
            names.append(f)
        else:
            names += [f"{f}[{i}]" for i in range(size)]
        units += [FREE_FIELDS[f]] * size
    return names, units


def _reporter(progress):
    if callable(progress):
        return progress
    if not progress:
        return lambda it, loss: None
    t0 = time.perf_counter()

    def rep(it, loss):
        sys.stderr.write(f"fit: iteration {it:4d}  loss {loss:.6e}  "
                         f"{time.perf_counter() - t0:7.1f} s\n")
        sys.stderr.flush()

    return rep

