"""Multi-time-scale Poincaré sections and identification of the steady motion (MODEL.md §3–4).

`poincare` samples the micro section Σ_μ (the state at the start of every mesh) or the
macro section Σ_M (every combination cycle of r meshes) after a transient. `classify`
names the motion from the micro-section points: the micro period p (a multiple of r), the
macro period n = p / r, the label (``P-n`` when r = 1, ``N-n`` when r > 1, ``aperiodic``
when no period is found, ``diverged``), the clusters the p points form on Σ_μ, and the
contact statistics. Everything is batched: a batch of initial conditions (B, 2) runs as one
engine call and the analysis is vectorised over the batch.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._core import validate as _validate
from .._core.engine import OK, Solver
from .._core.model import Model
from .._systems.base import AbstractSystem, as_system
from .._systems.capabilities import contact_points

__all__ = ["Section", "Motion", "poincare", "classify", "analyse_points"]


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Section:
    """Poincaré-section points after a transient.

    - ``points``: states (x̄, x̄'), shape (n_keep, 2), or (B, n_keep, 2) for a batch.
      Micro section: y_k for k = first, first + 1, …; macro section: y_{first + j r}.
    - ``scale``: ``"micro"`` or ``"macro"``; ``r``: the combination period.
    - ``first``: the mesh index of the first point (n_transient steps of the section
      after ``start``).
    - ``status``: engine status per trajectory (0 ok, 1 diverged, 2 non-finite, 3 too many
      kinks); points after a failure are NaN.
    - ``contact``: fractions of time in (forward, lost, back-side) contact over the kept
      meshes, (3,) or (B, 3); ``impacts``: entries into contact per mesh over the kept meshes.
    """

    points: np.ndarray
    scale: str
    r: int
    first: int
    status: np.ndarray
    contact: np.ndarray
    impacts: np.ndarray


_check_count = _validate.count


def poincare(model: Model | AbstractSystem, y0, n_transient: int, n_keep: int,
             scale: str = "micro", *, start: int = 0, solver: Solver | None = None) -> Section:
    """Section points after a transient, for one state (2,) or a batch of states (B, 2).

    **Arguments:**
    - ``model``: a `gj.Model`; ``y0``: the state at the start of mesh ``start``.
    - ``n_transient``, ``n_keep``: counted in steps of the section — meshes for
      ``scale="micro"``, combination cycles of r meshes for ``scale="macro"`` (so that
      macro points stay in phase with the combination cycle).
    - ``scale``: ``"micro"`` (Σ_μ, every mesh) or ``"macro"`` (Σ_M, every r meshes).

    **Returns:** a `Section`. Batch over models with ``jax.vmap`` of `gj.iterate` or by
    calling this per model; over states, pass (B, 2).
    """
    if scale not in ("micro", "macro"):
        raise ValueError(f"scale must be 'micro' or 'macro', got {scale!r}")
    n_transient = _check_count("n_transient", n_transient, 0)
    n_keep = _check_count("n_keep", n_keep, 1)
    sys = as_system(model, solver)
    y0 = sys.check_state(y0)
    r = sys.r
    step = sys.section_step(scale)
    first = int(start) + n_transient * step
    y, status = y0, None
    if n_transient:
        y, status = sys.block(y0, jnp.asarray(start), n_transient * step)
    pts, st2, contact, impacts = contact_points(sys, y, first, n_keep, step)
    st = st2 if status is None else jnp.where(status == OK, st2, status)
    failed = np.asarray(st != OK)
    pts = np.asarray(pts)
    if np.any(failed):
        pts = np.where(failed[..., None, None], np.nan, pts)
    return Section(points=pts, scale=scale, r=r, first=first, status=np.asarray(st),
                   contact=np.asarray(contact), impacts=np.asarray(impacts))


# ---------------------------------------------------------------------------------------
# Classification
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass
class Motion:
    """The identified steady motion, per initial condition (arrays over the batch; scalars
    for one state). Definitions: MODEL.md §4.

    - ``label``: ``"P-n"`` (r = 1), ``"N-n"`` (r > 1), ``"chaos"`` or ``"QP"`` (no period
      found; told apart by the largest Lyapunov exponent), ``"aperiodic"`` (no period and
      λ clearly negative, or λ not computed), ``"diverged"``.
    - ``micro_period`` p (0 if none), ``macro_period`` n = p / r (0 if none), ``r``.
    - ``n_clusters`` c and ``cluster_sizes`` (descending; padded with 0 to a common width)
      of the p points on Σ_μ; ``cluster_spread``: the largest cluster's diameter, in units
      of b (a *tight* cluster is small against the backlash).
    - ``contact``: time fractions in (forward, lost, back-side) contact over the kept
      meshes; ``impacts``: entries into contact per mesh.
    - ``residual``: the period test's residual max_k |y_{k+p} − y_k| / scale for the p found
      (for aperiodic motion, the smallest residual over the candidates tried);
      ``scale``: max(extent of the kept points, 1) in units of b.
    - ``lyapunov``, ``lyapunov_error``: largest Lyapunov exponent per unit τ and its
      standard error (NaN where not computed).
    - ``status``: engine status (0 ok).
    - ``points``: the kept micro-section points (…, n_keep, 2); ``cluster_id``: the cluster
      of each of them (−1 where not periodic), so the clusters can be coloured.
    - ``settled_by``: how the period was established: ``"window"`` (the kept points repeat),
      ``"shooting"`` (a slow transient; the stable orbit it approaches was found by Newton
      shooting and checked), or ``""`` (no period).
    - ``tol``, ``cluster_tol``, ``n_transient``, ``first``: the settings used.
    - ``orbit_points``: for the states settled by shooting, ``{index: points}``: the orbit's
      own micro points over two periods from step ``first + n_keep − 1`` (index into the
      flattened batch); ``None`` when there are none.
    """

    label: np.ndarray | str
    micro_period: np.ndarray
    macro_period: np.ndarray
    r: int
    n_clusters: np.ndarray
    cluster_sizes: np.ndarray
    cluster_spread: np.ndarray
    contact: np.ndarray
    impacts: np.ndarray
    residual: np.ndarray
    scale: np.ndarray
    lyapunov: np.ndarray
    lyapunov_error: np.ndarray
    status: np.ndarray
    points: np.ndarray
    cluster_id: np.ndarray
    settled_by: np.ndarray | str
    tol: float
    cluster_tol: float
    n_transient: int
    first: int
    orbit_points: object = None

    _PER_ITEM = ("label", "micro_period", "macro_period", "n_clusters", "cluster_sizes",
                 "cluster_spread", "contact", "impacts", "residual", "scale", "lyapunov",
                 "lyapunov_error", "status", "points", "cluster_id", "settled_by")

    @property
    def batched(self) -> bool:
        return np.ndim(self.label) == 1

    def __len__(self):
        if not self.batched:
            raise TypeError("a single Motion has no length")
        return len(self.label)

    def __getitem__(self, i):
        """The motion of initial condition ``i`` (or a sub-batch for a slice/mask)."""
        if not self.batched:
            raise TypeError("a single Motion cannot be indexed")
        return dataclasses.replace(self, **{f: getattr(self, f)[i] for f in self._PER_ITEM})

    def macro_points(self) -> np.ndarray:
        """The kept points that lie on the macro section Σ_M (mesh index a multiple of r)."""
        j = np.nonzero((self.first + np.arange(np.shape(self.points)[-2])) % self.r == 0)[0]
        return np.asarray(self.points)[..., j, :]

    def summary(self) -> str:
        """One line per initial condition."""
        items = [self] if not self.batched else [self[i] for i in range(len(self))]
        lines = []
        for m in items:
            sizes = [int(s) for s in np.atleast_1d(m.cluster_sizes) if s > 0]
            c = np.asarray(m.contact)
            lines.append(
                f"{m.label}: p = {int(m.micro_period)}, n = {int(m.macro_period)}, r = {m.r}, "
                f"c = {int(m.n_clusters)} {sizes}, spread {float(m.cluster_spread):.3g} b; "
                f"contact fwd/lost/back {c[0]:.3f}/{c[1]:.3f}/{c[2]:.3f}, "
                f"impacts/mesh {float(m.impacts):.3f}, residual {float(m.residual):.1e}"
                + (f", λ_max {float(m.lyapunov):.4f} ± {float(m.lyapunov_error):.4f}"
                   if np.isfinite(float(m.lyapunov)) else ""))
        return "\n".join(lines)

    def counts(self) -> dict:
        """How many initial conditions got each label."""
        labels, n = np.unique(np.atleast_1d(self.label), return_counts=True)
        return {str(k): int(v) for k, v in zip(labels, n)}

    def save(self, path) -> Path:
        """Write to ``path`` (.npz); read back with `Motion.load`."""
        path = Path(path)
        arrays: dict[str, Any] = {f: np.asarray(getattr(self, f)) for f in self._PER_ITEM}
        arrays["label"] = np.asarray(self.label, dtype=str)
        arrays["settled_by"] = np.asarray(self.settled_by, dtype=str)
        meta = {"r": self.r, "tol": self.tol, "cluster_tol": self.cluster_tol,
                "n_transient": self.n_transient, "first": self.first}
        np.savez_compressed(path, _meta=np.asarray(json.dumps(meta)), **arrays)
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    @classmethod
    def load(cls, path) -> "Motion":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["_meta"]))
            fields = {f: z[f] for f in cls._PER_ITEM}
        for f in ("label", "settled_by"):
            fields[f] = fields[f].astype(object) if fields[f].ndim else str(fields[f])
        return cls(**fields, **meta)


def _candidates(r: int, W: int, max_period: int | None) -> list[int]:
    n_max = W // (2 * r)
    if max_period is not None:
        n_max = min(n_max, int(max_period))
    return [n * r for n in range(1, n_max + 1)]


def clusters(pts, thr):
    """Single-linkage clusters at distance ``thr`` (G,) of point sets (G, p, 2), by Prim's
    minimum spanning tree (vectorised over G). Returns cluster ids (G, p), cluster counts
    (G,), sizes (G, p) in descending order (zero-padded) and the largest cluster diameter (G,).
    Large sets (p > 256) go one by one through `_clusters_kd` (the same clusters, numbered
    alike, in O(p log p) instead of O(p²) memory and time)."""
    G, p, _ = pts.shape
    if p > 256:
        out = [_clusters_kd(pts[k], float(thr[k])) for k in range(G)]
        return (np.stack([o[0] for o in out]), np.array([o[1] for o in out]),
                np.stack([o[2] for o in out]), np.array([o[3] for o in out]))
    d = np.sqrt(((pts[:, :, None, :] - pts[:, None, :, :]) ** 2).sum(-1))
    g = np.arange(G)
    ids = np.zeros((G, p), int)
    in_tree = np.zeros((G, p), bool)
    in_tree[:, 0] = True
    best = d[:, 0, :].copy()
    parent = np.zeros((G, p), int)
    count = np.ones(G, int)
    for _ in range(p - 1):
        cand = np.where(in_tree, np.inf, best)
        v = np.argmin(cand, axis=1)
        w = cand[g, v]
        new = w > thr
        ids[g, v] = np.where(new, count, ids[g, parent[g, v]])
        count = count + new
        in_tree[g, v] = True
        dv = d[g, v, :]
        upd = dv < best
        best = np.where(upd, dv, best)
        parent = np.where(upd, v[:, None], parent)
    sizes = -np.sort(-(ids[:, :, None] == np.arange(p)).sum(1), axis=1)
    same = ids[:, :, None] == ids[:, None, :]
    diameter = np.max(np.where(same, d, 0.0), axis=(1, 2))
    return ids, count, sizes, diameter


def _clusters_kd(x, thr):
    """`clusters` of one point set (p, d): the connected components of the graph joining
    points at most ``thr`` apart (single linkage at ``thr``), numbered as Prim's tree from
    point 0 meets them — it finishes a component before it crosses an edge longer than
    ``thr``, and enters next the component nearest to those it has."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    from scipy.spatial.distance import pdist

    p = len(x)
    tree = cKDTree(x)
    pairs = tree.query_pairs(thr, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(p, p))
    n, comp = connected_components(graph, directed=False)
    ids = np.full(p, -1)
    order = np.empty(n, int)
    dist = np.full(p, np.inf)  # each point's distance to the components entered so far
    nxt = comp[0]
    for k in range(n):
        order[k] = nxt
        members = np.flatnonzero(comp == nxt)
        ids[members] = k
        if k == n - 1:
            break
        dist = np.minimum(dist, cKDTree(x[members]).query(x)[0])
        dist[ids >= 0] = np.inf
        nxt = comp[int(np.argmin(dist))]
    counts = np.bincount(ids, minlength=p)
    sizes = -np.sort(-counts)
    diameter = 0.0
    for k in range(n):
        m = x[ids == k]
        if len(m) > 1:
            diameter = max(diameter, float(pdist(m).max()))
    return ids, n, sizes, diameter


def analyse_points(points, r: int, *, tol: float = 1e-6, cluster_tol: float = 0.1,
                   max_period: int | None = None):
    """The period and cluster analysis of `classify` on given micro-section points.

    ``points``: (n_keep, 2) or (B, n_keep, 2) consecutive micro-section states, NaN for
    failed trajectories. Returns a dict of arrays over the batch: micro_period, residual,
    scale, n_clusters, cluster_sizes, cluster_spread, cluster_id. See `classify`.
    """
    pts = np.asarray(points, dtype=float)
    single = pts.ndim == 2
    if single:
        pts = pts[None]
    if pts.ndim != 3:
        raise ValueError("points must have shape (n_keep, d) or (B, n_keep, d); got "
                         f"{np.shape(points)}")
    B, W, _ = pts.shape
    cands = _candidates(r, W, max_period)
    finite = np.all(np.isfinite(pts), axis=(1, 2))
    safe = np.where(finite[:, None, None], pts, 0.0)
    extent = np.max(np.ptp(safe, axis=1), axis=-1)
    scale = np.maximum(extent, 1.0)
    period = np.zeros(B, int)
    residual = np.full(B, np.inf)
    best = np.full(B, np.inf)
    for p in cands:
        res = np.max(np.abs(safe[:, p:] - safe[:, :-p]), axis=(1, 2)) / scale
        hit = (period == 0) & (res <= tol) & finite
        period = np.where(hit, p, period)
        residual = np.where(hit, res, residual)
        best = np.minimum(best, res)
    residual = np.where(period == 0, best, residual)

    n_clusters = np.zeros(B, int)
    spread = np.full(B, np.nan)
    ids_all = np.full((B, W), -1, int)
    width = 1
    found = np.unique(period[period > 0])
    if len(found):
        width = int(found.max())
    sizes = np.zeros((B, width), int)
    for p in found:
        sel = np.nonzero(period == p)[0]
        chunk = max(1, int(2.5e6 // (p * p)))  # (chunk, p, p) distances: kept in cache
        for a in range(0, len(sel), chunk):
            idx = sel[a:a + chunk]
            ids, count, sz, diam = clusters(safe[idx, :p], cluster_tol * scale[idx])
            n_clusters[idx] = count
            ids_all[idx] = np.tile(ids, (1, W // p + 1))[:, :W]
            sizes[idx, :p] = sz
            spread[idx] = diam
    width = max(1, int(n_clusters.max()))
    sizes = sizes[:, :width]
    out = dict(micro_period=period, residual=residual, scale=scale, n_clusters=n_clusters,
               cluster_sizes=sizes, cluster_spread=spread, cluster_id=ids_all, finite=finite)
    if single:
        out = {k: v[0] for k, v in out.items()}
    return out


def classify(model: Model, y0, n_transient: int = 300, n_keep: int | None = None, *,
             start: int = 0, tol: float = 1e-6, cluster_tol: float = 0.1,
             max_period: int | None = None, lyapunov: bool | str = "aperiodic",
             lyapunov_meshes: int = 512, qp_tol: float = 5e-3, shoot: int = 2,
             solver: Solver | None = None) -> Motion:
    """Identify the steady motion from one state (2,) or a batch of states (B, 2).

    Runs ``n_transient`` meshes, keeps ``n_keep`` micro-section points (default
    max(64, 4 r)), and names the motion (MODEL.md §4):

    - micro period p: the smallest p = n r (n = 1, 2, …, up to ``max_period`` and up to
      n_keep / (2 r), so at least one whole period is compared) with
      max_k |y_{k+p} − y_k| ≤ ``tol`` · scale over the kept points, where scale =
      max(extent of the kept points, 1) in units of b (and b·ω_n);
    - label ``P-n`` (r = 1) or ``N-n`` (r > 1) with n = p / r; ``aperiodic`` if no p
      passes; ``diverged`` if the engine flagged the trajectory;
    - no period: the largest Lyapunov exponent λ (per unit τ, the first exponent of
      `gj.lyapunov_spectrum` over ``lyapunov_meshes`` meshes after the kept ones, error e from
      its segments) names it:
      ``chaos`` if λ > max(5e, ``qp_tol``), ``QP`` if |λ| ≤ max(5e, ``qp_tol``), else it
      stays ``aperiodic`` (λ clearly negative: a period beyond the window or a slow
      transient). ``lyapunov=True`` computes λ for every state, ``False`` for none
      (labels then stay ``aperiodic``), ``"aperiodic"`` (default) only where needed;
    - a ``QP`` verdict is checked by shooting (``shoot`` = the largest macro period tried,
      0 to skip): a slowly converging transient toward a stable periodic orbit also has
      λ_max ≈ 0 (a multiplier near 1). If `gj.find_periodic_orbit` from the last kept point
      converges to a stable orbit of macro period n ≤ ``shoot`` that the trajectory is
      within 0.1·scale of, or approaching (the distance falls over the window and λ_max
      equals the orbit's slowest Floquet exponent within 5 errors), and the orbit's own
      points pass the period test, the state is labelled periodic with
      ``settled_by = "shooting"`` (clusters from the orbit's points; ``cluster_id`` −1);
    - clusters: single-linkage clusters of the p points of one period on Σ_μ at distance
      ``cluster_tol`` · scale (a point joins a cluster when it lies within that distance
      of one of its points). Reported as ``n_clusters``, ``cluster_sizes``,
      ``cluster_spread``.

    Batch results equal one-at-a-time results. For a sweep over parameters call it per
    model (or see the bifurcation tools).
    """
    for name, val in (("tol", tol), ("cluster_tol", cluster_tol)):
        if not (isinstance(val, (int, float)) and np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number, got {val!r}")
    if max_period is not None:
        max_period = _check_count("max_period", max_period, 1)
    sys = as_system(model, solver)
    r = sys.r
    if n_keep is None:
        n_keep = max(64, 4 * r)
    n_keep = _check_count("n_keep", n_keep, 2 * r)
    sec = poincare(sys, y0, n_transient, n_keep, "micro", start=start)
    return classify_section(sys, sec, n_transient=n_transient, tol=tol, cluster_tol=cluster_tol,
                            max_period=max_period, lyapunov=lyapunov,
                            lyapunov_meshes=lyapunov_meshes, qp_tol=qp_tol, shoot=shoot)


def classify_section(sys, sec: Section, *, n_transient: int, tol: float = 1e-6,
                     cluster_tol: float = 0.1, max_period: int | None = None,
                     lyapunov: bool | str = "aperiodic", lyapunov_meshes: int = 512,
                     qp_tol: float = 5e-3, shoot: int = 2) -> Motion:
    """`classify` from micro-section points already computed (a `Section` of consecutive
    micro points, e.g. collected by the basin tools): the same period test, clusters,
    Lyapunov verdict and shooting check. ``sys`` is the system the points came from."""
    sys = as_system(sys)
    r = sys.r
    n_keep = int(np.shape(sec.points)[-2])
    solver = None
    a = analyse_points(sec.points, r, tol=tol, cluster_tol=cluster_tol, max_period=max_period)
    p = np.asarray(a["micro_period"])
    status = np.asarray(sec.status)
    failed = (status != OK) | ~np.asarray(a["finite"])
    n = p // r
    prefix = "P" if r == 1 else "N"
    label: np.ndarray | str = np.where(failed, "diverged",
                                       np.where(p > 0, np.char.add(f"{prefix}-", n.astype(str)),
                                                "aperiodic")).astype(object)
    lyap = np.full(np.shape(p), np.nan)
    lyap_err = np.full(np.shape(p), np.nan)
    if lyapunov not in (True, False, "aperiodic"):
        raise ValueError(f"lyapunov must be True, False or 'aperiodic', got {lyapunov!r}")
    want = ~failed & ((p == 0) if lyapunov == "aperiodic" else np.full(np.shape(p), bool(lyapunov)))
    if np.any(want):
        from .stability import lyapunov_spectrum

        lyap_meshes = _check_count("lyapunov_meshes", lyapunov_meshes, 20)
        pts = np.asarray(sec.points).reshape(-1, n_keep, np.shape(sec.points)[-1])
        idx = np.nonzero(np.atleast_1d(want))[0]
        # in batches of a power of 8: few distinct compiled sizes. The whole spectrum (its
        # first exponent is the one of largest_lyapunov) runs in the tangent program that
        # the shooting checks use too, so a diagram compiles one program for both.
        out = _in_batches(lambda sub: lyapunov_spectrum(
            sys, jnp.asarray(pts[sub, -1]), lyap_meshes, transient=0,
            start=sec.first + n_keep - 1), idx, lambda L: (L.exponents[:, 0], L.error[:, 0]))
        lam = np.atleast_1d(lyap).copy()
        lam_e = np.atleast_1d(lyap_err).copy()
        lam[idx], lam_e[idx] = out
        lyap, lyap_err = lam.reshape(np.shape(p)), lam_e.reshape(np.shape(p))
        thr = np.maximum(5 * lyap_err, qp_tol)
        lab = np.atleast_1d(label).astype(object)
        ap = np.atleast_1d((p == 0) & ~failed)
        lab[ap & (np.atleast_1d(lyap) > np.atleast_1d(thr))] = "chaos"
        lab[ap & (np.abs(np.atleast_1d(lyap)) <= np.atleast_1d(thr))] = "QP"
        label = lab.reshape(np.shape(p)) if np.ndim(p) else lab[0]
    settled = np.where(np.atleast_1d(p) > 0, "window", "").astype(object)
    extra = {}
    if shoot and np.any(np.atleast_1d(label) == "QP"):
        label, settled, extra = _settle_by_shooting(
            sys, sec, a, label, settled, r, n_keep, int(shoot), tol, cluster_tol, solver,
            np.atleast_1d(lyap), np.atleast_1d(lyap_err))
    p = extra.get("micro_period", p)
    n = p // r
    if np.ndim(label) == 0:
        label = str(label)
    for key in ("n_clusters", "cluster_sizes", "cluster_spread", "cluster_id"):
        if key in extra:
            a[key] = extra[key]
    settled_by = settled.reshape(np.shape(p)) if np.ndim(p) else str(settled[0])
    return Motion(label=label, micro_period=p, macro_period=n, r=r,
                  n_clusters=a["n_clusters"], cluster_sizes=a["cluster_sizes"],
                  cluster_spread=a["cluster_spread"], contact=sec.contact, impacts=sec.impacts,
                  residual=a["residual"], scale=a["scale"],
                  lyapunov=lyap, lyapunov_error=lyap_err, status=status, points=sec.points,
                  cluster_id=a["cluster_id"], settled_by=settled_by, tol=float(tol),
                  cluster_tol=float(cluster_tol),
                  n_transient=int(n_transient), first=sec.first,
                  orbit_points=extra.get("orbit_points") or None)


def _in_batches(fn, idx, unpack):
    """``unpack(fn(sub))`` over the indices ``idx`` in batches of `_batch_size` (the last one
    padded by repeating its first index), results concatenated and cut to len(idx)."""
    size = _batch_size(len(idx))
    parts = []
    for a in range(0, len(idx), size):
        sub = idx[a:a + size]
        sub = np.concatenate([sub, np.full(size - len(sub), sub[0])])
        parts.append(tuple(np.asarray(o) for o in unpack(fn(sub))))
    return tuple(np.concatenate(col)[: len(idx)] for col in zip(*parts))


def _batch_size(n):
    """Batch size for n states: a power of 8 (8, 64, 512, …) at most 8 batches: few
    compiled shapes (8 serves everything up to 64 states), little padding."""
    return max(8, _padded_size(n) // 8)


def _padded_size(n):
    """Batch size for n states: a power of 8 (8, 64, 512, …): few compiled shapes, at most
    8 times the work."""
    return 8 ** max(1, int(np.ceil(np.log(max(n, 1)) / np.log(8) - 1e-12)))


class _Cat(dict):
    """Attribute access to concatenated batch results."""

    def __getattr__(self, name: str) -> Any:
        return self[name]


def _merged_sizes(sizes, new_sizes):
    """The cluster sizes (B, width) with the rows of ``new_sizes`` {i: sizes} replaced,
    zero-padded to a common width; (sizes, width)."""
    width = max([sizes.shape[1]] + [len(v) for v in new_sizes.values()])
    sz = np.zeros((len(sizes), width), int)
    sz[:, : sizes.shape[1]] = sizes
    for i, v in new_sizes.items():
        sz[i] = 0
        sz[i, : len(v)] = v
    return sz, width


def _settle_by_shooting(model, sec, a, label, settled, r, n_keep, n_max, tol, cluster_tol, solver,
                        lam, lam_err):
    """Relabel ``QP`` states that are slow transients toward a stable periodic orbit.
    ``model`` is an `AbstractSystem`."""
    from .stability import find_periodic_orbit, floquet, orbit_points

    lab = np.atleast_1d(label).astype(object).copy()
    settled = settled.copy()
    shape = np.shape(a["micro_period"])
    p = np.atleast_1d(a["micro_period"]).copy()
    pts = np.asarray(sec.points)
    d = pts.shape[-1]
    pts = pts.reshape(-1, n_keep, d)
    n_all = len(pts)
    scale = np.atleast_1d(a["scale"])
    k_last = sec.first + n_keep - 1
    n_cl = np.atleast_1d(a["n_clusters"]).copy()
    spread = np.atleast_1d(a["cluster_spread"]).astype(float).copy()
    ids = np.asarray(a["cluster_id"]).reshape(n_all, -1).copy()
    sizes = np.asarray(a["cluster_sizes"]).reshape(n_all, -1)
    new_sizes = {}
    orbits = {}
    todo = np.nonzero(lab == "QP")[0]
    for nn in range(1, n_max + 1):
        if not len(todo):
            break
        size = _batch_size(len(todo))
        pick = np.concatenate([todo, np.full(-len(todo) % size, todo[0])])
        y_last = pts[pick, -1]
        orbs = [find_periodic_orbit(model, y_last[a:a + size], nn, start=k_last, max_iter=20,
                                    solver=solver) for a in range(0, len(pick), size)]
        fls = [floquet(model, o, solver=solver) for o in orbs]
        orb = _Cat(y=np.concatenate([np.asarray(o.y) for o in orbs]),
                   converged=np.concatenate([np.asarray(o.converged) for o in orbs]))
        fl = _Cat(multipliers=np.concatenate([np.asarray(f.multipliers) for f in fls]),
                  stable=np.concatenate([np.asarray(f.stable) for f in fls]))
        # the trajectory is near the orbit, or measurably approaching it over the window
        steps_n = nn * r
        j0 = (n_keep - 1) % steps_n  # the earliest kept point in phase with the last one
        d_last = np.max(np.abs(orb.y - y_last), axis=1)
        d_first = np.max(np.abs(orb.y - pts[pick, j0]), axis=1)
        # approaching it: the distance falls and the trajectory's λ_max is the orbit's own
        # slowest Floquet exponent (a linear approach), within 5 errors
        T = float(model.step_time)
        lam_orbit = np.log(np.max(np.abs(fl.multipliers), axis=1)) / (steps_n * T)
        lam_match = np.abs(lam[pick] - lam_orbit) <= 5 * lam_err[pick] + 1e-6
        near = (d_last < 0.1 * scale[pick]) | ((j0 < n_keep - 1) & (d_last < d_first) & lam_match)
        ok = (np.asarray(orb.converged) & np.asarray(fl.stable) & near)[: len(todo)]
        if not np.any(ok):
            continue
        idx = todo[ok]
        steps = nn * r
        # the orbit's own points: 2 periods from the orbit, through the period test
        y_ok = np.asarray(orb.y)[: len(todo)][ok]
        (orbit_pts,) = _in_batches(lambda sub: (orbit_points(model, y_ok[sub], k_last, 2 * steps),),
                                   np.arange(len(y_ok)), lambda o: o)
        chk = analyse_points(orbit_pts, r, tol=tol, cluster_tol=cluster_tol, max_period=nn)
        good = np.asarray(chk["micro_period"]) == steps
        for j, i in enumerate(idx):
            if not good[j]:
                continue
            prefix = "P" if r == 1 else "N"
            lab[i] = f"{prefix}-{nn}"
            settled[i] = "shooting"
            p[i] = steps
            n_cl[i] = chk["n_clusters"][j]
            spread[i] = chk["cluster_spread"][j]
            ids[i] = -1
            new_sizes[i] = np.asarray(chk["cluster_sizes"][j])
            orbits[int(i)] = np.asarray(orbit_pts[j])
        todo = np.array([i for i in todo if lab[i] == "QP"], dtype=int)
    sz, width = _merged_sizes(sizes, new_sizes)
    extra = {"orbit_points": orbits, "micro_period": p.reshape(shape),
             "n_clusters": n_cl.reshape(shape),
             "cluster_spread": spread.reshape(shape),
             "cluster_id": ids.reshape(np.shape(a["cluster_id"])),
             "cluster_sizes": sz.reshape(shape + (width,)) if shape else sz[0]}
    return (lab.reshape(shape) if shape else lab[0]), settled, extra
