"""The attractor catalogue: confirmed attractors, matched by their section points.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from typing import Any

import numpy as np


def _hausdorff(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return max(d.min(axis=1).max(), d.min(axis=0).max())


class Catalogue:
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
            d = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
                 for k, v in e.items()}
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
    cells: set[tuple] = set()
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
    out: dict[str, Any] = {}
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
