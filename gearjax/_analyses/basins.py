"""Basins of attraction: batched brute force with early stopping, cell mapping, an attractor
catalogue and basin metrics (MODEL.md §6).

Everything reaches the system through `gearjax._systems.base.System`: *n steps of the map from
step k for a batch of states, with status*. One compiled shape serves a whole run: a
working set of ``batch`` trajectories advances one section step per call, and finished
trajectories are replaced from the queue of grid points (a stream, not a shrinking batch,
so nothing recompiles).

**Brute force.** After every section step each unfinished trajectory's state is looked up
in a grid of cells on the section ("fate grid"): cells holding a point of a confirmed
attractor (for periodic attractors a finer grid of ``attractor_cell``), and cells of grid
points whose fate is already known and shared by all their grid neighbours. A trajectory stops when
``stop_after[0]`` consecutive states fall in cells of one attractor, or ``stop_after[1]``
in basin cells of one fate. Trajectories that have not stopped after ``discover_meshes``
meshes are candidates for new attractors: `classify_section` (the analysis of
`gj.classify`) runs on their own micro-section points, and a periodic, QP or chaotic verdict
is matched against the catalogue (section point sets within ``match_tol``) or enters it;
its cells are then marked. A cell claimed by two fates (two attractors, or an attractor
and another attractor's basin point) is marked *shared* and never stops a trajectory:
this is how the run detects the case where early stopping could mislabel, and the count
is reported (``attrs["shared_cells"]``).

**Cell mapping.** The grid's cells (centred on the grid points) are mapped one section
step from their centres; the cell-to-cell map's periodic groups are found by pointer
doubling; each group's representative is classified through the brute-force path (so
every attractor is confirmed and matched to the same catalogue); transient cells take the
fate of the group they lead to. Cells next to a change of fate are also sampled at their four
corners (shared with the neighbours): a cell whose corner images lead to another fate, or that leads off the
grid (the sink), is a boundary cell and is redone by brute force.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import itertools
import math
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core import validate as _validate
from .._core.engine import OK, Solver
from .sections import Section, classify_section
from .._systems.base import System, as_system

__all__ = ["basins", "basin_fractions", "basin_entropy", "uncertainty_exponent"]

DIVERGED_FATE, UNRESOLVED_FATE = -1, -2
_UNKNOWN, _SHARED = 0, -1


# ---------------------------------------------------------------------------------------
# Input checks
# ---------------------------------------------------------------------------------------
def _axis(name, spec):
    try:
        lo, hi, n = spec
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (lo, hi, n), got {spec!r}") from None
    for what, val in (("lo", lo), ("hi", hi)):
        if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(val)):
            raise ValueError(f"{name}: {what} must be a finite number, got {val!r}")
    if not float(lo) < float(hi):
        raise ValueError(f"{name}: lo must be < hi, got lo = {lo!r}, hi = {hi!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"{name}: n must be an integer >= 2 grid points, got {n!r}")
    return float(lo), float(hi), int(n)


def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------
# The fate grid: codes per (phase, cell)
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Grid:
    """Cells of sizes ``h`` (one per state coordinate), cell (i_0, …, i_{d−1}) centred at
    lo + i·h; the flat index is mixed-radix (the first coordinate fastest), so a 2-d grid's
    cell (i, j) is j·nx + i. ``phases`` copies (one per mesh phase of the section)."""

    lo: tuple
    h: tuple
    n: tuple
    phases: int

    @classmethod
    def plane(cls, x0, v0, dx, dv, nx, nv, phases):
        return cls((float(x0), float(v0)), (float(dx), float(dv)), (int(nx), int(nv)), int(phases))

    x0 = property(lambda self: self.lo[0])
    v0 = property(lambda self: self.lo[1])
    dx = property(lambda self: self.h[0])
    dv = property(lambda self: self.h[1])
    nx = property(lambda self: self.n[0])
    nv = property(lambda self: self.n[1])

    def index(self, y):
        """Flat cell index of states (…, d); −1 outside the grid or non-finite."""
        y = np.asarray(y)
        flat = np.zeros(y.shape[:-1], np.int64)
        ok = np.ones(y.shape[:-1], bool)
        stride = 1
        for k, (lo, h, n) in enumerate(zip(self.lo, self.h, self.n)):
            f = np.floor((y[..., k] - lo) / h + 0.5)
            ok &= np.isfinite(f) & (f >= 0) & (f < n)
            flat += np.where(ok, f, 0).astype(np.int64) * stride
            stride *= n
        return np.where(ok, flat, -1)

    @property
    def size(self):
        return math.prod(self.n)

    def codes(self):
        """A code store for every (phase, cell): a dense array, or for a grid too large to
        hold densely (a state of more than 2 dimensions) a sparse one."""
        total = self.phases * self.size
        if len(self.n) <= 2 or total <= _DENSE_CODES:
            return np.zeros(total, np.int32)
        return _SparseCodes()


#: the most (phase, cell) codes of a grid of more than 2 dimensions held densely
_DENSE_CODES = 1 << 24


class _SparseCodes:
    """The codes of the cells claimed so far (sorted keys and their codes), read and written
    with index arrays like the dense store; unclaimed cells read 0."""

    dtype = np.dtype(np.int32)

    def __init__(self):
        self.keys = np.zeros(0, np.int64)
        self.vals = np.zeros(0, np.int32)

    def __getitem__(self, idx):
        idx = np.asarray(idx, np.int64)
        pos = np.searchsorted(self.keys, idx)
        posc = np.minimum(pos, max(len(self.keys) - 1, 0))
        hit = (pos < len(self.keys)) & (self.keys[posc] == idx) if len(self.keys) else \
            np.zeros(idx.shape, bool)
        return np.where(hit, self.vals[posc] if len(self.vals) else 0, 0).astype(np.int32)

    def __setitem__(self, idx, vals):
        idx = np.asarray(idx, np.int64).reshape(-1)
        vals = np.broadcast_to(np.asarray(vals, np.int32), idx.shape)
        keys = np.concatenate([self.keys, idx])
        allv = np.concatenate([self.vals, vals])
        # the last write of a key wins
        order = np.lexsort((np.arange(len(keys)), keys))
        keys, allv = keys[order], allv[order]
        last = np.ones(len(keys), bool)
        last[:-1] = keys[1:] != keys[:-1]
        self.keys, self.vals = keys[last], allv[last]


def _att_code(a):
    return 1 + 2 * np.asarray(a)


def _bas_code(a):
    return 2 + 2 * np.asarray(a)


def _claim(codes, flat, fate, attractor):
    """Claim cells ``flat`` (indices into the flattened (phase × cell) code array) for
    ``fate`` (array or scalar). Order-independent: a cell claimed by one fate holds it (as
    an attractor cell if any claim was), by two fates it is shared (−1) for good."""
    flat = np.asarray(flat).reshape(-1)
    fate = np.broadcast_to(np.asarray(fate), flat.shape)
    keep = flat >= 0
    flat, fate = flat[keep], fate[keep]
    if not len(flat):
        return 0
    # several claims on one cell within this call
    order = np.argsort(flat, kind="stable")
    flat, fate = flat[order], fate[order]
    uniq, first = np.unique(flat, return_index=True)
    fmin = np.minimum.reduceat(fate, first)
    fmax = np.maximum.reduceat(fate, first)
    cur = codes[uniq]
    cur_fate = np.where(cur > 0, (cur - 1) // 2, -1)
    cur_att = (cur > 0) & (cur % 2 == 1)
    conflict = (fmin != fmax) | (cur == _SHARED) | ((cur > 0) & (cur_fate != fmin))
    new = np.where(attractor | cur_att, _att_code(fmin), _bas_code(fmin))
    new = np.where(conflict, _SHARED, new)
    n_new_shared = int(np.sum(conflict & (cur != _SHARED)))
    codes[uniq] = new.astype(codes.dtype)
    return n_new_shared


# ---------------------------------------------------------------------------------------
# The attractor catalogue
# ---------------------------------------------------------------------------------------
def _hausdorff(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return max(d.min(axis=1).max(), d.min(axis=0).max())


class _Catalogue:
    """Confirmed attractors: label, periods, clusters, λ_max, section points."""

    def __init__(self):
        self.items = []

    def __len__(self):
        return len(self.items)

    def points(self, d=2):
        """The Σ_M points of every entry, NaN-padded: (A, P, d)."""
        n = max([len(e["macro"]) for e in self.items] + [1])
        out = np.full((len(self.items), n, d), np.nan)
        for a, e in enumerate(self.items):
            m = np.asarray(e["macro"]).reshape(-1, d)
            out[a, : len(m)] = m
        return out

    def match(self, item, grid, match_tol):
        """Index of the entry ``item`` coincides with, or −1."""
        for a, e in enumerate(self.items):
            if e["periodic"] != item["periodic"]:
                continue
            if item["periodic"]:
                if len(e["macro"]) == len(item["macro"]) and \
                        _hausdorff(e["macro"], item["macro"]) <= match_tol:
                    return a
            else:
                # non-periodic sets: most points of each in the (dilated) cells of the other
                if _overlap(e["macro"], item["macro"], grid) >= 0.9 and \
                        _overlap(item["macro"], e["macro"], grid) >= 0.9:
                    return a
        return -1

    def to_json(self):
        out = []
        for e in self.items:
            d = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in e.items()}
            out.append(d)
        return json.dumps(out)

    @classmethod
    def from_json(cls, text):
        cat = cls()
        for d in json.loads(text):
            d = dict(d)
            for k in ("macro", "reg_points", "reg_phase", "contact", "cluster_sizes"):
                d[k] = np.asarray(d[k], dtype=int if k in ("reg_phase", "cluster_sizes") else float)
            for k in ("macro", "reg_points"):  # an empty list reads back 1-d
                if d[k].ndim == 1:
                    d[k] = d[k].reshape(-1, 2)
            cat.items.append(d)
        return cat


def _overlap(a, b, grid):
    """Fraction of points of b whose cell or a neighbouring cell holds a point of a."""
    lo, h = np.asarray(grid.lo), np.asarray(grid.h)
    ia = np.floor((a - lo) / h + 0.5).astype(np.int64)
    ib = np.floor((b - lo) / h + 0.5).astype(np.int64)
    cells = set()
    for off in itertools.product((-1, 0, 1), repeat=len(lo)):
        cells.update(map(tuple, ia + np.asarray(off)))
    return float(np.mean([tuple(c) in cells for c in ib])) if len(ib) else 0.0


def _settled(pts, p, r, tol):
    """Whether period p of the window ``pts`` (n_keep, d) is its minimal period beyond
    doubt: no shorter lag q (a multiple of r dividing p) comes within 1000·tol. A slowly
    converging transient (multipliers near the unit circle) can pass the period test at a
    longer lag before it passes at its own period; such a verdict waits for more meshes."""
    scale = max(float(np.max(np.ptp(pts, axis=0))), 1.0)
    for q in range(r, p, r):
        if p % q == 0:
            res = float(np.max(np.abs(pts[q:] - pts[:-q]))) / scale
            if res <= 1e3 * tol:
                return False
    return True


def _merge(mo, mo2, idx):
    """Motion ``mo`` with the entries ``idx`` replaced by those of ``mo2``."""
    out = {}
    for f in ("label", "micro_period", "macro_period", "n_clusters", "lyapunov",
              "lyapunov_error"):
        a = np.array(np.atleast_1d(getattr(mo, f)), dtype=object if f == "label" else None)
        a[idx] = np.atleast_1d(getattr(mo2, f))
        out[f] = a
    cs = np.asarray(mo.cluster_sizes)
    cs2 = np.asarray(mo2.cluster_sizes)
    w = max(cs.shape[-1], cs2.shape[-1])
    c = np.zeros((len(np.atleast_1d(mo.label)), w), int)
    c[:, : cs.shape[-1]] = cs
    c[idx] = 0
    c[idx, : cs2.shape[-1]] = cs2
    out["cluster_sizes"] = c
    orb = dict(mo.orbit_points or {})
    orb.update({int(idx[k]): v for k, v in (mo2.orbit_points or {}).items()})
    out["orbit_points"] = orb or None
    return dataclasses.replace(mo, **out)


# ---------------------------------------------------------------------------------------
# The stepping core
# ---------------------------------------------------------------------------------------
@eqx.filter_jit
def _advance(sys, y, k0, n):
    return sys.block_stats(y, k0, n)


@dataclasses.dataclass
class _Settings:
    section: str
    start: int
    batch: int
    max_steps: int
    discover_steps: int
    stop_after: tuple
    n_keep: int
    match_tol: float
    chaos_steps: int
    lyapunov_meshes: int
    attractor_cell: float


class _Runner:
    """Runs batches of initial conditions through the early-stopping brute force, sharing
    one fate grid and one catalogue."""

    def __init__(self, sys: System, grid: _Grid, cfg: _Settings, catalogue=None, topo=None):
        self.sys, self.grid, self.cfg = sys, grid, cfg
        self.r = sys.r
        self.step = sys.section_step(cfg.section)
        self.P = grid.phases
        self.codes = grid.codes()  # basin cells, non-periodic attractors
        # periodic attractors: a finer grid of cells of attractor_cell (their points are few)
        ha = cfg.attractor_cell
        na = [min(4096, int(math.ceil(n * h / ha))) for n, h in zip(grid.n, grid.h)]
        hs = [n * h / m for n, h, m in zip(grid.n, grid.h, na)]
        self.agrid = _Grid(tuple(lo - h / 2 + hh / 2 for lo, h, hh in zip(grid.lo, grid.h, hs)),
                           tuple(hs), tuple(na), self.P)
        self.acodes = self.agrid.codes()
        # the basin grid: (ny, nx), the fate of every grid point so far, the cell of each
        self.topo = topo
        self.cat = catalogue if catalogue is not None else _Catalogue()
        self.shared = 0
        for a, e in enumerate(self.cat.items):
            self._register(a, e)

    # -- engine calls at the one working shape --------------------------------------------
    def _call(self, y, k0, n):
        W = self.cfg.batch
        B = len(y)
        pad = np.zeros((W, y.shape[1]))
        pad[:B] = y
        y1, st, contact, imp = _advance(self.sys, jnp.asarray(pad), jnp.asarray(k0), jnp.asarray(n))
        return (np.asarray(y1)[:B], np.asarray(st)[:B], np.asarray(contact)[:B],
                np.asarray(imp)[:B])

    def _collect(self, y, k_first, n_points, step):
        """States at the start of n_points steps of ``step`` map steps each, in slices of
        the working shape: (points (C, n_points, d), status, contact mean, impacts per step)."""
        W = self.cfg.batch
        out_p, out_s, out_c, out_i = [], [], [], []
        for a in range(0, len(y), W):
            yy = y[a:a + W]
            pts = np.empty((len(yy), n_points, y.shape[1]))
            st = np.zeros(len(yy), int)
            acc = np.zeros((len(yy), 3))
            imp = np.zeros(len(yy))
            for j in range(n_points):
                pts[:, j] = yy
                safe = np.where(np.isfinite(yy), yy, 0.0)
                yy, s1, c1, i1 = self._call(safe, k_first + j * step, step)
                st = np.where(st == OK, s1, st)
                acc += c1
                imp += i1
            bad = st != OK
            pts[bad] = np.nan
            out_p.append(pts)
            out_s.append(st)
            out_c.append(acc / n_points)
            out_i.append(imp / (n_points * step))
        return (np.concatenate(out_p), np.concatenate(out_s), np.concatenate(out_c),
                np.concatenate(out_i))

    # -- the catalogue ------------------------------------------------------------------
    def _register(self, a, e):
        g, codes = (self.agrid, self.acodes) if e["periodic"] else (self.grid, self.codes)
        cells = g.index(e["reg_points"])
        flat = np.where(cells >= 0, np.asarray(e["reg_phase"]) % self.P * g.size + cells, -1)
        self.shared += _claim(codes, flat, a, True)

    def claim_interior(self, gidx):
        """Mark as basin cells the cells of grid points ``gidx`` (global flat indices) whose
        fate is known and equals that of each of their grid neighbours (left, right, below,
        above). A grid point next to another fate is never used to stop a trajectory: its
        cell may hold the boundary."""
        if self.topo is None or not len(gidx):
            return
        (ny, nx), gfate, cell_of = self.topo
        c = np.unique(np.asarray(gidx))
        f = gfate[c]
        j, i = c // nx, c % nx
        ok = f >= 0
        for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            jj, ii = j + dj, i + di
            inside = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx)
            nb = np.where(inside, jj * nx + ii, 0)
            ok &= ~inside | (gfate[nb] == f)
        if np.any(ok):
            self.shared += _claim(self.codes, cell_of[c[ok]], f[ok], False)

    def finished(self, gidx, f):
        """Record fates of grid points and claim the cells that became interior."""
        if self.topo is None:
            return
        (ny, nx), gfate, _ = self.topo
        gidx = np.asarray(gidx)
        gfate[gidx] = f
        j, i = gidx // nx, gidx % nx
        around = [gidx]
        for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            jj, ii = j + dj, i + di
            inside = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx)
            around.append((jj * nx + ii)[inside])
        self.claim_interior(np.concatenate(around))

    def confirm(self, pts, st, contact, imp, k_first, old, ripe=None):
        """Classify candidates from their own micro-section points ``pts`` (C, n_keep, d)
        (consecutive, the first at mesh ``k_first[i]`` ≡ start + phase mod r), match each
        verdict to the catalogue or add it. Returns the fate of each (attractor index, −1
        diverged, −2 no verdict yet). λ_max (chaos or QP against a slow transient) is
        computed only for the ``old`` ones without a period: the others get another
        chance later. A QP verdict is accepted only for the ``ripe`` ones (half of
        max_meshes run, or out of meshes)."""
        cfg, r = self.cfg, self.r
        fates = np.full(len(pts), UNRESOLVED_FATE)
        # classify_section takes one mesh phase per call: group by phase
        rel = (np.asarray(k_first) - cfg.start) % r
        items = {}
        for ph in np.unique(rel):
            sel = np.nonzero(rel == ph)[0]
            k0 = cfg.start + int(ph)
            sec = Section(points=pts[sel], scale="micro", r=r, first=k0, status=st[sel],
                          contact=contact[sel], impacts=imp[sel])
            mo = classify_section(self.sys, sec, n_transient=0, lyapunov=False)
            labels = np.atleast_1d(mo.label).astype(object)
            want = (labels == "aperiodic") & old[sel]
            if np.any(want):
                sub = dataclasses.replace(sec, points=sec.points[want], status=sec.status[want],
                                          contact=sec.contact[want], impacts=sec.impacts[want])
                mo2 = classify_section(self.sys, sub, n_transient=0, lyapunov="aperiodic",
                                       lyapunov_meshes=cfg.lyapunov_meshes)
                mo = _merge(mo, mo2, np.nonzero(want)[0])
            for j, i in enumerate(sel):
                items[i] = (k0, mo, j)
        # non-periodic verdicts: many more section points, all such candidates at once
        chaos = [i for i, (k0, mo, j) in items.items()
                 if str(np.atleast_1d(mo.label)[j]) in ("chaos", "QP")]
        more = {}
        if chaos:
            ys, ks = [], []
            for i in chaos:
                k0 = items[i][0]
                relj = (k0 - cfg.start + np.arange(cfg.n_keep)) % r
                js = np.nonzero(relj == 0)[0] if self.step > 1 else np.arange(cfg.n_keep)
                jj = int(js[-1]) if len(js) else cfg.n_keep - 1
                ys.append(pts[i, jj])
                ks.append(k0 + jj)
            ks = np.asarray(ks)
            for kk in np.unique((ks - cfg.start) % r):
                sel = [c for c, k in zip(chaos, ks) if (k - cfg.start) % r == kk]
                ysel = np.stack([ys[chaos.index(c)] for c in sel])
                mp, st2, _, _ = self._collect(ysel, cfg.start + int(kk), cfg.chaos_steps, self.step)
                for c, m_, s_ in zip(sel, mp, st2):
                    more[c] = (m_, s_, cfg.start + int(kk))
        for i in sorted(items):
            k0, mo, j = items[i]
            lab = str(np.atleast_1d(mo.label)[j])
            if lab == "diverged":
                fates[i] = DIVERGED_FATE
                continue
            if lab == "aperiodic":
                continue
            if lab == "QP" and ripe is not None and not ripe[i]:
                # λ_max ≈ 0 is also the slow escape from (or approach to) an orbit with a
                # multiplier near the unit circle, as next to a period doubling: a QP
                # verdict waits for half of max_meshes before it enters the catalogue
                continue
            periodic = lab.startswith(("P-", "N-"))
            p = int(np.atleast_1d(mo.micro_period)[j])
            if periodic and not _settled(pts[i], p, r, mo.tol):
                continue  # a slow transient that passes a longer lag first: not yet
            if periodic:
                # one period of micro points, with their phases of the combination cycle;
                # for a slow transient settled by shooting, the orbit's own points (shifted
                # by one period: the same phases as the window's last p points)
                orb = (mo.orbit_points or {}).get(j)
                micro = orb[1:p + 1] if orb is not None else pts[i, -p:]
                ph = (k0 - cfg.start + np.arange(cfg.n_keep - p, cfg.n_keep)) % r
            else:
                micro, st2, km = more[i]
                if st2 != OK:
                    fates[i] = DIVERGED_FATE
                    continue
                ph = (km - cfg.start + np.arange(len(micro)) * self.step) % r
            macro = micro[ph == 0] if np.any(ph == 0) else micro[:1]
            if self.P > 1:  # micro section with r > 1: every phase is looked up
                reg, reg_phase = micro, ph
            else:
                reg, reg_phase = macro, np.zeros(len(macro), int)
            cs = np.asarray(mo.cluster_sizes)
            item = {"label": lab, "periodic": periodic, "micro_period": p,
                    "macro_period": p // r, "n_clusters": int(np.atleast_1d(mo.n_clusters)[j]),
                    "cluster_sizes": np.atleast_1d(cs[j] if cs.ndim > 1 else cs).astype(int),
                    "lyapunov": float(np.atleast_1d(mo.lyapunov)[j]),
                    "lyapunov_error": float(np.atleast_1d(mo.lyapunov_error)[j]),
                    "contact": np.asarray(contact[i], float), "impacts": float(imp[i]),
                    "macro": np.asarray(macro, float), "reg_points": np.asarray(reg, float),
                    "reg_phase": np.asarray(reg_phase, int)}
            a = self.cat.match(item, self.grid, cfg.match_tol)
            if a < 0:
                self.cat.items.append(item)
                a = len(self.cat) - 1
                self._register(a, item)
            fates[i] = a
        return fates

    # -- the stream -----------------------------------------------------------------------
    def run(self, ics, progress=None, gidx=None, quick=None):
        """Fates (N,) and meshes (steps) integrated (N,) of initial states ics (N, d) at
        the start of mesh ``start``. Every call advances the working set by one step (one
        mesh, or one period); section lookups every ``step`` calls, at the phase of the
        combination cycle; new trajectories enter at phase 0 only, so the whole working
        set stays in phase and one call serves it. ``quick`` (N,) marks states expected on
        or near an attractor (seeds from a neighbouring parameter value): they become
        candidates after one window of ``n_keep`` meshes instead of ``discover_meshes``."""
        cfg, g, P, r = self.cfg, self.grid, self.P, self.r
        step = self.step
        n_att, n_bas = cfg.stop_after
        N, d = ics.shape
        W, H = cfg.batch, cfg.n_keep
        fate = np.full(N, UNRESOLVED_FATE)
        used = np.zeros(N, int)
        nxt = 0  # the next initial condition to enter
        slot = np.full(W, -1)
        y = np.zeros((W, d))
        meshes = np.zeros(W, int)
        last_try = np.zeros(W, int)
        first_try = np.zeros(W, int)
        run_f = np.full(W, -9)
        run_n = np.zeros(W, int)
        hist = np.zeros((W, H, d))
        hist_c = np.zeros((W, H, 3))
        hist_i = np.zeros((W, H))
        calls = 0
        max_m = cfg.max_steps * step
        disc = cfg.discover_steps * step

        def finish(sl, f):
            idx = slot[sl]
            fate[idx] = f
            used[idx] = meshes[sl] // step
            if gidx is not None:
                self.finished(gidx[idx], f)
            slot[sl] = -1
            if progress is not None:
                progress.step(len(idx))

        while True:
            cyc = calls % r  # mesh phase of the working set
            if cyc == 0 and nxt < N:
                free = np.nonzero(slot < 0)[0]
                take = min(len(free), N - nxt)
                if take:
                    fs = free[:take]
                    slot[fs] = np.arange(nxt, nxt + take)
                    y[fs] = ics[nxt:nxt + take]
                    nxt += take
                    meshes[fs] = 0
                    last_try[fs] = 0
                    run_f[fs] = -9
                    run_n[fs] = 0
                    first_try[fs] = max(H, disc) if quick is None else np.where(
                        quick[slot[fs]], H, max(H, disc))
            act = slot >= 0
            if not np.any(act):
                break
            hpos = calls % H
            hist[:, hpos] = y
            y1, st, c1, i1 = self._call(np.where(act[:, None], y, 0.0), cfg.start + cyc, 1)
            hist_c[:, hpos] = c1
            hist_i[:, hpos] = i1
            calls += 1
            y = np.where(act[:, None], y1, 0.0)
            meshes = meshes + act
            failed = act & (st != OK)
            if np.any(failed):
                finish(np.nonzero(failed)[0], np.full(int(failed.sum()), DIVERGED_FATE))
                act = slot >= 0
            cyc = calls % r
            if cyc % step:  # not on the section
                continue
            ph = (cyc // step) % P
            cells = g.index(y)
            inside = act & (cells >= 0)
            code = np.where(inside, self.codes[np.where(inside, ph * g.size + cells, 0)], 0)
            acell = self.agrid.index(y)
            ain = act & (acell >= 0)
            acode = np.where(ain, self.acodes[np.where(ain, ph * self.agrid.size + acell, 0)], 0)
            code = np.where(acode != 0, acode, code)
            known = code > 0
            f_now = np.where(known, (code - 1) // 2, -9)
            is_att = known & (code % 2 == 1)
            same = known & (f_now == run_f)
            run_n = np.where(same, run_n + 1, np.where(known, 1, 0))
            run_f = np.where(known, f_now, -9)
            need = np.where(is_att, n_att, n_bas)
            done = act & known & (run_n >= need)
            if np.any(done):
                sl = np.nonzero(done)[0]
                finish(sl, f_now[sl])
                act = slot >= 0
            # candidates: a whole window of history, unstopped for discover_meshes since the
            # last try (a quarter of that once no new states are left), or out of meshes
            wait = disc if nxt < N else max(H, disc // 4)
            over = act & (meshes >= max_m)
            cand = (act & (meshes >= first_try) & ((last_try == 0) | (meshes - last_try >= wait))) \
                | over
            if not np.any(cand):
                continue
            sl = np.nonzero(cand)[0]
            key = np.where(cells[sl] >= 0, cells[sl], -2 - np.arange(len(sl)))
            _, first = np.unique(key, return_index=True)
            pick = np.union1d(sl[np.sort(first)][:256], np.nonzero(over)[0])
            last_try[pick] = meshes[pick]
            # the window: the states at meshes calls − H + 1 … calls (the last is y), and
            # the contact over the last H meshes
            pos = np.arange(calls - H + 1, calls) % H
            pts = np.concatenate([hist[pick][:, pos], y[pick][:, None]], axis=1)
            cs = hist_c[pick].mean(axis=1)
            im = hist_i[pick].mean(axis=1)
            stp = np.zeros(len(pick), int)
            k_first = np.full(len(pick), cfg.start + (calls - H + 1) % r)
            old = (meshes[pick] >= 3 * disc) | over[pick]
            ripe = (meshes[pick] >= max_m // 2) | over[pick]
            f = self.confirm(pts, stp, cs, im, k_first, old, ripe)
            ok = f != UNRESOLVED_FATE
            # an old candidate without a verdict had λ_max computed over lyapunov_meshes:
            # its next try waits that long (retrying every `wait` meshes only repeats it)
            again = pick[old & ~ok]
            last_try[again] += max(0, cfg.lyapunov_meshes - wait)
            lost = over[pick] & ~ok
            if np.any(ok):
                finish(pick[ok], f[ok])
            if np.any(lost):
                finish(pick[lost], np.full(int(lost.sum()), UNRESOLVED_FATE))
        return fate, used


# ---------------------------------------------------------------------------------------
# Cell mapping
# ---------------------------------------------------------------------------------------
def _groups(f):
    """For a map f on {0 … n−1} (the last index the sink, f(sink) = sink): the periodic
    group each cell ends in (the smallest cell of that cycle), by pointer doubling."""
    n = len(f)
    K = max(1, int(math.ceil(math.log2(n))) + 1)
    g = f.copy()
    m = np.arange(n)
    for _ in range(K):  # after k steps: g = f^(2^k), m = min over the first 2^k iterates
        m = np.minimum(m, m[g])
        g = g[g]
    # g(c) is on c's cycle; m over 2^K ≥ n iterates of a cycle cell covers the cycle
    return m[g]


def _cell_map(runner: _Runner, xs, vs, cell_steps):
    cfg = runner.cfg
    nx, nv = len(xs), len(vs)
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    nc = nx * nv
    P = runner.P
    X, V = np.meshgrid(xs, vs)
    centres = np.stack([X.ravel(), V.ravel()], 1)  # flat index j * nx + i
    cx = np.concatenate([xs - dx / 2, [xs[-1] + dx / 2]])
    cv = np.concatenate([vs - dv / 2, [vs[-1] + dv / 2]])
    CX, CV = np.meshgrid(cx, cv)
    corners = np.stack([CX.ravel(), CV.ravel()], 1)
    cgrid = _Grid.plane(xs[0], vs[0], dx, dv, nx, nv, P)
    step = runner.step * cell_steps
    # images of every (phase, cell) centre, and of the corners at phase 0
    img = np.empty(P * nc + 1, np.int64)
    img[-1] = P * nc  # the sink maps to itself
    for ph in range(P):
        y1, st = _map_states(runner, centres, cfg.start + ph * runner.step, step)
        c = cgrid.index(y1)
        nxt = (ph + cell_steps) % P
        img[ph * nc:(ph + 1) * nc] = np.where((c >= 0) & (st == OK), nxt * nc + c, P * nc)
    grp = _groups(img)
    reps = np.unique(grp[:-1])
    reps = reps[reps != P * nc]
    # each group: its representative cell centre through the brute-force path
    rep_states = centres[reps % nc]
    rep_phase = reps // nc
    rep_fate = np.full(len(reps), UNRESOLVED_FATE)
    for ph in np.unique(rep_phase):
        sel = rep_phase == ph
        rep_fate[sel] = _run_at_phase(runner, rep_states[sel], int(ph))
    lut = np.full(P * nc + 1, UNRESOLVED_FATE)  # the sink (left the grid): no fate
    lut[reps] = rep_fate
    gf = lut[grp]  # fate per (phase, cell) and sink
    F = gf[:nc].reshape(nv, nx)
    # samples at the cell corners (shared with the neighbours): a cell is a boundary cell if
    # a corner's image leads to another fate than its centre's, or if it leads off the grid.
    # Corners are integrated only around cells next to a change of fate (dilated by one
    # cell): inside a region of one fate the corners' images follow the same cell chains.
    edge = np.zeros((nv, nx), bool)
    edge[:, 1:] |= F[:, 1:] != F[:, :-1]
    edge[:, :-1] |= F[:, 1:] != F[:, :-1]
    edge[1:, :] |= F[1:, :] != F[:-1, :]
    edge[:-1, :] |= F[1:, :] != F[:-1, :]
    edge |= F < 0
    near = edge.copy()
    near[1:, :] |= edge[:-1, :]
    near[:-1, :] |= edge[1:, :]
    near[:, 1:] |= near[:, :-1].copy()
    near[:, :-1] |= near[:, 1:].copy()
    need = np.zeros((nv + 1, nx + 1), bool)
    for dj in (0, 1):
        for di in (0, 1):
            need[dj:dj + nv, di:di + nx] |= near
    idx = np.nonzero(need.ravel())[0]
    cfate = np.zeros((nv + 1) * (nx + 1), np.int64)
    if len(idx):
        y1, st = _map_states(runner, corners[idx], cfg.start, step)
        cc = cgrid.index(y1)
        cimg = np.where((cc >= 0) & (st == OK), (cell_steps % P) * nc + cc, P * nc)
        cfate[idx] = gf[cimg]
    cfate = cfate.reshape(nv + 1, nx + 1)
    quad = np.stack([cfate[:-1, :-1], cfate[:-1, 1:], cfate[1:, :-1], cfate[1:, 1:]])
    boundary = near & (np.any(quad != F[None], axis=0) | (F < 0))
    runner.corner_samples = int(len(idx))
    sink = (F == UNRESOLVED_FATE)
    return F, boundary, sink, len(reps)


def _map_states(runner, states, k0, step):
    out_y, out_s = [], []
    W = runner.cfg.batch
    for a in range(0, len(states), W):
        y1, st, _, _ = runner._call(states[a:a + W], k0, step)
        out_y.append(y1)
        out_s.append(st)
    return np.concatenate(out_y), np.concatenate(out_s)


def _run_at_phase(runner, states, ph):
    """Brute-force fates of states whose mesh index is start + ph·step (mod r)."""
    if ph == 0:
        return runner.run(states)[0]
    # bring them to phase 0 first (the remaining steps of the cycle)
    n = (runner.P - ph) * runner.step
    y1, st = _map_states(runner, states, runner.cfg.start + ph * runner.step, n)
    f = np.full(len(states), DIVERGED_FATE)
    ok = st == OK
    if np.any(ok):
        f[ok] = runner.run(y1[ok])[0]
    return f


# ---------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------
def basin_entropy(basin, box: int = 5) -> dict:
    """Basin entropy S_b and boundary basin entropy S_bb (Daza et al., Sci. Rep. 6, 31416,
    2016) of a label image (ny, nx), in boxes of ``box`` × ``box`` grid points: each box's
    Gibbs entropy S_i = −Σ_j p_ij ln p_ij over the outcomes in it (every distinct label,
    −1 diverged included), S_b = mean over all N boxes, S_bb = mean over the N_b boxes with
    more than one outcome. ``fractal``: S_bb > ln 2, the sufficient condition for a
    fractal boundary. Incomplete boxes at the edges are dropped."""
    b = np.asarray(basin)
    box = _validate.count("box", box, 1)
    if b.ndim != 2 or b.shape[0] < box or b.shape[1] < box:
        raise ValueError(f"basin must be a 2-d label image at least box × box = {box} × {box}, "
                         f"got shape {b.shape}")
    ny, nx = (b.shape[0] // box) * box, (b.shape[1] // box) * box
    tiles = b[:ny, :nx].reshape(ny // box, box, nx // box, box).transpose(0, 2, 1, 3)
    tiles = tiles.reshape(-1, box * box)
    S = np.zeros(len(tiles))
    n_out = np.zeros(len(tiles), int)
    for lab in np.unique(tiles):
        p = np.mean(tiles == lab, axis=1)
        nz = p > 0
        S[nz] -= p[nz] * np.log(p[nz])
        n_out += nz
    on_b = n_out > 1
    Sb = float(S.mean())
    Sbb = float(S[on_b].mean()) if np.any(on_b) else 0.0
    return {"S_b": Sb, "S_bb": Sbb, "boundary_boxes": int(on_b.sum()), "boxes": len(tiles),
            "fractal": bool(Sbb > math.log(2)), "box": box}


def uncertainty_exponent(basin, eps=None) -> dict:
    """Uncertainty exponent α from the ε-uncertain fraction f(ε) ∝ ε^α (Grebogi et al.
    1983) on a label image (ny, nx): a grid point (of the same inner points for every ε) is
    ε-uncertain when a point ε = k grid
    spacings away along x or v (either side) has another label; α is the least-squares
    slope of ln f against ln k over ``eps`` (grid spacings, default 1, 2, 4, 8 up to a
    quarter of the grid). α ≈ 1 for a smooth boundary, α < 1 for a fractal one (boundary
    dimension d − α). Returns α, its standard error, and the (k, f) pairs."""
    b = np.asarray(basin)
    if b.ndim != 2 or min(b.shape) < 8:
        raise ValueError(f"basin must be a 2-d label image at least 8 × 8, got shape {b.shape}")
    if eps is None:
        kmax = max(2, min(b.shape) // 4)
        eps = [k for k in (1, 2, 4, 8, 16, 32, 64) if k <= kmax]
    ks = np.asarray(eps, int)
    if np.any(ks < 1) or len(ks) < 2:
        raise ValueError(f"eps must hold at least two grid-spacing counts >= 1, got {eps!r}")
    if 2 * ks.max() >= min(b.shape):
        raise ValueError(f"eps up to {int(ks.max())} grid spacings needs a grid wider than "
                         f"{2 * int(ks.max())}, got shape {b.shape}")
    K = int(ks.max())
    ny, nx = b.shape
    c = b[K:ny - K, K:nx - K]  # the same points for every ε
    f = []
    for k in ks:
        unc = ((b[K + k:ny - K + k, K:nx - K] != c) | (b[K - k:ny - K - k, K:nx - K] != c) |
               (b[K:ny - K, K + k:nx - K + k] != c) | (b[K:ny - K, K - k:nx - K - k] != c))
        f.append(unc.mean())
    f = np.asarray(f)
    ok = f > 0
    if ok.sum() < 2:
        return {"alpha": float("nan"), "alpha_error": float("nan"), "eps": ks.tolist(),
                "f": f.tolist()}
    X, Y = np.log(ks[ok]), np.log(f[ok])
    A = np.stack([X, np.ones_like(X)], 1)
    coef, res, *_ = np.linalg.lstsq(A, Y, rcond=None)
    dof = max(1, ok.sum() - 2)
    s2 = float(np.sum((Y - A @ coef) ** 2)) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    return {"alpha": float(coef[0]), "alpha_error": float(np.sqrt(cov[0, 0])), "eps": ks.tolist(),
            "f": f.tolist()}


# ---------------------------------------------------------------------------------------
# The public entry points
# ---------------------------------------------------------------------------------------
def _settings(sys, section, start, batch, N, max_meshes, discover_meshes, stop_after, n_keep,
              match_tol, chaos_steps, lyapunov_meshes, attractor_cell=0.01):
    step = sys.section_step(section)
    if batch is None:
        batch = 1 << max(8, min(12, int(math.floor(math.log2(max(N // 16, 1))))))
    batch = _validate.count("batch", batch, 1)
    max_meshes = _validate.count("max_meshes", max_meshes, 1)
    discover_meshes = _validate.count("discover_meshes", discover_meshes, 1)
    try:
        sa = tuple(int(s) for s in stop_after)
        assert len(sa) == 2 and min(sa) >= 1
    except (TypeError, ValueError, AssertionError):
        raise ValueError(f"stop_after must be two integers >= 1 (attractor hits, basin hits), "
                         f"got {stop_after!r}") from None
    if n_keep is None:
        n_keep = max(64, 4 * sys.r)
    n_keep = _validate.count("n_keep", n_keep, 2 * sys.r)
    if not (isinstance(match_tol, (int, float)) and math.isfinite(match_tol) and match_tol > 0):
        raise ValueError(f"match_tol must be a positive number (state units), got {match_tol!r}")
    start = _validate.count("start", start, 0)
    if not (isinstance(attractor_cell, (int, float)) and math.isfinite(attractor_cell)
            and attractor_cell > 0):
        raise ValueError(f"attractor_cell must be a positive number (state units), got {attractor_cell!r}")
    return _Settings(attractor_cell=float(attractor_cell), section=section, start=start, batch=batch,
                     max_steps=max(1, -(-max_meshes // step)),
                     discover_steps=max(2, -(-discover_meshes // step)), stop_after=sa,
                     n_keep=n_keep, match_tol=float(match_tol),
                     chaos_steps=_validate.count("chaos_steps", chaos_steps, 16),
                     lyapunov_meshes=_validate.count("lyapunov_meshes", lyapunov_meshes, 20))


def _check_section(sys, section, method):
    _check_choice("section", section, ("macro", "micro"))
    if section == "micro" and sys.r > 1 and method == "cell" and sys.r > 64:
        raise ValueError(f"section='micro' cell mapping holds r = {sys.r} copies of the grid (one "
                         "per mesh phase); allowed: r <= 64, or section='macro'")


def _state_names(sys, plane=(0, 1)):
    """(coordinate names, units) of the basin grid's axes: ``x``, ``v`` (the first and
    second axis), with the long names and units of the state coordinates they span."""
    if sys.dim is None or sys.dim == 2:
        return ("x", "v"), tuple(sys.state_units[:2])
    names, units = sys.state_names, sys.state_units
    return (names[plane[0]], names[plane[1]]), (units[plane[0]], units[plane[1]])


def basins(system, x=(-2.0, 4.0, 100), v=(-2.0, 2.0, 100), *, method: str = "brute",
           section: str = "macro", start: int = 0, solver: Solver | None = None,
           batch: int | None = None, max_meshes: int = 3000, discover_meshes: int = 100,
           stop_after=(2, 4), n_keep: int | None = None, match_tol: float = 0.05,
           margin: float = 0.5, chaos_steps: int = 256, lyapunov_meshes: int = 512,
           entropy_box: int = 5, cell_steps: int | None = None, attractor_cell: float = 0.01,
           directory=None, chunk: int | None = None, progress: bool = False, client=None,
           plane=(0, 1), fixed=None):
    """Basins of attraction on a grid of initial states (x̄, x̄') at the start of mesh ``start``
    — or on a 2-d slice of a d-dimensional state space.

    **Arguments:**
    - ``system``: a `gj.Model`, a `gj.GearPair` (its nondimensional model), a
      `gj.ForcedSystem` or any `gj.AbstractSystem`.
    - ``plane``: the two state coordinates the grid spans (indices, or the system's state
      names; default the first two); ``fixed``: a full state (d,) whose other coordinates
      the slice holds fixed (default 0; for a 2-d state there are none). A d-dimensional
      slice is mapped by brute force (cell mapping needs the whole state space on the
      grid).
    - ``x``, ``v``: (lo, hi, n) of the grid (nondimensional x̄ = x/b and x̄' for a gear
      model; y[0], y[1] for a ForcedSystem). Grid point (i, j) is the state at the start of
      mesh ``start`` (default 0): for r > 1 the basin depends on the phase of the
      combination cycle, which is part of the question (MODEL.md §6).
    - ``method``: ``"brute"`` (every grid point integrated, with early stopping) or
      ``"cell"`` (cell mapping, boundary cells redone by brute force).
    - ``section``: ``"macro"`` (default; the map of r meshes, whose steady motions are
      fixed sets) or ``"micro"`` (one mesh per step; for r > 1 the fate grid holds one copy
      per mesh phase). Both are the same when r = 1.
    - ``batch``: trajectories advanced together (default from the grid size, 256–4096).
    - ``max_meshes``: a trajectory with no verdict after this many meshes is labelled
      unresolved (−2); ``discover_meshes``: meshes after which an unstopped trajectory
      is classified as a candidate attractor (and again every as many meshes).
    - ``stop_after``: (consecutive section steps in cells of one attractor, in basin cells
      of one fate) before a trajectory stops.
    - ``n_keep``: micro points classified per candidate (default max(64, 4 r), as
      `gj.classify`); ``match_tol``: section point sets of periodic attractors closer than
      this (Hausdorff, state units) are the same attractor.
    - ``margin``: the fate grid extends the basin grid by this fraction of its size on
      every side (states outside it are never looked up, only integrated).
    - ``attractor_cell``: the cell size (state units) of the grid that marks the points of
      periodic attractors; a trajectory must come this close to stop on an attractor.
    - ``cell_steps``: section steps per cell-mapping step (default: at least 8 meshes), so
      that the map contracts more than a cell across a step.
    - ``directory``: write each chunk of ``chunk`` grid points there as it finishes and
      resume from it (a directory written with other settings is refused). The first chunk
      runs alone; the others start from its state and are independent of each other.
    - ``client``: a ``dask.distributed.Client`` (brute force only): the chunks after the
      first run on the cluster's workers, with the same results as here (see
      docs/scaling.md).

    **Returns:** an ``xarray.Dataset``: ``basin`` (v, x), the attractor index of each grid
    point (−1 diverged, −2 unresolved); ``steps`` (v, x), section steps integrated; per
    attractor ``label`` (as `gj.classify` names it), ``fraction``, ``fraction_error``
    (binomial standard error over the grid points), ``micro_period``, ``macro_period``,
    ``n_clusters``, ``lyapunov``, ``contact_*``, ``impacts`` and the representative
    section points ``points_x``, ``points_v`` on Σ_M (NaN-padded); attrs with the settings,
    the system, the basin entropy, the uncertainty exponent, the shared cells and, for cell
    mapping, the boundary and sink fractions.
    """
    import xarray as xr

    _check_choice("method", method, ("brute", "cell"))
    x = _axis("x", x)
    v = _axis("v", v)
    sys = as_system(system, solver)
    d = 2 if sys.dim is None else int(sys.dim)
    plane, base = _slice(sys, d, plane, fixed)
    if d > 2 and method == "cell":
        raise ValueError(f"method='cell' maps the whole state space on the grid, which needs a "
                         f"2-d state; the system's state has {d} dimensions (allowed for a "
                         "slice: method='brute')")
    _check_section(sys, section, method)
    if not (isinstance(margin, (int, float)) and 0 <= margin <= 4):
        raise ValueError(f"margin must be a number in [0, 4], got {margin!r}")
    xs = np.linspace(*x)
    vs = np.linspace(*v)
    N = len(xs) * len(vs)
    cfg = _settings(sys, section, start, batch, N, max_meshes, discover_meshes, stop_after, n_keep,
                    match_tol, chaos_steps, lyapunov_meshes, attractor_cell)
    grid = _fate_grid(sys, cfg, xs, vs, margin) if d == 2 else \
        _slice_fate_grid(sys, cfg, xs, vs, margin, plane, base)
    step = sys.section_step(section)
    if cell_steps is None:
        cell_steps = max(1, -(-8 // step))
    cell_steps = _validate.count("cell_steps", cell_steps, 1)
    X, V = np.meshgrid(xs, vs)
    if client is not None:
        if method != "brute":
            raise ValueError(f"client runs the brute force's chunks; got method={method!r} "
                             "(allowed with a client: 'brute')")
        from .._core.distributed import check_client

        check_client(client)
    ics = np.repeat(base[None], X.size, axis=0)
    ics[:, plane[0]], ics[:, plane[1]] = X.ravel(), V.ravel()
    shape = (len(vs), len(xs))
    settings = {"method": method, "section": section, "x": list(x), "v": list(v),
                **({"plane": list(plane), "fixed": base.tolist()} if d > 2 else {}),
                "settings": dataclasses.asdict(cfg), "margin": margin, "cell_steps": cell_steps,
                "system": _describe(system)}
    t0 = time.perf_counter()
    extra = {}
    from .bifurcation import _Progress

    bar = _Progress(N, f"basins ({method})", progress)
    complete = True
    if method == "brute":
        fate, used, cat, shared, complete = _chunked(sys, grid, cfg, ics, directory, chunk, settings,
                                                     bar, shape, client=client)
    else:
        gfate = np.full(N, UNRESOLVED_FATE)
        runner = _Runner(sys, grid, cfg, topo=(shape, gfate, grid.index(ics)))
        cgrid_fate, boundary, sink, n_groups = _cell_map(runner, xs, vs, cell_steps)
        fate = cgrid_fate.ravel().copy()
        used = np.full(N, cell_steps)
        redo = np.nonzero(boundary.ravel())[0]
        keep = np.nonzero(~boundary.ravel() & (fate >= 0))[0]
        # the mapped cells are known basin cells for the brute-force redo
        gfate[keep] = fate[keep]
        runner.claim_interior(keep)
        if len(redo):
            f2, u2 = runner.run(ics[redo], gidx=redo)
            fate[redo] = f2
            used[redo] = u2 + cell_steps
        cat, shared = runner.cat, runner.shared
        bar.step(N)
        extra = {"boundary_fraction": float(boundary.mean()), "sink_fraction": float(sink.mean()),
                 "cell_groups": int(n_groups), "corner_samples": runner.corner_samples}
    wall = time.perf_counter() - t0
    ds = _dataset(xr, sys, xs, vs, fate.reshape(len(vs), len(xs)), used.reshape(len(vs), len(xs)),
                  cat, settings, shared, entropy_box, complete, plane=plane, d=d)
    ds.attrs.update(extra)
    ds.attrs["wall_time_s"] = wall
    return ds


def _phases(sys, section):
    """Copies of the fate grid: one per mesh phase on Σ_μ when r > 1, else one."""
    return sys.r if (section == "micro" and sys.r > 1) else 1


def _fate_grid(sys, cfg, xs, vs, margin):
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    mx = int(round(margin * len(xs)))
    mv = int(round(margin * len(vs)))
    P = _phases(sys, cfg.section)
    g = _Grid.plane(xs[0] - mx * dx, vs[0] - mv * dv, dx, dv, len(xs) + 2 * mx, len(vs) + 2 * mv, P)
    if P * g.size > 60_000_000:
        raise ValueError(f"the fate grid would hold {P} phases × {g.size} cells = {P * g.size:.3g} "
                         "cells (section='micro' keeps one copy per mesh phase of r = "
                         f"{sys.r}); allowed: at most 6e7 — use section='macro', a coarser grid or "
                         "a smaller margin")
    return g


def _slice(sys, d, plane, fixed):
    """The grid's two coordinates (indices) and the state that fixes the others."""
    names = list(sys.state_names) if sys.dim is not None else []
    try:
        idx = [names.index(p) if isinstance(p, str) else int(p) for p in plane]
    except (TypeError, ValueError):
        raise ValueError(f"plane must be two state coordinates (indices < {d} or names in "
                         f"{names}), got {plane!r}") from None
    if len(idx) != 2 or idx[0] == idx[1] or not all(0 <= i < d for i in idx):
        raise ValueError(f"plane must be two different state coordinates (indices < {d} or "
                         f"names in {names}), got {plane!r}")
    if fixed is None:
        base = np.zeros(d)
    else:
        base = np.asarray(sys.check_state(fixed, allow_batch=False), dtype=float).copy()
        if base.shape != (d,):
            raise ValueError(f"fixed must be a state of shape ({d},), got {base.shape}")
    return tuple(idx), base


def _slice_fate_grid(sys, cfg, xs, vs, margin, plane, base):
    """The fate grid of a 2-d slice of a d-dimensional state space: the basin grid's cells
    (with ``margin``) along the two plane coordinates; along each other coordinate cells of
    the smaller grid step, centred on the fixed value, over the plane's larger extent. Its
    codes are held sparsely (only claimed cells)."""
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    mx, mv = int(round(margin * len(xs))), int(round(margin * len(vs)))
    lo, h, n = [0.0] * len(base), [0.0] * len(base), [0] * len(base)
    lo[plane[0]], h[plane[0]], n[plane[0]] = xs[0] - mx * dx, dx, len(xs) + 2 * mx
    lo[plane[1]], h[plane[1]], n[plane[1]] = vs[0] - mv * dv, dv, len(vs) + 2 * mv
    cell = min(dx, dv)
    span = max(n[plane[0]] * dx, n[plane[1]] * dv)
    for k in range(len(base)):
        if k not in plane:
            m = int(math.ceil(span / cell)) | 1  # odd: one cell centred on the fixed value
            lo[k], h[k], n[k] = base[k] - (m // 2) * cell, cell, m
    return _Grid(tuple(float(a) for a in lo), tuple(float(a) for a in h), tuple(n),
                 _phases(sys, cfg.section))


def _describe(system):
    from .bifurcation import _describe as describe

    try:
        return describe(system)
    except Exception:  # noqa: BLE001  (a description must never stop a run)
        return json.dumps({"type": type(system).__name__})


def _chunked(sys, grid, cfg, ics, directory, chunk, settings, bar, shape, client=None):
    """Brute force over the grid in chunks; with a directory each chunk is written as it
    finishes, and finished chunks are read back instead of recomputed.

    Chunks run in two waves: the first chunk alone (it finds the attractors and claims
    their basin cells), then every other chunk from the state after the first — so they are
    independent of each other and can run anywhere (on the workers of a Dask ``client``, or
    here one after another) with the same results. Their catalogues are then merged in
    chunk order (a new attractor matching an earlier one is the same attractor)."""
    N = len(ics)
    chunk = N if chunk is None and directory is None else (chunk or 16384)
    chunk = _validate.count("chunk", chunk, 1)
    # a spread-out order: neighbouring grid points land in different parts of the stream,
    # so basin cells fill in evenly
    order = np.random.default_rng(12345).permutation(N)
    pieces = [order[a:a + chunk] for a in range(0, N, chunk)]
    fate = np.full(N, UNRESOLVED_FATE)
    used = np.zeros(N, int)
    d = None
    if directory is not None:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        key = json.dumps({k: settings[k] for k in settings if k != "system"}, sort_keys=True) + \
            hashlib.sha256(settings["system"].encode()).hexdigest()
        sfile = d / "settings.json"
        if sfile.exists():
            old = sfile.read_text()
            if old != key:
                raise ValueError(f"directory {str(d)!r} holds chunks written for different "
                                 "settings; allowed: the same settings, or a new directory")
        else:
            sfile.write_text(key)

    def path(c):
        return d / f"chunk_{c:04d}.npz" if d is not None else None

    def saved(c):
        p = path(c)
        if p is None or not p.exists():
            return None
        with np.load(p, allow_pickle=False) as z:
            return z["fate"], z["used"], str(z["catalogue"])

    def write(c, res):
        p = path(c)
        if p is not None:
            tmp = p.with_name(p.stem + ".tmp.npz")
            np.savez(tmp, fate=res[0], used=res[1], catalogue=np.asarray(res[2]))
            tmp.replace(p)

    complete = True
    results = {}
    try:
        res0 = saved(0)
        if res0 is None:
            res0 = _basin_chunk(sys, grid, cfg, _Catalogue().to_json(), fate, ics, shape, pieces[0], bar)
            write(0, res0)
        else:
            bar.step(len(pieces[0]))
        results[0] = res0
        fate0 = fate.copy()
        fate0[pieces[0]] = res0[0]
        todo = []
        for c in range(1, len(pieces)):
            res = saved(c)
            if res is None:
                todo.append(c)
            else:
                results[c] = res
                bar.step(len(pieces[c]))
        items = [(sys, grid, cfg, res0[2], fate0, ics, shape, pieces[c]) for c in todo]
        if client is None:
            gen = ((c, _basin_chunk(*item, bar)) for c, item in zip(todo, items))
        else:
            from .._core.distributed import as_completed_chunks

            gen = as_completed_chunks(client, _basin_chunk, items, (), keys=todo)
        for c, res in gen:
            write(c, res)
            results[c] = res
            if client is not None:
                bar.step(len(pieces[c]))
    except KeyboardInterrupt:
        complete = False
        warnings.warn("basins interrupted: the finished chunks are kept; unfinished points are "
                      "labelled −2", stacklevel=3)
    # merge in chunk order: the first chunk's catalogue, then each chunk's new attractors
    cat = _Catalogue.from_json(results[0][2]) if 0 in results else _Catalogue()
    n0 = len(cat)
    for c in sorted(results):
        f, u, cj = results[c]
        mapping = np.arange(max(n0, 1))
        if c:
            items_c = _Catalogue.from_json(cj).items
            mapping = np.zeros(len(items_c), int)
            for a, e in enumerate(items_c):
                if a < n0:
                    mapping[a] = a
                    continue
                j = cat.match(e, grid, cfg.match_tol)
                if j < 0:
                    cat.items.append(e)
                    j = len(cat) - 1
                mapping[a] = j
        f = np.asarray(f)
        fate[pieces[c]] = np.where(f >= 0, mapping[np.clip(f, 0, len(mapping) - 1)], f)
        used[pieces[c]] = u
    # the shared cells of the final state (the same whichever chunks were resumed)
    shared = _restored(sys, grid, cfg, cat, fate, ics, shape).shared
    return fate, used, cat, shared, complete


def _basin_chunk(sys, grid, cfg, cat_json, fate, ics, shape, idx, bar=None):
    """One chunk of the brute force: the runner restored from (catalogue, finished fates),
    run on the grid points ``idx``. Returns (fates, meshes used, catalogue JSON). A pure
    function of its arguments: the same here or on a Dask worker."""
    runner = _restored(sys, grid, cfg, _Catalogue.from_json(cat_json), fate, ics, shape)
    f, u = runner.run(ics[idx], progress=bar, gidx=idx)
    return np.asarray(f), np.asarray(u), runner.cat.to_json()


def _restored(sys, grid, cfg, cat, fate, ics, shape):
    """A runner in the state rebuilt from saved data alone: the catalogue's cells and the
    interior grid points among the finished ones."""
    runner = _Runner(sys, grid, cfg, _Catalogue.from_json(cat.to_json()),
                     topo=(shape, fate.copy(), grid.index(ics)))
    runner.claim_interior(np.nonzero(fate >= 0)[0])
    return runner


def _dataset(xr, sys, xs, vs, basin, used, cat, settings, shared, entropy_box, complete,
             plane=(0, 1), d=2):
    A = len(cat)
    N = basin.size
    names, units = _state_names(sys, plane)
    pts = cat.points(d)
    px, pv = pts[..., plane[0]], pts[..., plane[1]]
    npts = px.shape[1]
    counts = np.array([np.sum(basin == a) for a in range(A)], float)
    frac = counts / N
    err = np.sqrt(frac * (1 - frac) / N)
    get = lambda k, dt=float: np.array([e[k] for e in cat.items], dtype=dt)  # noqa: E731
    contact = np.array([e["contact"] for e in cat.items], float).reshape(A, 3)
    ds = xr.Dataset(
        {
            "basin": (("v", "x"), basin.astype(np.int32)),
            "steps": (("v", "x"), used.astype(np.int32)),
            "label": (("attractor",), np.array([e["label"] for e in cat.items], dtype=str)),
            "fraction": (("attractor",), frac),
            "fraction_error": (("attractor",), err),
            "micro_period": (("attractor",), get("micro_period", int)),
            "macro_period": (("attractor",), get("macro_period", int)),
            "n_clusters": (("attractor",), get("n_clusters", int)),
            "lyapunov": (("attractor",), get("lyapunov")),
            "contact_forward": (("attractor",), contact[:, 0]),
            "contact_lost": (("attractor",), contact[:, 1]),
            "contact_back": (("attractor",), contact[:, 2]),
            "impacts": (("attractor",), get("impacts")),
            "points_x": (("attractor", "point"), px),
            "points_v": (("attractor", "point"), pv),
            **({"points": (("attractor", "point", "state"), pts)} if d > 2 else {}),
        },
        coords={"x": ("x", xs, {"long_name": names[0], "units": units[0]}),
                "v": ("v", vs, {"long_name": names[1], "units": units[1]}),
                "attractor": np.arange(A), "point": np.arange(npts),
                **({"state": list(sys.state_names)} if d > 2 else {})},
    )
    if d > 2:
        ds.attrs.update(plane=json.dumps(list(plane)), fixed=json.dumps(settings["fixed"]))
    ent = basin_entropy(basin, entropy_box) if min(basin.shape) >= entropy_box else {}
    unc = uncertainty_exponent(basin) if min(basin.shape) >= 8 else {}
    from .bifurcation import _version

    ds.attrs.update({
        "kind": "basins", "method": settings["method"], "section": settings["section"],
        "start": int(settings["settings"]["start"]), "r": int(sys.r),
        "grid_note": f"grid points are the states at the start of mesh {settings['settings']['start']}",
        "settings": json.dumps(settings["settings"]), "system": settings["system"],
        "diverged_fraction": float(np.mean(basin == DIVERGED_FATE)),
        "unresolved_fraction": float(np.mean(basin == UNRESOLVED_FATE)),
        "shared_cells": int(shared),
        "basin_entropy": ent.get("S_b", float("nan")),
        "boundary_basin_entropy": ent.get("S_bb", float("nan")),
        "fractal_boundary": int(ent.get("fractal", False)),
        "entropy_box": int(entropy_box),
        "uncertainty_exponent": unc.get("alpha", float("nan")),
        "uncertainty_exponent_error": unc.get("alpha_error", float("nan")),
        "complete": int(complete), "catalogue": cat.to_json(), "gearjax": _version(),
    })
    return ds


def _point_vars(dims, pts):
    """Attractor points (…, point, d) as dataset variables: ``points_x``/``points_v`` for a
    2-d state (the plane of the gear model), ``points`` (…, point, state) otherwise."""
    if pts.shape[-1] == 2:
        return {"points_x": (dims + ("point",), pts[..., 0]),
                "points_v": (dims + ("point",), pts[..., 1])}
    return {"points": (dims + ("point", "state"), pts)}


def _ic_coords(arr):
    if arr.shape[1] == 2:
        return {"x0": ("ic", arr[:, 0]), "v0": ("ic", arr[:, 1])}
    return {"y0": (("ic", "state"), arr)}


def _fates(sys, arr, cfg, cell):
    """The early-stopping brute force on states ``arr`` (B, d) with a fate grid of
    ``cell``-sized cells over their bounding box, doubled (`_box_grid`): (runner, fates,
    steps used)."""
    runner = _Runner(sys, _box_grid(sys, cfg, cell, arr), cfg)
    fate, used = runner.run(arr)
    return runner, fate, used


def _box_grid(sys, cfg, cell, box):
    """The fate grid of `_fates`: ``cell``-sized cells over the bounding box of the states
    ``box``, doubled."""
    lo, hi = box.min(0), box.max(0)
    span = np.maximum(hi - lo, 10 * cell)
    lo, hi = lo - span / 2, hi + span / 2
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    return _Grid(tuple(float(a) for a in lo), (float(cell),) * len(lo), tuple(int(k) for k in n),
                 _phases(sys, cfg.section))


def basin_fractions(system, ics, *, section: str = "macro", start: int = 0,
                    solver: Solver | None = None, batch: int | None = None,
                    max_meshes: int = 3000, discover_meshes: int = 100, stop_after=(2, 4),
                    n_keep: int | None = None, match_tol: float = 0.05, cell: float = 0.02,
                    chaos_steps: int = 256, lyapunov_meshes: int = 512):
    """Monte Carlo basin fractions from arbitrary initial states ``ics`` (B, 2) at the start
    of mesh ``start``, by the same early-stopping brute force as `basins` (fate grid of
    ``cell``-sized cells over the states' bounding box, doubled).

    **Returns:** an ``xarray.Dataset``: ``fate`` (ic) (attractor index, −1 diverged, −2
    unresolved), per attractor ``label``, ``fraction`` and ``fraction_error`` (the
    binomial standard error sqrt(f (1 − f) / B)), periods, λ_max and section points; attrs
    ``diverged_fraction`` and ``unresolved_fraction`` with their errors.
    """
    import xarray as xr

    sys = as_system(system, solver)
    arr = np.asarray(ics, dtype=float)
    d = sys.dim if sys.dim is not None else (arr.shape[-1] if arr.ndim == 2 else 2)
    if arr.ndim != 2 or arr.shape[1] != d or len(arr) < 1:
        raise ValueError(f"ics must be an array of initial states (B, {d}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("ics must be finite (no NaN or infinity)")
    if not (isinstance(cell, (int, float)) and math.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive number (state units), got {cell!r}")
    _check_section(sys, section, "brute")
    cfg = _settings(sys, section, start, batch, len(arr), max_meshes, discover_meshes, stop_after,
                    n_keep, match_tol, chaos_steps, lyapunov_meshes)
    runner, fate, used = _fates(sys, arr, cfg, cell)
    cat = runner.cat
    A, B = len(cat), len(arr)
    frac = np.array([np.mean(fate == a) for a in range(A)])
    err = np.sqrt(frac * (1 - frac) / B)
    pts = cat.points(d)
    npts = pts.shape[1]
    fd = float(np.mean(fate == DIVERGED_FATE))
    fu = float(np.mean(fate == UNRESOLVED_FATE))
    ds = xr.Dataset(
        {"fate": (("ic",), fate.astype(np.int32)), "steps": (("ic",), used.astype(np.int32)),
         "label": (("attractor",), np.array([e["label"] for e in cat.items], dtype=str)),
         "fraction": (("attractor",), frac), "fraction_error": (("attractor",), err),
         "micro_period": (("attractor",), np.array([e["micro_period"] for e in cat.items], int)),
         "macro_period": (("attractor",), np.array([e["macro_period"] for e in cat.items], int)),
         "lyapunov": (("attractor",), np.array([e["lyapunov"] for e in cat.items], float)),
         **_point_vars(("attractor",), pts)},
        coords={**_ic_coords(arr), "attractor": np.arange(A), "point": np.arange(npts)},
        attrs={"kind": "basin_fractions", "section": section, "start": int(start), "r": int(sys.r),
               "diverged_fraction": fd, "diverged_fraction_error": math.sqrt(fd * (1 - fd) / B),
               "unresolved_fraction": fu, "shared_cells": int(runner.shared),
               "settings": json.dumps(dataclasses.asdict(cfg)), "system": _describe(system),
               "catalogue": cat.to_json()})
    return ds
