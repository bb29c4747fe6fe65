"""Cell mapping: the grid's cells mapped one section step, periodic groups by pointer
doubling, boundary cells redone by brute force.
"""

from __future__ import annotations

import math

import numpy as np

from ..._core.engine import OK
from .grid import DIVERGED_FATE, UNRESOLVED_FATE, _Grid
from .runner import Runner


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


def _cell_map(runner: Runner, xs, vs, cell_steps):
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
    cfate: np.ndarray = np.zeros((nv + 1) * (nx + 1), np.int64)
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
    """Images of states over ``step`` steps, in the runner's device program."""
    return runner.map_states(states, k0, step)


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
