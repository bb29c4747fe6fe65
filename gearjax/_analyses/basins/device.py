"""The device-resident part of the early-stopping brute force: one compiled program that
advances the working set many section steps per call.

Inside the program (a ``lax.while_loop``, one mesh — one step of the system — per trip):
the step of every slot, the ring buffer of its last ``n_keep`` states, the failures, the
fate-grid lookup at every section step (the codes live on the device), the consecutive-hit
stop rules, the fates and steps of the finished states, the claims of interior basin cells
of a basin grid, and the refill of free slots from the queue of initial states at phase 0
of the combination cycle. The loop returns to the host when a slot has become a candidate
(its window is to be classified), when the working set is empty, or when the step budget
of the call is spent. The host then classifies the candidates, extends the catalogue and
the fate grid, and calls again: one host round trip per candidate step, not per mesh.

The rules are those of the per-mesh host loop they replace, in the same order within a
step (admit at phase 0, step, failures, lookup and stop, candidates), so the fates are the
same; see docs/basins.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..._core import engine as _engine
from ..._core.engine import OK
from ..._systems.capabilities import stepper as seam_stepper

#: the code of a cell claimed by two fates (grid.py's _SHARED)
_SHARED = -1


@dataclasses.dataclass(frozen=True)
class Plan:
    """The static rules of the program (hashable: one compilation per plan and shape)."""

    r: int
    step: int
    start: int
    phases: int
    n_keep: int
    disc: int
    max_m: int
    n_att: int
    n_bas: int
    topo: tuple | None  # (ny, nx) of a basin grid whose interior cells are claimed here


class Work(NamedTuple):
    """The carried state: the working set, the fates so far, the fate grid."""

    y: jax.Array  # (W, d)
    slot: jax.Array  # (W,) queue index, −1 free
    meshes: jax.Array  # (W,) steps run
    last_try: jax.Array
    first_try: jax.Array
    run_f: jax.Array
    run_n: jax.Array
    hist: jax.Array  # (H, W, d): the ring buffer, step-major (one contiguous write a step)
    hist_c: jax.Array  # (H, W, 3)
    hist_i: jax.Array  # (H, W)
    calls: jax.Array  # steps of the working set so far (its phase: calls mod r)
    nxt: jax.Array  # the next queue index to enter
    fate: jax.Array  # (N,) padded (to few compiled shapes)
    used: jax.Array  # (N,) padded
    codes: tuple  # (keys | None, values): the basin cells' codes
    gfate: jax.Array  # (G,) the fate of every basin-grid point so far (topo), else (1,)
    shared: jax.Array  # cells that became shared here
    done: jax.Array  # states finished so far
    cand: jax.Array  # (W,) the candidates at the step the loop stopped at
    cells: jax.Array  # (W,) their basin-grid cells (−1 outside)


class Queue(NamedTuple):
    """What the program reads and never writes."""

    ics: jax.Array  # (Q, d) initial states of queue indices lo … lo + Q − 1
    quick: jax.Array  # (Q,) bool
    gidx: jax.Array  # (N,) basin-grid point of every queue index (topo), else (1,)
    lo: jax.Array  # the first queue index held
    hi: jax.Array  # one past the last (the rows of ``ics`` beyond are padding)
    total: jax.Array  # queue indices in all (N)
    mode: jax.Array  # 0: the brute force; 1: only step the working set (cell mapping's images)
    acodes: tuple  # (keys | None, values): the attractor cells' codes
    cell_of: jax.Array  # (G,) the basin cell of each basin-grid point (topo), else (1,)
    g_lo: jax.Array
    g_h: jax.Array
    g_n: jax.Array
    a_lo: jax.Array
    a_h: jax.Array
    a_n: jax.Array


def index(y, lo, h, n):
    """Flat cell index of states (…, d) (the first coordinate fastest), −1 outside or non-
    finite: `_Grid.index` on the device, the same arithmetic."""
    flat = jnp.zeros(y.shape[:-1], jnp.int64)
    ok = jnp.ones(y.shape[:-1], bool)
    stride = jnp.asarray(1, jnp.int64)
    for k in range(y.shape[-1]):
        f = jnp.floor((y[..., k] - lo[k]) / h[k] + 0.5)
        ok = ok & jnp.isfinite(f) & (f >= 0) & (f < n[k])
        flat = flat + jnp.where(ok, f, 0).astype(jnp.int64) * stride
        stride = stride * n[k].astype(jnp.int64)
    return jnp.where(ok, flat, -1)


def lookup(store, flat):
    """Codes at flat indices (−1: none, reads 0) of a dense (None, values) or sparse
    (sorted keys, values) store."""
    keys, vals = store
    ok = flat >= 0
    if keys is None:
        return jnp.where(ok, vals[jnp.where(ok, flat, 0)], 0)
    pos = jnp.searchsorted(keys, flat)
    posc = jnp.minimum(pos, keys.shape[0] - 1)
    hit = ok & (keys[posc] == flat)
    return jnp.where(hit, vals[posc], 0)


def _gather(x, ax):
    """The whole working set's ``x`` (slot order) from every device's part."""
    return x if ax is None else lax.all_gather(x, ax, tiled=True)


def _total(x, ax):
    s = jnp.sum(x)
    return s if ax is None else lax.psum(s, ax)


def _record(plan: Plan, w: Work, q: Queue, idx, fa, ua, n):
    """Write the fates ``fa`` and steps ``ua`` of queue indices ``idx`` (N: none), lists of
    the whole working set in slot order (so every device writes the same), claim the
    interior basin cells around their grid points; ``n`` of them finished."""
    N = w.fate.shape[0]
    fate = w.fate.at[idx].set(fa.astype(w.fate.dtype), mode="drop")
    used = w.used.at[idx].set(ua.astype(w.used.dtype), mode="drop")
    w = w._replace(fate=fate, used=used, done=w.done + n)
    if plan.topo is not None:
        g = jnp.where(idx < N, q.gidx[jnp.clip(idx, 0, N - 1)], -1)
        w = _claim_around(plan, w, q, g, fa)
    return w


def _finish(plan: Plan, w: Work, q: Queue, mask, f, ax=None):
    """Slots ``mask`` end with fates ``f``: recorded (`_record`), the slots freed."""
    N = w.fate.shape[0]
    idx = _gather(jnp.where(mask, w.slot, N), ax)
    fa = _gather(f.astype(w.fate.dtype), ax)
    ua = _gather((w.meshes // plan.step).astype(w.used.dtype), ax)
    w = _record(plan, w, q, idx, fa, ua, _total(mask, ax))
    return w._replace(slot=jnp.where(mask, -1, w.slot))


#: the claims run on compacted lists of this many finished grid points (one after another
#: when more finished at one step)
_FEW = 128


def _claim_around(plan: Plan, w: Work, q: Queue, g, f):
    """`Runner.finished` on the device: record fates ``f`` of basin-grid points ``g``
    (−1: none), then claim as basin cells those of them and of their four neighbours whose
    fate is known and equal to every neighbour's. The basin cells of distinct grid points
    are distinct, so the claims of one call never conflict with each other. The finished
    grid points are compacted and claimed ``_FEW`` at a time, by one loop (none at a step
    where none finished): one copy of the claims in the program, whatever their number.
    A claim is idempotent (a cell claimed again by its own fate keeps its code; one shared
    already is not counted again), so claiming in parts gives the codes and the count of
    new shared cells of one list."""
    assert plan.topo is not None  # claims run on a basin grid only
    ny, nx = plan.topo
    G = ny * nx
    gfate = w.gfate.at[jnp.where(g >= 0, g, G)].set(f.astype(w.gfate.dtype), mode="drop")
    B = g.shape[0]
    K = min(_FEW, B)
    n = jnp.sum(g >= 0)
    order = jnp.nonzero(g >= 0, size=B, fill_value=0)[0]

    def part(i, c):
        vals, dsh = c
        j = i * K + jnp.arange(K)
        gi = jnp.where(j < n, g[order[jnp.minimum(j, B - 1)]], -1)
        flat, new, d = _claim_list(plan, gfate, vals, q, gi, w.shared.dtype)
        vals = vals.at[jnp.where(flat >= 0, flat, vals.shape[0])].set(new, mode="drop")
        return vals, dsh + d

    vals, dsh = lax.fori_loop(0, (n + K - 1) // K, part,
                              (w.codes[1], jnp.zeros((), w.shared.dtype)))
    return w._replace(gfate=gfate, codes=(w.codes[0], vals), shared=w.shared + dsh)


def _claim_list(plan: Plan, gfate, vals, q: Queue, g, count_dtype):
    """The claims around grid points ``g`` (−1: none), with their fates already in
    ``gfate``: (code indices, −1 none; new codes; cells newly shared)."""
    assert plan.topo is not None  # claims run on a basin grid only
    ny, nx = plan.topo
    j, i = g // nx, g % nx

    def nb(dj, di):
        jj, ii = j + dj, i + di
        inside = (g >= 0) & (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx)
        return jnp.where(inside, jj * nx + ii, -1)

    c = jnp.sort(jnp.concatenate([g, nb(0, 1), nb(0, -1), nb(1, 0), nb(-1, 0)]))
    rep = (c >= 0) & (c != jnp.concatenate([jnp.full(1, -2, c.dtype), c[:-1]]))  # once each
    cc = jnp.where(rep, c, 0)
    fc = gfate[cc]
    ok = rep & (fc >= 0)
    cj, ci = cc // nx, cc % nx
    for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        jj, ii = cj + dj, ci + di
        inside = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx)
        nbf = gfate[jnp.where(inside, jj * nx + ii, 0)]
        ok = ok & (~inside | (nbf == fc))
    flat = jnp.where(ok, q.cell_of[cc], -1)
    ok = ok & (flat >= 0)
    cur = vals[jnp.where(ok, flat, 0)]
    cur_fate = jnp.where(cur > 0, (cur - 1) // 2, -1)
    cur_att = (cur > 0) & (cur % 2 == 1)
    conflict = (cur == _SHARED) | ((cur > 0) & (cur_fate != fc))
    new = jnp.where(cur_att, 1 + 2 * fc, 2 + 2 * fc)
    new = jnp.where(conflict, _SHARED, new).astype(vals.dtype)
    dsh = jnp.sum(ok & conflict & (cur != _SHARED)).astype(count_dtype)
    return jnp.where(ok, flat, -1).astype(jnp.int64), new, dsh


def _before(frees, ax):
    """The free slots of the devices before this one, from every device's count ``frees``
    (D,): admission runs in slot order across the devices."""
    if ax is None:
        return jnp.zeros((), frees.dtype)
    return jnp.sum(jnp.where(jnp.arange(frees.shape[0]) < lax.axis_index(ax), frees, 0))


def _admit(plan: Plan, w: Work, q: Queue, before, may=True):
    """Fill the free slots from the queue in slot order across the devices (``before``:
    the free slots of the devices before this one), if ``may``."""
    free = w.slot < 0
    qi = w.nxt + before + jnp.cumsum(free) - 1
    take = may & free & (qi < q.hi)
    rel = jnp.clip(qi - q.lo, 0, q.ics.shape[0] - 1)
    H = plan.n_keep
    first = jnp.where(q.quick[rel], H, max(H, plan.disc))
    w = w._replace(
        slot=jnp.where(take, qi, w.slot),
        y=jnp.where(take[:, None], q.ics[rel], w.y),
        meshes=jnp.where(take, 0, w.meshes), last_try=jnp.where(take, 0, w.last_try),
        run_f=jnp.where(take, -9, w.run_f), run_n=jnp.where(take, 0, w.run_n),
        first_try=jnp.where(take, first, w.first_try))
    return w


def _taken(w, q, n_free, may):
    """Queue states entering when ``n_free`` slots are free in all."""
    return jnp.where(may, jnp.clip(q.hi - w.nxt, 0, n_free), 0)


def _one_step(plan: Plan, stepper, w: Work, q: Queue, ax=None, n_steps=1):
    """One step of the working set, its lookup and stop rules at a section step, the
    candidates; then (unless there are candidates) the refill for the next step. One
    collective per step with several devices: the finished slots and three counts of
    every device, from which each writes the same records and takes the same decisions.
    Returns (w, whether to go on: no candidates and an active slot). ``n_steps`` (traced,
    the stepping mode's whole budget; else 1): steps in one engine call."""
    H = plan.n_keep
    N = w.fate.shape[0]
    act = w.slot >= 0
    cyc = w.calls % plan.r
    hpos = w.calls % H
    hist = lax.dynamic_update_index_in_dim(w.hist, w.y, hpos, axis=0)
    prep, step = stepper
    y1, st, c1, i1 = step(prep, jnp.where(act[:, None], w.y, 0.0), plan.start + cyc, n_steps)
    hist_c = lax.dynamic_update_index_in_dim(w.hist_c, c1.astype(w.hist_c.dtype), hpos, axis=0)
    hist_i = lax.dynamic_update_index_in_dim(w.hist_i, i1.astype(w.hist_i.dtype), hpos, axis=0)
    w = w._replace(hist=hist, hist_c=hist_c, hist_i=hist_i, calls=w.calls + n_steps,
                   y=jnp.where(act[:, None], y1, 0.0), meshes=w.meshes + act * n_steps)
    failed = act & (st != OK)  # finished as diverged
    # the section: lookup, consecutive hits, stop
    cyc = w.calls % plan.r
    on = cyc % plan.step == 0
    ph = (cyc // plan.step) % plan.phases
    act = act & ~failed
    cells = index(w.y, q.g_lo, q.g_h, q.g_n)
    size = jnp.prod(q.g_n.astype(jnp.int64))
    inside = act & (cells >= 0)
    code = jnp.where(inside, lookup(w.codes, jnp.where(inside, ph * size + cells, -1)), 0)
    acell = index(w.y, q.a_lo, q.a_h, q.a_n)
    asize = jnp.prod(q.a_n.astype(jnp.int64))
    ain = act & (acell >= 0)
    acode = jnp.where(ain, lookup(q.acodes, jnp.where(ain, ph * asize + acell, -1)), 0)
    code = jnp.where(acode != 0, acode, code)
    known = code > 0
    f_now = jnp.where(known, (code - 1) // 2, -9)
    is_att = known & (code % 2 == 1)
    same = known & (f_now == w.run_f)
    run_n = jnp.where(same, w.run_n + 1, jnp.where(known, 1, 0))
    w = w._replace(run_n=jnp.where(on, run_n, w.run_n),
                   run_f=jnp.where(on, jnp.where(known, f_now, -9), w.run_f))
    need = jnp.where(is_att, plan.n_att, plan.n_bas)
    look = q.mode == 0
    stop = look & on & act & known & (w.run_n >= need)
    fin = failed | stop
    slot = jnp.where(fin, -1, w.slot)
    # candidates: a whole window unstopped since the last try, or out of meshes
    act = slot >= 0
    wait = jnp.where(w.nxt < q.total, plan.disc, max(H, plan.disc // 4))
    over = act & (w.meshes >= plan.max_m)
    cand = look & on & ((act & (w.meshes >= w.first_try)
                  & ((w.last_try == 0) | (w.meshes - w.last_try >= wait))) | over)
    # the one exchange: (queue index, fate, steps) of the finished slots, and the counts
    mine = jnp.stack([jnp.where(fin, w.slot, N), jnp.where(failed, -1, f_now).astype(w.slot.dtype),
                      (w.meshes // plan.step).astype(w.slot.dtype)], 1)
    counts = jnp.stack([jnp.sum(cand), jnp.sum(act), jnp.sum(~act)]).astype(w.slot.dtype)
    rows = jnp.concatenate([mine, counts[None]])
    every = rows[None] if ax is None else lax.all_gather(rows, ax)  # (D, W/D + 1, 3)
    lists = every[:, :-1].reshape(-1, 3)
    n_cand, n_act, n_free = (jnp.sum(every[:, -1, k]) for k in range(3))
    w = _record(plan, w, q, lists[:, 0], lists[:, 1], lists[:, 2], jnp.sum(lists[:, 0] < N))
    w = w._replace(slot=slot, cand=cand, cells=jnp.where(on, cells, -1))
    # the refill for the next step, at phase 0 and only when the host has nothing to see
    may = (n_cand == 0) & (w.calls % plan.r == 0)
    w = _admit(plan, w, q, _before(every[:, -1, 2], ax), may)
    taken = _taken(w, q, n_free, may)
    w = w._replace(nxt=w.nxt + taken)
    return w, (n_cand == 0) & (n_act + taken > 0)


def _admit_now(plan: Plan, w: Work, q: Queue, ax=None):
    """The refill at the start of a call (after the host's verdicts), at phase 0."""
    n = jnp.sum(w.slot < 0)
    frees = n[None] if ax is None else lax.all_gather(n, ax)
    may = w.calls % plan.r == 0
    w = _admit(plan, w, q, _before(frees, ax), may)
    return w._replace(nxt=w.nxt + _taken(w, q, jnp.sum(frees), may))


#: the fields of `Work` with one entry per slot (split over the devices); the others are
#: replicated
_PER_SLOT = ("y", "slot", "meshes", "last_try", "first_try", "run_f", "run_n", "hist", "hist_c",
             "hist_i", "cand", "cells")


def _local_advance(plan: Plan, sys, w: Work, q: Queue, budget, verdict, ax=None):
    last_try, mask, f = verdict  # the host's verdicts on the last call's candidates
    w = _finish(plan, w._replace(last_try=last_try), q, mask, f, ax)
    w = _admit_now(plan, w, q, ax)
    w = w._replace(cand=jnp.zeros_like(w.cand))
    go = _total(w.slot >= 0, ax) > 0
    stepper = seam_stepper(sys)  # its tables made once, before the loop

    def cond(c):
        w, n, go = c
        return (n < budget) & go

    # the stepping mode (cell mapping's images): the whole budget in one engine call
    n_steps = jnp.where(q.mode == 1, budget, 1).astype(budget.dtype)

    def body(c):
        w, n, _ = c
        w, go = _one_step(plan, stepper, w, q, ax, n_steps)
        return w, n + n_steps, go

    w, n, _ = lax.while_loop(cond, body, (w, jnp.zeros((), budget.dtype), go))
    return w, n


def split_over(W: int) -> int:
    """The devices the working set of W slots is split over: all of `devices` when they
    divide W (one device otherwise, or inside a caller's shard_map)."""
    D = len(_engine.devices())
    return D if D > 1 and W % D == 0 and not _engine.inside_manual_mesh() else 1


def _mesh(W):
    """The mesh the program runs on: the devices it is split over — or, where several
    devices exist but the working set is not split, the first alone (inside a shard_map,
    so that the engine does not split the batch again within the loop); None with one
    device or inside a caller's shard_map."""
    from jax.sharding import Mesh

    if len(_engine.devices()) == 1 or _engine.inside_manual_mesh():
        return None
    return Mesh(np.array(_engine.devices()[:split_over(W)]), ("batch",))


def _work_specs(w: Work):
    from jax.sharding import PartitionSpec as P

    # a Work of partition specs in place of arrays (the pytree of specs shard_map takes)
    spec = cast(Any, w)._replace(**{k: (P("batch") if k in _PER_SLOT else P()) for k in w._fields})
    spec = spec._replace(hist=P(None, "batch"), hist_c=P(None, "batch"), hist_i=P(None, "batch"))
    return spec._replace(codes=tuple(None if c is None else P() for c in w.codes))


def _put_one(x, sharding):
    """``x`` placed with ``sharding`` (None: the default device), from the host's copy: a
    transfer, never a program to compile (moving a device array between placements, or
    ``jnp.asarray`` of a host array, compiles a small program for every new shape, and a
    cold call makes dozens of them). Copied, never aliased: the host changes its arrays."""
    if isinstance(x, jax.Array):
        if sharding is None or x.sharding.is_equivalent_to(sharding, x.ndim):
            return x
        if not x.weak_type:  # a weak type stays as it is (numpy has none)
            x = np.asarray(x)
    return jax.device_put(x, sharding, may_alias=False)


def _put(tree, mesh, spec):
    from jax.sharding import NamedSharding

    if mesh is None:
        return jax.tree_util.tree_map(lambda x: _put_one(x, None), tree)
    return jax.tree_util.tree_map(lambda x, s: _put_one(x, NamedSharding(mesh, s)), tree, spec)


def put_work(w: Work) -> Work:
    """The working set placed as `advance` returns it (its slots split over the devices),
    so that every call finds the same placement (a new one would compile again)."""
    mesh = _mesh(w.slot.shape[0])
    return _put(w, mesh, None if mesh is None else _work_specs(w))


def _put_all(tree, W: int, *axes):
    from jax.sharding import PartitionSpec as P

    mesh = _mesh(W)
    return _put(tree, mesh,
                None if mesh is None else jax.tree_util.tree_map(lambda _: P(*axes), tree))


def put_shared(tree, W: int):
    """Host-made arrays read by every device (the queue, a code store), replicated."""
    return _put_all(tree, W)


def put_slots(tree, W: int):
    """Host-made arrays with one entry per slot, split like the working set's."""
    return _put_all(tree, W, "batch")


def _spmd(fn, w: Work, shared, slots):
    """``fn(w, shared, slots, ax)`` on every device's share of the slots (ax = the mesh
    axis), or on the whole working set with one device (ax = None). Returns (w, extra)."""
    mesh = _mesh(w.slot.shape[0])
    if mesh is None:
        return fn(w, shared, slots, None)
    from jax.sharding import PartitionSpec as P

    wspec = _work_specs(w)
    rep = jax.tree_util.tree_map(lambda _: P(), shared)
    per = jax.tree_util.tree_map(lambda _: P("batch"), slots)
    f = jax.shard_map(lambda w, sh, sl: fn(w, sh, sl, "batch"), mesh=mesh,
                      in_specs=(wspec, rep, per), out_specs=(wspec, P()), check_vma=False)
    return f(w, shared, slots)


@eqx.filter_jit
def advance(plan: Plan, sys, w: Work, q: Queue, budget, verdict):
    """The host's ``verdict`` on the last call's candidates applied — (new ``last_try`` of
    every slot, the slots finished, their fates) — then up to ``budget`` steps of the
    working set: stops early at a step with candidates (``w.cand``) or when no slot is
    active and the queue (this part of it) is used up. Returns (w, steps run). With
    several devices every device runs the loop on its share of the slots (the engine's
    batch split as in `engine.sharded`); the fates, the fate grid and the loop's decisions
    are the same on all of them, and equal to the one-device run."""
    dyn, static = eqx.partition(sys, eqx.is_array)

    def fn(w, sh, verdict, ax):
        dyn, q, b = sh
        return _local_advance(plan, eqx.combine(dyn, static), w, q, b, verdict, ax)

    return _spmd(fn, w, (dyn, q, budget), verdict)


@eqx.filter_jit
def window(w: Work, pick, H):
    """The candidates' windows: the states at steps calls − H + 1 … calls (the last is the
    current state), contact fractions and impacts averaged over the ring buffer."""
    pos = (w.calls - H + 1 + jnp.arange(H - 1)) % H
    pts = jnp.concatenate([jnp.swapaxes(w.hist[:, pick][pos], 0, 1), w.y[pick][:, None]], axis=1)
    return pts, w.hist_c[:, pick].mean(axis=0), w.hist_i[:, pick].mean(axis=0)
