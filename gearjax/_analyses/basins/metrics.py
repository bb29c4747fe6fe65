"""Basin metrics on a label image: basin entropy and the uncertainty exponent.
"""

from __future__ import annotations

import math

import numpy as np

from ..._core import validate as _validate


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
    tiles: np.ndarray = b[:ny, :nx].reshape(ny // box, box, nx // box, box).transpose(0, 2, 1, 3)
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
    fs = []
    for k in ks:
        unc = ((b[K + k:ny - K + k, K:nx - K] != c) | (b[K - k:ny - K - k, K:nx - K] != c) |
               (b[K:ny - K, K + k:nx - K + k] != c) | (b[K:ny - K, K - k:nx - K - k] != c))
        fs.append(unc.mean())
    f = np.asarray(fs)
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
