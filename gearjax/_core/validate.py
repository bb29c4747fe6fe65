"""Checks at the edge: refuse what makes no physical sense, naming field, value and range.

Values that are JAX tracers (inside ``jit``/``vmap``/``grad``) are not checked: they have
no concrete value, and the checks already ran when the object was first built.
"""

from __future__ import annotations

import math

import jax
import numpy as np


def is_traced(x) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def _fmt(value) -> str:
    arr = np.asarray(value)
    if arr.ndim == 0:
        return repr(arr.item())
    if arr.size <= 8:
        return np.array2string(arr, precision=6, separator=", ")
    return f"array of shape {arr.shape}"


def finite_array(name: str, value, *, ndim: int | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array after checking it holds real numbers (numpy
    scalars and arrays included; strings, booleans and None refused, though numpy would
    convert them) and is finite."""
    if not is_traced(value):
        kind = np.asarray(value).dtype.kind if not isinstance(value, (str, bytes)) else "U"
        if kind not in "iuf":
            raise ValueError(f"{name} must be a real number or array of reals, got {value!r}"
                             f" ({type(value).__name__})")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number or array of reals, got {value!r}") from exc
    if ndim is not None and arr.ndim != ndim:
        what = "a scalar" if ndim == 0 else f"a {ndim}-d array"
        raise ValueError(f"{name} must be {what}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or infinity), got {_fmt(arr)}")
    return arr


def positive(name: str, value, unit: str = "") -> float:
    v = float(finite_array(name, value, ndim=0))
    if not v > 0:
        raise ValueError(f"{name} must be > 0{(' ' + unit) if unit else ''}, got {v!r}")
    return v


def nonnegative(name: str, value) -> float:
    v = float(finite_array(name, value, ndim=0))
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return v


def teeth(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            value = int(value)
        else:
            raise ValueError(f"{name} (number of teeth) must be a positive integer, got {value!r}")
    if value < 1:
        raise ValueError(f"{name} (number of teeth) must be a positive integer >= 1, got {value!r}")
    return int(value)


def per_tooth(name: str, value, n_teeth: int, teeth_field: str) -> np.ndarray:
    arr = finite_array(name, value)
    if arr.ndim == 0:
        arr = np.full(n_teeth, float(arr))
    if arr.ndim != 1 or arr.shape[0] != n_teeth:
        raise ValueError(
            f"{name} must have one entry per tooth ({teeth_field} = {n_teeth}), "
            f"got shape {arr.shape}"
        )
    return arr


def harmonics(amp_name: str, amp, phase_name: str, phase, *, nonneg: bool = True):
    a = np.atleast_1d(finite_array(amp_name, amp))
    p = np.atleast_1d(finite_array(phase_name, phase)) if phase is not None else np.zeros_like(a)
    if a.ndim != 1:
        raise ValueError(f"{amp_name} must be a 1-d sequence of harmonic amplitudes, got shape "
                         f"{a.shape}")
    if p.shape != a.shape:
        raise ValueError(
            f"{phase_name} must have one phase per harmonic ({len(a)} in {amp_name}), got {len(p)}"
        )
    if nonneg and np.any(a < 0):
        i = int(np.argmax(a < 0))
        raise ValueError(
            f"{amp_name}[{i}] must be >= 0 (put a sign change in {phase_name} as +pi), got {a[i]!r}"
        )
    return a, p


def stiffness_positive(kappa: np.ndarray, phi: np.ndarray, name: str = "stiffness_harmonics"):
    """Refuse harmonics that make the mesh stiffness 1 + sum kappa_n cos(n s + phi_n) reach <= 0."""
    if kappa.size == 0:
        return
    s = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
    n = np.arange(1, kappa.size + 1)
    k = 1.0 + np.sum(kappa[:, None] * np.cos(n[:, None] * s[None, :] + phi[:, None]), axis=0)
    kmin = float(k.min())
    if kmin <= 0:
        raise ValueError(
            f"{name} = {_fmt(kappa)} make the mesh stiffness negative: min k/k0 = {kmin:.4g}; "
            "allowed: harmonics with 1 + sum kappa_n cos(n w t + phi_n) > 0 for all t "
            "(a single harmonic needs kappa_1 < 1)"
        )


def count(name, value, minimum):
    """An integer count >= minimum (bools refused), or a ValueError naming the field."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
