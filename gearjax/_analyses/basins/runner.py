"""The early-stopping brute force, host side: settings, the catalogue's verdicts on
candidates (`Runner.confirm`), and the loop of device calls (`_DeviceRun`) around the
device-resident program of `device.py`, which steps the working set, looks it up in the fate
grid and stops and refills it; the host sees the batch only at candidate steps.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
from typing import Any, cast

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..._core import validate as _validate
from ..._core.engine import DIVERGED, OK
from ..._systems.base import AbstractSystem
from ..._systems.capabilities import contact_columns
from ..sections import Section, classify_section
from . import device
from .catalogue import Catalogue, _merge, _settled
from .grid import DIVERGED_FATE, UNRESOLVED_FATE, _claim, _Grid
from .settings import RunnerSettings


def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


@eqx.filter_jit
def _points(sys, y, k0, n, step):
    pts, st = sys.section_points(y, k0, n, step)
    return pts, st


@dataclasses.dataclass
class ResolvedSettings:
    """A `RunnerSettings` resolved for one system and number of states
    (`resolve_settings`): meshes in section steps, ``batch`` and ``n_keep`` given. Its
    fields are the ``attrs["settings"]`` of the results (the shocks read them back)."""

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


class Runner:
    """Runs batches of initial conditions through the early-stopping brute force, sharing
    one fate grid and one catalogue."""

    corner_samples: int  # corners the last cell map sampled (set by `cellmap._cell_map`)

    def __init__(self, sys: AbstractSystem, grid: _Grid, cfg: ResolvedSettings, catalogue=None,
                 topo=None, capacity=None):
        self.sys, self.grid, self.cfg = sys, grid, cfg
        # the states one run holds at most, for the device's record shapes (one compiled
        # program for every run of this runner: a basin grid's chunks, redo, cell map)
        self.capacity = capacity if capacity is not None else (
            math.prod(topo[0]) if topo is not None else 0)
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
        # every basin-grid point has a basin cell of its own (the device's claims need it)
        self.own_cells = topo is not None and _injective(topo[2])
        self._mapper: _DeviceRun | None = None  # the device run of map_states
        self.cat = catalogue if catalogue is not None else Catalogue()
        self.shared = 0
        self.calls = self.steps = 0  # device calls and steps of the working set, all runs
        for a, e in enumerate(self.cat.items):
            self._register(a, e)

    # -- engine calls at the one working shape --------------------------------------------
    def _collect(self, y, k_first, n_points, step):
        """States at the start of n_points steps of ``step`` map steps each, in slices of
        the working shape (one device call per slice): (points (C, n_points, d), NaN after a
        failure, status)."""
        W = self.cfg.batch
        out_p, out_s = [], []
        for a in range(0, len(y), W):
            yy = y[a:a + W]
            pad = np.zeros((W, y.shape[1]))
            pad[:len(yy)] = np.where(np.isfinite(yy), yy, 0.0)
            pts, st = _points(self.sys, jnp.asarray(pad), jnp.asarray(k_first), int(n_points),
                              int(step))
            pts, st = np.array(pts)[:len(yy)], np.asarray(st)[:len(yy)]
            pts[st != OK] = np.nan
            out_p.append(pts)
            out_s.append(st)
        return np.concatenate(out_p), np.concatenate(out_s)

    def map_states(self, states, k0, n):
        """States (M, d) at step index k0 mapped ``n`` steps: (states, status), NaN and
        DIVERGED for a failed one. Runs in the device program of `run` (its stepping mode:
        no lookups, no stops), so cell mapping compiles no engine program of its own."""
        if self._mapper is None:  # its arrays placed once for every map of this runner
            self._mapper = _DeviceRun(self, np.zeros((0, len(self.grid.lo))), None, None, None)
        return self._mapper.map(np.asarray(states, float), int(k0), int(n))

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
        items = self._verdicts(pts, st, contact, imp, k_first, old)
        more = self._more_points(pts, items)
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
            item = _item(lab, periodic, p, r, mo, j, contact[i], imp[i], macro, reg, reg_phase)
            a = self.cat.match(item, self.grid, cfg.match_tol)
            if a < 0:
                self.cat.items.append(item)
                a = len(self.cat) - 1
                self._register(a, item)
            fates[i] = a
        return fates

    def _verdicts(self, pts, st, contact, imp, k_first, old):
        """{candidate: (first mesh, Motion, index in it)}: `classify_section` per mesh phase
        (one phase per call), λ_max only for the ``old`` ones without a period."""
        cfg, r = self.cfg, self.r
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
        return items

    def _more_points(self, pts, items):
        """{candidate: (micro points, status, first mesh)}: many more section points for the
        non-periodic verdicts (chaos, QP), all such candidates at once."""
        cfg, r = self.cfg, self.r
        # non-periodic verdicts: many more section points, all such candidates at once
        chaos = [i for i, (k0, mo, j) in items.items()
                 if str(np.atleast_1d(mo.label)[j]) in ("chaos", "QP")]
        more = {}
        if chaos:
            ys, k_last = [], []
            for i in chaos:
                k0 = items[i][0]
                relj = (k0 - cfg.start + np.arange(cfg.n_keep)) % r
                js = np.nonzero(relj == 0)[0] if self.step > 1 else np.arange(cfg.n_keep)
                jj = int(js[-1]) if len(js) else cfg.n_keep - 1
                ys.append(pts[i, jj])
                k_last.append(k0 + jj)
            ks = np.asarray(k_last)
            for kk in np.unique((ks - cfg.start) % r):
                sel = [c for c, k in zip(chaos, ks) if (k - cfg.start) % r == kk]
                ysel = np.stack([ys[chaos.index(c)] for c in sel])
                mp, st2 = self._collect(ysel, cfg.start + int(kk), cfg.chaos_steps, self.step)
                for c, m_, s_ in zip(sel, mp, st2):
                    more[c] = (m_, s_, cfg.start + int(kk))
        return more

    # -- the stream -----------------------------------------------------------------------
    def run(self, ics, progress=None, gidx=None, quick=None):
        """Fates (N,) and section steps integrated (N,) of initial states ics (N, d) at
        the start of mesh ``start``. The working set advances one step (one mesh, or one
        period) at a time on the device (`device.advance`, many steps per call); section
        lookups every ``step`` steps, at the phase of the combination cycle; new
        trajectories enter at phase 0 only, so the whole working set stays in phase.
        ``quick`` (N,) marks states expected on or near an attractor (seeds from a
        neighbouring parameter value): they become candidates after one window of
        ``n_keep`` meshes instead of ``discover_meshes``. ``gidx`` (N,): the basin-grid
        point of each state, whose fate claims interior basin cells."""
        return _DeviceRun(self, np.asarray(ics, float), progress, gidx, quick).run()


def resolve_settings(settings: RunnerSettings, sys: AbstractSystem, n_states: int
                     ) -> ResolvedSettings:
    """The runner's settings for ``sys`` and ``n_states`` initial states from the public
    `RunnerSettings` (checked there): the defaults that depend on them (``batch``,
    ``n_keep``), the system's checks (``n_keep`` >= 2 r) and the meshes in section steps."""
    s = settings
    step = sys.section_step(s.section)
    batch = s.batch
    if batch is None:
        batch = 1 << max(8, min(12, int(math.floor(math.log2(max(n_states // 16, 1))))))
    n_keep = max(64, 4 * sys.r) if s.n_keep is None else s.n_keep
    n_keep = _validate.count("n_keep", n_keep, 2 * sys.r)
    return ResolvedSettings(
        attractor_cell=s.attractor_cell, section=s.section, start=s.start, batch=batch,
        max_steps=max(1, -(-s.max_meshes // step)),
        discover_steps=max(2, -(-s.discover_meshes // step)), stop_after=s.stop_after,
        n_keep=n_keep, match_tol=s.match_tol, chaos_steps=s.chaos_steps,
        lyapunov_meshes=s.lyapunov_meshes)


def check_section(sys, section, method):
    """Check ``section`` ('macro' or 'micro') for ``method`` ('brute' or 'cell'): a
    ValueError naming the value and what is allowed."""
    _check_choice("section", section, ("macro", "micro"))
    if section == "micro" and sys.r > 1 and method == "cell" and sys.r > 64:
        raise ValueError(f"section='micro' cell mapping holds r = {sys.r} copies of the grid (one "
                         "per mesh phase); allowed: r <= 64, or section='macro'")


def _phases(sys, section):
    """Copies of the fate grid: one per mesh phase on Σ_μ when r > 1, else one."""
    return sys.r if (section == "micro" and sys.r > 1) else 1


def _item(lab, periodic, p, r, mo, j, contact, imp, macro, reg, reg_phase):
    """A catalogue entry from candidate j's verdict ``mo`` and its section points."""
    cs = np.asarray(mo.cluster_sizes)
    return {"label": lab, "periodic": periodic, "micro_period": p,
            "macro_period": p // r, "n_clusters": int(np.atleast_1d(mo.n_clusters)[j]),
            "cluster_sizes": np.atleast_1d(cs[j] if cs.ndim > 1 else cs).astype(int),
            "lyapunov": float(np.atleast_1d(mo.lyapunov)[j]),
            "lyapunov_error": float(np.atleast_1d(mo.lyapunov_error)[j]),
            "contact": np.asarray(contact, float), "impacts": float(imp),
            "macro": np.asarray(macro, float), "reg_points": np.asarray(reg, float),
            "reg_phase": np.asarray(reg_phase, int)}


#: the most initial states held on the device at once (a longer queue is split; the working
#: set carries over from one part to the next)
QUEUE_CHUNK = 1 << 20

#: trajectory-steps per device call when no candidate stops the loop earlier (progress and
#: Ctrl-C are seen between calls)
CALL_WORK = 1 << 19

_INT64_MAX = np.iinfo(np.int64).max


def _pow2(n, lo=8):
    return max(lo, 1 << max(0, int(n - 1).bit_length()))


def _store(codes):
    """A code store as the device reads it: (None, values) dense, or (sorted keys padded
    with int64 max to a power of two, values) sparse."""
    if isinstance(codes, np.ndarray):
        return None, codes
    cap = _pow2(len(codes.keys) + 1)
    keys = np.full(cap, _INT64_MAX, np.int64)
    vals = np.zeros(cap, np.int32)
    keys[:len(codes.keys)] = codes.keys
    vals[:len(codes.vals)] = codes.vals
    return keys, vals


class _DeviceRun:
    """One `Runner.run`: the device program called until every state has a fate; between
    calls the host classifies the candidates (`Runner.confirm`) and extends the
    catalogue and the fate grid."""

    def __init__(self, runner, ics, progress, gidx, quick):
        self.rn, self.ics, self.progress = runner, ics, progress
        cfg, sys = runner.cfg, runner.sys
        self.N, d = ics.shape
        # the device's records, padded: one compiled shape for every run of the runner
        self.Np = _pow2(max(self.N, runner.capacity), 256)
        W, H = cfg.batch, cfg.n_keep
        self.gidx = None if gidx is None else np.asarray(gidx, np.int64)
        self.quick = np.zeros(self.N, bool) if quick is None else np.asarray(quick, bool)
        topo = runner.topo
        # interior cells are claimed on the device where the codes are dense and every
        # basin-grid point has a cell of its own; otherwise here, after each call. A run
        # without grid points (gidx None) claims nothing, in the same program.
        self.dev_claims = topo is not None and isinstance(runner.codes, np.ndarray) and \
            runner.own_cells
        self.host_claims = topo is not None and not self.dev_claims and self.gidx is not None
        step = runner.step
        self.plan = device.Plan(
            r=int(runner.r), step=int(step), start=int(cfg.start), phases=int(runner.P),
            n_keep=int(H), disc=int(cfg.discover_steps * step), max_m=int(cfg.max_steps * step),
            n_att=int(cfg.stop_after[0]), n_bas=int(cfg.stop_after[1]),
            topo=tuple(int(a) for a in topo[0]) if self.dev_claims else None)
        dt = jnp.result_type(float)
        i64, i32 = np.int64, np.int32

        def full(shape, val, dtype):  # strongly typed (a weak type would recompile); host
            return np.full(shape, val, dtype)  # arrays, placed below (no program to compile)

        host: Any = np.asarray  # host arrays too, typed as the device arrays they become

        self.w = device.Work(
            y=full((W, d), 0.0, dt), slot=full(W, -1, i64), meshes=full(W, 0, i64),
            last_try=full(W, 0, i64), first_try=full(W, 0, i64), run_f=full(W, -9, i64),
            run_n=full(W, 0, i64), hist=full((H, W, d), 0.0, dt),
            hist_c=full((H, W, len(contact_columns(sys))), 0.0, dt), hist_i=full((H, W), 0.0, dt),
            calls=full((), 0, i64), nxt=full((), 0, i64),
            fate=full(self.Np, UNRESOLVED_FATE, i32), used=full(self.Np, 0, i32),
            codes=_store(runner.codes),
            gfate=host(topo[1], i32) if self.dev_claims else full(1, 0, i32),
            shared=full((), 0, i64), done=full((), 0, i64),
            cand=full(W, False, bool), cells=full(W, -1, i64))
        g, a = runner.grid, runner.agrid
        self.q = device.Queue(
            ics=full((min(QUEUE_CHUNK, self.Np), d), 0.0, dt),
            quick=full(min(QUEUE_CHUNK, self.Np), False, bool),
            gidx=host(np.pad(self.gidx if self.gidx is not None else
                             np.full(self.N, -1, np.int64), (0, self.Np - self.N),
                             constant_values=-1)) if self.dev_claims
            else full(1, 0, i64),
            lo=full((), 0, i64), hi=full((), 0, i64), total=full((), self.N, i64),
            mode=full((), 0, i64), acodes=_store(runner.acodes),
            cell_of=host(topo[2], i64) if self.dev_claims else full(1, 0, i64),
            g_lo=host(g.lo, dt), g_h=host(g.h, dt), g_n=host(g.n, i64),
            a_lo=host(a.lo, dt), a_h=host(a.h, dt), a_n=host(a.n, i64))
        self.w = device.put_work(self.w)
        # the system's arrays placed once as the program reads them (not copied every call)
        dyn, static = eqx.partition(sys, eqx.is_array)
        self.sys = eqx.combine(device.put_shared(dyn, W), static)
        self.q = device.put_shared(self.q, W)
        self.budget = self._shared(full((), max(16, CALL_WORK // W) if not self.host_claims else
                           max(2, 8 * step), i64))
        self.seen = np.full(self.N, UNRESOLVED_FATE) if self.host_claims else None
        self.verdict = None  # the host's verdicts, applied at the start of the next call
        self.stats = [0, 0]  # device calls, steps
        self.done = 0

    def run(self):
        N = self.N
        if N == 0:
            return np.zeros(0, int), np.zeros(0, int)
        for lo in range(0, N, QUEUE_CHUNK):
            hi = min(N, lo + QUEUE_CHUNK)
            rows = min(QUEUE_CHUNK, self.Np)
            part = device.put_shared((np.pad(self.ics[lo:hi], ((0, rows - hi + lo), (0, 0))),
                                      np.pad(self.quick[lo:hi], (0, rows - hi + lo)),
                                      np.asarray(np.int64(lo)), np.asarray(np.int64(hi))),
                                     self.rn.cfg.batch)
            self.q = self.q._replace(ics=part[0], quick=part[1], lo=part[2], hi=part[3])
            self._part(hi)
        w = self.w
        rn = self.rn
        rn.shared += int(w.shared)
        rn.calls += self.stats[0]
        rn.steps += self.stats[1]
        if self.dev_claims:
            rn.codes = np.array(w.codes[1])
            rn.topo[1][:] = np.asarray(w.gfate)
        return (np.asarray(w.fate)[:N].astype(int), np.asarray(w.used)[:N].astype(int))

    def map(self, states, k0, n):
        """`Runner.map_states` in slices of the working shape."""
        rn, plan = self.rn, self.plan
        W = rn.cfg.batch
        q = self.q._replace(mode=self._shared(np.asarray(np.int64(1))))
        budget = self._shared(np.asarray(np.int64(n)))
        calls = self._shared(np.asarray(np.int64((k0 - plan.start) % plan.r)))
        out_y, out_s = [], []
        for a in range(0, len(states), W):
            part = states[a:a + W]
            y = np.zeros((W, part.shape[1]))
            y[:len(part)] = part
            slot = np.full(W, -1, np.int64)
            slot[:len(part)] = np.arange(len(part))
            w = self.w._replace(y=device.put_slots(y, W), slot=device.put_slots(slot, W),
                                calls=calls)
            if not a:
                self._compile_ahead(w, q, budget, self._no_verdict(w))
            w, _ = device.advance(plan, self.sys, w, q, budget, self._no_verdict(w))
            ok = np.asarray(w.slot)[:len(part)] >= 0
            y1 = np.array(w.y)[:len(part)]
            y1[~ok] = np.nan
            out_y.append(y1)
            out_s.append(np.where(ok, OK, DIVERGED))
        return np.concatenate(out_y), np.concatenate(out_s)

    def _part(self, hi):
        """Run until the queue up to index ``hi`` has entered and, for the last part, every
        slot has finished."""
        plan = self.plan
        self._compile_ahead(self.w, self.q, self.budget,
                            self.verdict if self.verdict is not None else self._no_verdict(self.w))
        while True:
            verdict = self.verdict if self.verdict is not None else self._no_verdict(self.w)
            self.w, n = device.advance(plan, self.sys, self.w, self.q, self.budget, verdict)
            self.verdict = None
            self.stats[0] += 1
            self.stats[1] += int(n)
            self._after()
            cand = np.asarray(self.w.cand)
            if cand.any():
                self._candidates(cand)
                continue
            if int(n) >= int(self.budget):
                continue
            # the working set is empty or this part of the queue has entered
            nxt = int(self.w.nxt)
            if nxt >= hi and (hi < self.N or not np.any(np.asarray(self.w.slot) >= 0)):
                return
            if not np.any(np.asarray(self.w.slot) >= 0):
                # every slot finished between two phase-0 steps: idle to the next one
                calls = int(self.w.calls)
                self.w = self.w._replace(calls=self._shared(
                    np.asarray(np.int64(calls + (-calls % plan.r)))))

    def _shared(self, tree):
        return device.put_shared(tree, self.rn.cfg.batch)

    def _compile_ahead(self, w, q, budget, verdict):
        """The device program for these arguments lowered here and compiled in a
        background thread (XLA's compilation releases the GIL) while this thread prepares
        what the run needs later: the candidates' window program (compiled at once beside
        it) and the results' xarray. A cold call thus no longer meets them one after
        another; the calls of `advance` then find the program in jit's cache. When it is
        compiled already (a warm call), lowering and compiling are cache look-ups."""
        # (eqx.filter_jit's wrapper has the .lower of jax.jit, which its type does not show)
        lowered = cast(Any, device.advance).lower(self.plan, self.sys, w, q, budget, verdict)
        with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="gearjax-compile") as pool:
            done = pool.submit(lowered.compile)
            cast(Any, device.window).lower(w, np.zeros(_WINDOW, np.int64),
                                           self.rn.cfg.n_keep).compile()
            _prepare_results()
            done.result()

    def _no_verdict(self, w):
        """The verdict of a call after no candidates: last_try as it is, nothing finished."""
        W = self.rn.cfg.batch
        return device.put_slots((w.last_try, np.zeros(W, bool), np.zeros(W, np.int64)), W)

    def _after(self):
        """Progress, and the interior claims made here (sparse codes)."""
        done = int(self.w.done)
        if self.progress is not None and done > self.done:
            self.progress.step(done - self.done)
        self.done = done
        if self.host_claims:
            assert self.seen is not None and self.gidx is not None  # kept for host claims
            fate = np.asarray(self.w.fate)[:self.N]
            new = np.nonzero(fate != self.seen)[0]
            if len(new):
                self.seen[new] = fate[new]
                self.rn.finished(self.gidx[new], fate[new])
                self.w = self.w._replace(codes=self._shared(_store(self.rn.codes)))

    def _candidates(self, cand):
        """`confirm` the candidates of this step (one per basin cell, at most 256, and every
        one out of meshes); finish those with a verdict."""
        rn, cfg, plan = self.rn, self.rn.cfg, self.plan
        H, r = cfg.n_keep, rn.r
        w = self.w
        slot, meshes = np.asarray(w.slot), np.asarray(w.meshes)
        cells, last_try = np.asarray(w.cells), np.array(w.last_try)
        act = slot >= 0
        over = act & (meshes >= plan.max_m)
        sl = np.nonzero(cand)[0]
        key = np.where(cells[sl] >= 0, cells[sl], -2 - np.arange(len(sl)))
        _, first = np.unique(key, return_index=True)
        pick = np.union1d(sl[np.sort(first)][:256], np.nonzero(over)[0])
        # the candidates of one cell are tried together: its representative's verdict
        # stands for them (they stop on its attractor's cells, or wait as it does)
        tried = np.union1d(sl[np.isin(key, key[np.sort(first)][:256])], pick)
        last_try[tried] = meshes[tried]
        padded = np.zeros(_pow2(len(pick), _WINDOW), np.int64)  # one shape: compiled ahead
        padded[:len(pick)] = pick
        pts, cs, im = (np.asarray(a)[:len(pick)] for a in device.window(w, padded, H))
        k_first = np.full(len(pick), cfg.start + (int(w.calls) - H + 1) % r)
        old = (meshes[pick] >= 3 * plan.disc) | over[pick]
        ripe = (meshes[pick] >= plan.max_m // 2) | over[pick]
        if self.dev_claims:
            rn.codes = np.array(w.codes[1])  # the device's claims, before any of the host's
        n_cat = len(rn.cat)
        f = rn.confirm(pts, np.zeros(len(pick), int), cs, im, k_first, old, ripe)
        ok = f != UNRESOLVED_FATE
        wait = plan.disc if int(w.nxt) < self.N else max(H, plan.disc // 4)
        # an old candidate without a verdict had λ_max computed over lyapunov_meshes: its
        # next try waits that long (retrying every `wait` meshes only repeats it)
        again = pick[old & ~ok]
        last_try[again] += max(0, cfg.lyapunov_meshes - wait)
        lost = over[pick] & ~ok
        mask = np.zeros(len(slot), bool)
        fv = np.full(len(slot), UNRESOLVED_FATE)
        mask[pick[ok]] = True
        fv[pick[ok]] = f[ok]
        mask[pick[lost]] = True
        if len(rn.cat) != n_cat or self.host_claims:
            w = w._replace(codes=self._shared(_store(rn.codes)))
            self.q = self.q._replace(acodes=self._shared(_store(rn.acodes)))
        self.w = w
        self.verdict = device.put_slots((last_try, mask, fv.astype(np.int64)), cfg.batch)


#: the candidates' windows are read in batches of at least this many (256 are picked at most,
#: beside those out of meshes): one compiled shape, made ahead (`_DeviceRun._compile_ahead`)
_WINDOW = 256

_RESULTS_READY: list[bool] = []


def _prepare_results():
    """Import xarray and make a first Dataset, which imports the array modules xarray
    probes (dask among them, about a second): done while the device program compiles, so
    that the results are made at once after the run."""
    if not _RESULTS_READY:
        import xarray as xr

        xr.Dataset({"a": ("x", np.zeros(1))}, coords={"x": [0.0]})
        _RESULTS_READY.append(True)


def _injective(cell_of):
    c = np.asarray(cell_of)
    c = c[c >= 0]
    return len(np.unique(c)) == len(c)
