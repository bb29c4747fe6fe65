"""Pitch-deviation patterns, composite mesh errors and the combination period (MODEL.md §3).

Patterns are plain functions returning one value per tooth, in whatever length unit the
amplitude is given in (metres for a ``GearPair``, units of b for a ``Model``).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from . import validate as v

__all__ = ["sinusoid", "grouped", "random", "damaged_tooth", "zero", "from_grade",
           "grade_statistics"]


def zero(Z: int) -> np.ndarray:
    """No pitch deviation: ``Z`` zeros."""
    return np.zeros(v.teeth("Z", Z))


def sinusoid(Z: int, amplitude: float, harmonic: int = 1, phase: float = 0.0) -> np.ndarray:
    """``amplitude * sin(2π harmonic i / Z + phase)`` for teeth i = 0..Z-1.

    ``harmonic = 1`` is the one-per-revolution error of an eccentric wheel.
    """
    Z = v.teeth("Z", Z)
    a = float(v.finite_array("amplitude", amplitude, ndim=0))
    if isinstance(harmonic, bool) or int(harmonic) != harmonic or harmonic < 0:
        raise ValueError(f"harmonic must be an integer >= 0, got {harmonic!r}")
    ph = float(v.finite_array("phase", phase, ndim=0))
    i = np.arange(Z)
    return a * np.sin(2 * np.pi * int(harmonic) * i / Z + ph)


def grouped(Z: int, pattern) -> np.ndarray:
    """A pattern of P values repeated around the wheel; P must divide ``Z``.

    For example a wheel cut with a P-tooth indexing fault. The pinion with pattern
    length P and the gear with G give a combination period lcm(P, G) generically.
    """
    Z = v.teeth("Z", Z)
    p = v.finite_array("pattern", pattern, ndim=1)
    P = p.shape[0]
    if P < 1 or Z % P != 0:
        raise ValueError(
            f"pattern length must divide the teeth count Z = {Z} so the pattern closes "
            f"around the wheel, got length {P}"
        )
    return np.tile(p, Z // P)


def random(Z: int, rms: float, seed: int = 0, zero_mean: bool = True) -> np.ndarray:
    """Seeded Gaussian deviations with root-mean-square ``rms`` (zero mean by default)."""
    Z = v.teeth("Z", Z)
    rms = v.nonnegative("rms", rms)
    x = np.random.default_rng(seed).standard_normal(Z)
    if zero_mean and Z > 1:
        x = x - x.mean()
    s = np.sqrt(np.mean(x**2))
    return x * (rms / s) if s > 0 else np.zeros(Z)


def damaged_tooth(Z: int, tooth: int, depth: float) -> np.ndarray:
    """All teeth perfect except ``tooth`` (0-based), deviated by ``depth``."""
    Z = v.teeth("Z", Z)
    if isinstance(tooth, bool) or int(tooth) != tooth or not 0 <= tooth < Z:
        raise ValueError(f"tooth must be an integer in [0, {Z - 1}] (Z = {Z}), got {tooth!r}")
    out = np.zeros(Z)
    out[int(tooth)] = float(v.finite_array("depth", depth, ndim=0))
    return out


def mesh_errors(delta_p, delta_g, n: int, start: int = 0):
    """Composite pitch errors δ_k = δ_p[k mod Z_p] − δ_g[k mod Z_g] for k = start..start+n-1."""
    from . import validate as _validate

    n = _validate.count("n", n, 0)
    dp = jnp.asarray(delta_p)
    dg = jnp.asarray(delta_g)
    k = jnp.arange(start, start + n)
    return dp[k % dp.shape[0]] - dg[k % dg.shape[0]]


def combination_period(delta_p, delta_g, rtol: float = 1e-9, atol: float = 0.0) -> int:
    """The combination period r: smallest r >= 1 with δ_{k+r} = δ_k for all k (MODEL.md §3).

    Two errors are equal when they differ by at most ``atol + rtol * max|δ|``. r divides
    lcm(Z_p, Z_g); zero deviations give r = 1.
    """
    dp = v.finite_array("delta_p", delta_p, ndim=1)
    dg = v.finite_array("delta_g", delta_g, ndim=1)
    if dp.size == 0 or dg.size == 0:
        raise ValueError("delta_p and delta_g must have one entry per tooth (non-empty)")
    L = math.lcm(dp.size, dg.size)
    k = np.arange(L)
    d = dp[k % dp.size] - dg[k % dg.size]
    tol = atol + rtol * float(np.max(np.abs(d), initial=0.0))
    for r in sorted(q for q in range(1, L + 1) if L % q == 0):
        if np.all(np.abs(np.roll(d, -r) - d) <= tol):
            return r
    return L  # unreachable: r = L always works


def from_grade(geometry, grade: int, gear: int = 0, seed: int = 0, share: float = 0.7):
    """Per-tooth deviations [m, along the line of action] of one manufactured gear of a
    `gj.GearGeometry` within the ISO 1328-1:2013 tolerances of class ``grade``: see
    `gearjax._core.geometry.pitch_from_grade` for the assumed distribution."""
    from .geometry import pitch_from_grade

    return pitch_from_grade(geometry, grade, gear, seed, share)


def grade_statistics(geometry, grade: int, n_sets: int = 100, seed: int = 0,
                     resolution: float = 0.0, share: float = 0.7) -> dict:
    """Statistics over ``n_sets`` manufactured gear sets of one accuracy class: pinion and
    wheel deviations drawn by `from_grade` (set j uses seeds 2j and 2j+1), and for each set
    its combination period r at a measurement ``resolution`` [m] (two composite errors closer
    than it count as equal, `combination_period`'s ``atol``), the largest single-pitch
    deviation and the total cumulative deviation of each gear [m, along the line of action]
    and the RMS of the composite per-mesh error δ_k [m].

    With every tooth deviating independently r = lcm(z₁, z₂) for every set at zero
    resolution: a class changes the size of the deviations, not the pattern's period. The
    effective r at a resolution shrinks as the class gets finer (the seed's "tighter
    tolerances reduce r"): once the wheel's deviations lie within the resolution, the
    pattern repeats after z₁ meshes. **Returns** a dict of numpy arrays over the sets ("r",
    "f_p" (n_sets, 2), "F_p" (n_sets, 2), "rms") and the class's tolerances ("f_pT",
    "F_pT", each (2,), along the line of action)."""
    n_sets = v.count("n_sets", n_sets, 1)
    res = v.nonnegative("resolution", resolution)
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    from .geometry import pitch_tolerances

    cos = math.cos(geometry.alpha)
    tol = [pitch_tolerances(geometry, grade, gear) for gear in (0, 1)]
    r = np.zeros(n_sets, dtype=np.int64)
    f_p = np.zeros((n_sets, 2))
    F_p = np.zeros((n_sets, 2))
    rms = np.zeros(n_sets)
    for j in range(n_sets):
        sets = [from_grade(geometry, grade, gear, 2 * (int(seed) + j) + gear, share)
                for gear in (0, 1)]
        for gear, e in enumerate(sets):
            f_p[j, gear] = np.max(np.abs(np.diff(np.concatenate([e, e[:1]]))))
            F_p[j, gear] = np.ptp(e)
        L = math.lcm(*geometry.teeth)
        rms[j] = float(np.sqrt(np.mean(np.asarray(mesh_errors(sets[0], sets[1], L)) ** 2)))
        r[j] = combination_period(sets[0], sets[1], rtol=0.0, atol=res)
    return {"r": r, "f_p": f_p, "F_p": F_p, "rms": rms,
            "f_pT": np.array([t["f_pT"] * cos for t in tol]),
            "F_pT": np.array([t["F_pT"] * cos for t in tol])}
