"""The fate grid: cells of the state space (any dimension) and the codes claimed in them
(attractor cells, basin cells, shared cells), dense or sparse.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

DIVERGED_FATE, UNRESOLVED_FATE = -1, -2


_UNKNOWN, _SHARED = 0, -1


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
