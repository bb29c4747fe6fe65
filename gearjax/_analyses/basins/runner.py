"""The early-stopping brute force: a stream of trajectories through one working shape,
looked up in the fate grid after every section step, candidates classified and catalogued.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..._core import validate as _validate
from ..._core.engine import OK
from ..sections import Section, classify_section
from ..._systems.base import AbstractSystem
from .grid import DIVERGED_FATE, UNRESOLVED_FATE, _Grid, _claim
from .catalogue import _Catalogue, _merge, _settled


def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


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

    def __init__(self, sys: AbstractSystem, grid: _Grid, cfg: _Settings, catalogue=None, topo=None):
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
        return more

    # -- the stream -----------------------------------------------------------------------
    def run(self, ics, progress=None, gidx=None, quick=None):
        """Fates (N,) and meshes (steps) integrated (N,) of initial states ics (N, d) at
        the start of mesh ``start``. Every call advances the working set by one step (one
        mesh, or one period); section lookups every ``step`` calls, at the phase of the
        combination cycle; new trajectories enter at phase 0 only, so the whole working
        set stays in phase and one call serves it. ``quick`` (N,) marks states expected on
        or near an attractor (seeds from a neighbouring parameter value): they become
        candidates after one window of ``n_keep`` meshes instead of ``discover_meshes``."""
        w = _Stream(self, ics, progress, gidx, quick)
        while True:
            cyc = w.calls % self.r  # mesh phase of the working set
            if cyc == 0:
                w.admit()
            if not np.any(w.slot >= 0):
                break
            self._advance_stream(w, cyc)
            cyc = w.calls % self.r
            if cyc % self.step:  # not on the section
                continue
            cells = self._stop_known(w, (cyc // self.step) % self.P)
            self._try_candidates(w, cells)
        return w.fate, w.used

    def _advance_stream(self, w, cyc):
        """One map step of the working set, its history kept; failures finish as diverged."""
        cfg, H = self.cfg, self.cfg.n_keep
        act = w.slot >= 0
        hpos = w.calls % H
        w.hist[:, hpos] = w.y
        y1, st, c1, i1 = self._call(np.where(act[:, None], w.y, 0.0), cfg.start + cyc, 1)
        w.hist_c[:, hpos] = c1
        w.hist_i[:, hpos] = i1
        w.calls += 1
        w.y = np.where(act[:, None], y1, 0.0)
        w.meshes = w.meshes + act
        failed = act & (st != OK)
        if np.any(failed):
            w.finish(np.nonzero(failed)[0], np.full(int(failed.sum()), DIVERGED_FATE))

    def _stop_known(self, w, ph):
        """Look the working set up in the fate grid at section phase ``ph``; stop the
        trajectories with enough consecutive hits of one fate. Returns their cells."""
        cfg, g = self.cfg, self.grid
        n_att, n_bas = cfg.stop_after
        act = w.slot >= 0
        cells = g.index(w.y)
        inside = act & (cells >= 0)
        code = np.where(inside, self.codes[np.where(inside, ph * g.size + cells, 0)], 0)
        acell = self.agrid.index(w.y)
        ain = act & (acell >= 0)
        acode = np.where(ain, self.acodes[np.where(ain, ph * self.agrid.size + acell, 0)], 0)
        code = np.where(acode != 0, acode, code)
        known = code > 0
        f_now = np.where(known, (code - 1) // 2, -9)
        is_att = known & (code % 2 == 1)
        same = known & (f_now == w.run_f)
        w.run_n = np.where(same, w.run_n + 1, np.where(known, 1, 0))
        w.run_f = np.where(known, f_now, -9)
        need = np.where(is_att, n_att, n_bas)
        done = act & known & (w.run_n >= need)
        if np.any(done):
            sl = np.nonzero(done)[0]
            w.finish(sl, f_now[sl])
        return cells

    def _try_candidates(self, w, cells):
        """Classify the candidates: a whole window of history, unstopped for
        discover_meshes since the last try (a quarter of that once no new states are left),
        or out of meshes; finish those with a verdict."""
        cfg, r, H = self.cfg, self.r, self.cfg.n_keep
        act = w.slot >= 0
        wait = w.disc if w.nxt < w.N else max(H, w.disc // 4)
        over = act & (w.meshes >= w.max_m)
        cand = (act & (w.meshes >= w.first_try)
                & ((w.last_try == 0) | (w.meshes - w.last_try >= wait))) | over
        if not np.any(cand):
            return
        sl = np.nonzero(cand)[0]
        key = np.where(cells[sl] >= 0, cells[sl], -2 - np.arange(len(sl)))
        _, first = np.unique(key, return_index=True)
        pick = np.union1d(sl[np.sort(first)][:256], np.nonzero(over)[0])
        w.last_try[pick] = w.meshes[pick]
        # the window: the states at meshes calls − H + 1 … calls (the last is y), and
        # the contact over the last H meshes
        pos = np.arange(w.calls - H + 1, w.calls) % H
        pts = np.concatenate([w.hist[pick][:, pos], w.y[pick][:, None]], axis=1)
        cs = w.hist_c[pick].mean(axis=1)
        im = w.hist_i[pick].mean(axis=1)
        stp = np.zeros(len(pick), int)
        k_first = np.full(len(pick), cfg.start + (w.calls - H + 1) % r)
        old = (w.meshes[pick] >= 3 * w.disc) | over[pick]
        ripe = (w.meshes[pick] >= w.max_m // 2) | over[pick]
        f = self.confirm(pts, stp, cs, im, k_first, old, ripe)
        ok = f != UNRESOLVED_FATE
        # an old candidate without a verdict had λ_max computed over lyapunov_meshes:
        # its next try waits that long (retrying every `wait` meshes only repeats it)
        again = pick[old & ~ok]
        w.last_try[again] += max(0, cfg.lyapunov_meshes - wait)
        lost = over[pick] & ~ok
        if np.any(ok):
            w.finish(pick[ok], f[ok])
        if np.any(lost):
            w.finish(pick[lost], np.full(int(lost.sum()), UNRESOLVED_FATE))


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


class _Stream:
    """The working set of `_Runner.run`: ``batch`` slots, each holding one trajectory (its
    state, meshes run, history window, run of consecutive fate hits) or free (slot −1);
    the queue of initial states behind it; the fates and meshes of the finished ones."""

    def __init__(self, runner, ics, progress, gidx, quick):
        cfg = runner.cfg
        self.runner, self.ics, self.progress, self.gidx, self.quick = runner, ics, progress, gidx, quick
        self.N, d = ics.shape
        W, H = cfg.batch, cfg.n_keep
        self.fate = np.full(self.N, UNRESOLVED_FATE)
        self.used = np.zeros(self.N, int)
        self.nxt = 0  # the next initial condition to enter
        self.slot = np.full(W, -1)
        self.y = np.zeros((W, d))
        self.meshes = np.zeros(W, int)
        self.last_try = np.zeros(W, int)
        self.first_try = np.zeros(W, int)
        self.run_f = np.full(W, -9)
        self.run_n = np.zeros(W, int)
        self.hist = np.zeros((W, H, d))
        self.hist_c = np.zeros((W, H, 3))
        self.hist_i = np.zeros((W, H))
        self.calls = 0
        self.max_m = cfg.max_steps * runner.step
        self.disc = cfg.discover_steps * runner.step

    def admit(self):
        """Fill the free slots from the queue (at phase 0 of the combination cycle)."""
        if self.nxt >= self.N:
            return
        H, disc = self.runner.cfg.n_keep, self.disc
        free = np.nonzero(self.slot < 0)[0]
        take = min(len(free), self.N - self.nxt)
        if not take:
            return
        fs = free[:take]
        self.slot[fs] = np.arange(self.nxt, self.nxt + take)
        self.y[fs] = self.ics[self.nxt:self.nxt + take]
        self.nxt += take
        self.meshes[fs] = 0
        self.last_try[fs] = 0
        self.run_f[fs] = -9
        self.run_n[fs] = 0
        self.first_try[fs] = max(H, disc) if self.quick is None else np.where(
            self.quick[self.slot[fs]], H, max(H, disc))

    def finish(self, sl, f):
        """Slots ``sl`` end with fates ``f``: recorded, the slots freed."""
        idx = self.slot[sl]
        self.fate[idx] = f
        self.used[idx] = self.meshes[sl] // self.runner.step
        if self.gidx is not None:
            self.runner.finished(self.gidx[idx], f)
        self.slot[sl] = -1
        if self.progress is not None:
            self.progress.step(len(idx))

