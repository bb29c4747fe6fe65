"""Non-stationary runs: a run-up (or run-down) at a finite rate, and a load step (MODEL.md §7).

With a time-varying mesh frequency the mesh phase is φ(τ) = ∫ Ω dτ; stiffness, static error
and force harmonics are functions of φ, mesh k is φ ∈ [2πk, 2π(k+1)) and its pitch error δ_k
follows. `run_up` integrates the equation of motion with φ as the independent variable —
state (x̄, x̄', τ), d/dφ = (1/Ω(τ)) d/dτ — so every mesh is exactly one interval of φ with
its own δ_k. Within a mesh every contact change is located, as the engine locates its kinks:
each region (forward contact, lost contact, back-side contact) has a linear, smooth equation,
which an adaptive Dopri8 (diffrax's stages, an error-controlled step at ``rtol``/``atol``)
integrates; every accepted step is searched for the first contact change on its dense output
(`contact_kink`), and a step with one is taken again, from the same state, up to it. So no step
crosses a kink and the error is that of a smooth equation at the tolerance, whatever the step
sequence (tests: against the engine at a constant speed, 1e-11 over 100 meshes at the
default tolerances and at ``rtol=1e-9``; mesh by mesh against scipy's DOP853 with events
at a varying speed). The inertial term of the nominal angular acceleration is neglected
(MODEL.md §7). That integrator is the gear's (`gearjax/_core/phase.py`): `run_up` takes any
system with the capability `gj.AbstractVariableSpeed` (`GearSystem` declares it) and refuses
another, naming it. `load_step` keeps the speed constant and changes a parameter (the mean
load by default) at the start of a step: it needs only the core contract (a named parameter),
and `gj.AbstractDenseOutput` or `gj.AbstractRefinable` for samples within a step (the gear:
the exact engine's dense trajectory).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np

from .._core import validate as _validate
from .._core.phase import harm1 as _harm1  # noqa: F401  (benchmarks/runup.py)
from .._systems.base import as_system, with_parameter
from .._systems.capabilities import (
    AbstractClearances,
    AbstractObservable,
    AbstractVariableSpeed,
    check_dense,
    dense,
    observe,
    require,
)

__all__ = ["run_up", "load_step"]


def _si_scale(system):
    """ω_n [rad/s] of a `gj.GearPair` (its speeds and times are SI), else None."""
    from .._core.gearpair import GearPair

    return float(system.omega_n) if isinstance(system, GearPair) else None


def _values(fn, t):
    """fn at the times t (1-d): one vectorised call where fn broadcasts, else point by point."""
    import jax.numpy as jnp

    try:
        v = np.asarray(fn(jnp.asarray(t)), float)
    except Exception:  # a profile written for scalars only
        v = None
    if v is None or v.shape != t.shape:
        v = np.asarray([float(fn(ti)) for ti in t])
    return v


def _meshes(omega0, rate, profile, duration):
    """(number of meshes, τ at the end): the meshes the phase covers until the end."""
    if profile is None:
        T = duration
        phi = omega0 * T + 0.5 * rate * T * T
    else:
        tau = np.linspace(0.0, duration, 20001)
        om = _values(profile, tau)
        if not np.all(np.isfinite(om)) or np.any(om <= 0):
            raise ValueError("profile must give a finite, positive mesh frequency over the whole "
                             "duration (a speed that reverses sign or stops is not a run-up)")
        phi = float(np.trapezoid(om, tau))
        T = duration
    return max(1, int(math.floor(phi / (2 * math.pi)))), T


def _speed_profile(omega, rate, profile, duration, wn):
    """(the speed function of the system's time, the start speed, meshes, duration) of a
    linear ramp (``omega``, ``rate``) or a ``profile`` over ``duration``, in the system's
    units (SI for a GearPair: ``wn`` = ω_n converts)."""
    conv = (lambda w: w / wn) if wn else (lambda w: w)
    if profile is None:
        try:
            w0, w1 = (float(_validate.finite_array(f"omega[{i}]", omega[i], ndim=0))
                      for i in range(2))
        except (TypeError, IndexError):
            raise ValueError(f"omega must be (start, stop), got {omega!r}") from None
        if isinstance(rate, bool) or rate is None or not isinstance(rate, (int, float)) \
                or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"rate must be a positive number (the speed's rate of change; the "
                             f"direction follows omega), got {rate!r}")
        if w0 <= 0 or w1 <= 0 or w0 == w1:
            raise ValueError(f"omega must be two different positive mesh frequencies, got "
                             f"{omega!r}")
        O0, O1 = conv(w0), conv(w1)
        rt = float(rate) / wn ** 2 if wn else float(rate)
        rt = rt if O1 > O0 else -rt

        def omega_fn(tau):
            return O0 + rt * tau
        n, T = _meshes(O0, rt, None, (O1 - O0) / rt)
        return omega_fn, O0, n, T
    if not callable(profile):
        raise ValueError(f"profile must be a function of time giving the mesh frequency, got "
                         f"{profile!r}")
    dur = _validate.positive("duration", duration, "time units")

    def profiled(tau):
        return conv(profile(tau / wn if wn else tau))
    n, T = _meshes(None, None, profiled, dur * wn if wn else dur)
    return profiled, float(profiled(0.0)), n, T


def run_up(system, omega=(1.5, 2.2), rate=None, *, profile=None, duration=None, y0=None,
           spm: int = 16, rtol: float = 1e-10, atol: float = 1e-12, n_transient: int = 300):
    """A run-up (or run-down) through the mesh frequency at a finite rate.

    **Arguments:**
    - ``system``: a `gj.Model` (``omega`` in Ω = ω_m/ω_n, ``rate`` dΩ/dτ), a `gj.GearPair`
      (``omega`` in rad/s of the mesh frequency, ``rate`` in rad/s²), or any system with the
      capability `gj.AbstractVariableSpeed` (its own speed and time units); another is
      refused with a TypeError naming the capability.
    - ``omega=(start, stop)`` and ``rate`` (> 0; the sign follows stop − start): a linear
      ramp; or ``profile``: a JAX-traceable function of the time (τ for a Model, s for a
      GearPair) giving the mesh frequency, with its ``duration``.
    - ``y0``: the state at the start (default: the motion settled at the start speed,
      ``n_transient`` steps of the system from its default state: for a gear, the engine
      from the static deflection + 1).
    - ``spm``: samples per mesh; ``rtol``/``atol``: the integrator's tolerances (Dopri8 on
      each contact region's smooth equation; every contact change is located, so the error
      follows them: 1e-11 per 100 meshes against the engine at the defaults).

    **Returns:** an ``xarray.Dataset`` over (mesh, sample): the states by their names (``x``,
    ``v`` for a gear) and the time (``tau``; and ``t`` in s for a pair); per mesh ``Omega``
    (the speed at the mesh start), ``amplitude`` (half the peak-to-peak of the observable,
    x̄, over the mesh), ``x_max``, ``x_min`` (its extremes), ``contact_loss`` and
    ``back_contact`` (fractions of the mesh's samples), ``impacts`` (entries into back-side
    contact, counted from the located switches: each once, whatever ``spm``); attrs
    ``jumps`` (the Ω where the amplitude over windows of the combination cycle jumps:
    `gj.sweep`'s rule) and the run's settings.
    """
    import jax.numpy as jnp

    from .._analyses.common import result_attrs

    sys = require(as_system(system), AbstractVariableSpeed, "run_up")
    wn = _si_scale(system)
    spm = _validate.count("spm", spm, 2)
    omega_fn, O0, n, T = _speed_profile(omega, rate, profile, duration, wn)
    if y0 is None:
        s0 = sys.with_speed(O0)
        y, _ = s0.block(jnp.asarray(s0.default_state()), 0, int(n_transient))
        y0, k0 = np.asarray(y).reshape(-1), int(n_transient)
    else:
        y0, k0 = np.asarray(sys.check_state(y0, allow_batch=False)), 0
    states, times, sides, imp = sys.speed_run(omega_fn, n, y0, k0, spm, rtol, atol)
    ds = _speed_dataset(sys, wn, omega_fn, states, times, sides, imp, k0)
    ds.attrs.update(result_attrs(
        "run_up", system, jumps=ds.attrs.pop("jumps"), window_meshes=ds.attrs.pop("window_meshes"),
        duration_tau=float(T), rate=float(rate) if rate is not None else float("nan"),
        rtol=float(rtol), atol=float(atol),
        integrator="Dopri8 in the mesh phase, each contact change located (a step never "
                   "crosses one)"))
    return ds


def _dataset(model, wn, omega_fn, ys, u, imp, k0):
    """The run-up's Dataset of a gear model from the phase integrator's samples (mesh,
    sample, 3), u at them and the back-side entries per mesh (benchmarks/runup.py)."""
    sides = np.where(u < -1, 2, np.where(np.abs(u) < 1, 1, 0))[..., None]
    return _speed_dataset(as_system(model), wn, omega_fn, ys[..., :2], ys[..., 2], sides,
                          np.asarray(imp)[:, None], k0)


def _jumps(x, Om, W):
    """The speeds where the amplitude over windows of W meshes jumps (`gj.sweep`'s rule)."""
    n = len(x)
    win = np.array([0.5 * (x[i:i + W].max() - x[i:i + W].min()) for i in range(0, n - W + 1, W)])
    wom = Om[W // 2::W][:len(win)]
    jumps = []
    if len(win) >= 4:
        d = np.abs(np.diff(win))
        thr = max(10 * np.median(d), 0.25 * np.ptp(win), 1e-9)
        big = np.nonzero(d > thr)[0]
        # a jump spread over neighbouring windows is one jump: the largest step of each run
        runs = np.split(big, np.nonzero(np.diff(big) > 1)[0] + 1) if len(big) else []
        jumps = [float(0.5 * (wom[i] + wom[i + 1])) for i in (g[np.argmax(d[g])] for g in runs)]
    return jumps


def _contact_vars(sys, sides, imp):
    """Per mesh, for each clearance: the fractions of the samples free and on its last
    side, and its entries into an impact side (``contact_loss``, ``back_contact`` and
    ``impacts`` for one clearance; prefixed by the clearance's name for several)."""
    cl = sys.clearances if isinstance(sys, AbstractClearances) else ()
    out: dict = {}
    for c, clr in enumerate(cl[:sides.shape[-1]]):
        pre = "" if len(cl) == 1 else f"{clr.name}_"
        out[pre + "contact_loss"] = (("mesh",), (sides[..., c] == 1).mean(1))
        out[pre + "back_contact"] = (("mesh",), (sides[..., c] == 2).mean(1))
        out[pre + "impacts"] = (("mesh",), np.asarray(imp)[:, c].astype(np.int32))
    return out


def _speed_dataset(sys, wn, omega_fn, states, times, sides, imp, k0):
    """The run-up's Dataset from the samples (mesh, sample, d), their times, the
    clearances' columns at them and the entries per mesh; attrs ``jumps`` and
    ``window_meshes``."""
    import xarray as xr

    n, spm = states.shape[:2]
    x = np.asarray(observe(sys, states))
    Om = _values(omega_fn, times[:, 0])
    W = max(int(sys.r), 8)
    dims = ("mesh", "sample")
    data: dict = {name: (dims, states[..., i]) for i, name in enumerate(sys.state_names)}
    data.update({sys.time_unit: (dims, times), "Omega": (("mesh",), Om),
                 "amplitude": (("mesh",), 0.5 * (x.max(1) - x.min(1))),
                 "x_max": (("mesh",), x.max(1)), "x_min": (("mesh",), x.min(1)),
                 **_contact_vars(sys, sides, imp)})
    if wn:
        data["t"] = (dims, times / wn)
        data["omega_m"] = (("mesh",), Om * wn)
    ds = xr.Dataset(data, coords={"mesh": k0 + np.arange(n), "sample": np.arange(spm)})
    ds.attrs.update(jumps=json.dumps(_jumps(x, Om, W)), window_meshes=W)
    return ds


def _value_after(value_after, legacy):
    """``value_after``, or the deprecated keyword ``Fm_after`` (a DeprecationWarning)."""
    if set(legacy) - {"Fm_after"}:
        raise TypeError(f"load_step got unexpected keyword arguments {sorted(legacy)}")
    if "Fm_after" in legacy:
        if value_after is not None:
            raise ValueError("give value_after or the deprecated Fm_after, not both")
        warnings.warn("load_step: Fm_after= is deprecated; the value is the second argument "
                      "(value_after), the parameter param= ('Fm' by default)",
                      DeprecationWarning, stacklevel=3)
        value_after = legacy["Fm_after"]
    if value_after is None:
        raise ValueError("load_step needs value_after: the parameter's value after the step")
    return float(_validate.finite_array("value_after", value_after, ndim=0))


def load_step(system, value_after=None, *, param: str = "Fm", at_mesh: int = 100,
              n_meshes: int = 400, y0=None, n_transient: int = 300, spm: int = 16,
              **legacy):
    """A sudden change of a parameter at constant speed: ``param`` (default ``"Fm"``, the
    mean load, in the system's own units: F̄_m for a Model, N for a GearPair) becomes
    ``value_after`` at the start of step (mesh) ``at_mesh``, counted from the settled
    start (``n_transient`` steps from the system's default state, or from ``y0``).

    Any system: the parameter by the core contract's naming (`gj.parameter_names`), the
    states by its step map; ``spm`` samples within a step need `gj.AbstractDenseOutput` (a
    gear: the exact engine's dense trajectory) or `gj.AbstractRefinable` (a
    `gj.ForcedSystem`), ``spm=1`` (the steps' starts) nothing more.

    **Returns** an ``xarray.Dataset`` over (mesh, sample): ``state`` (…, dim) and, for a
    system with an observable (`gj.AbstractObservable`), ``x`` (for a gear the DTE, units
    of b) and per mesh ``amplitude`` (half its peak-to-peak); per mesh the parameter's
    value (named ``param``, in the prepared system's units: F̄_m nondimensional for a
    gear). ``Fm_after=`` (the old keyword) still works, with a DeprecationWarning."""
    import jax.numpy as jnp
    import xarray as xr

    from .._analyses.common import result_attrs

    F1 = _value_after(value_after, legacy)
    at_mesh = _validate.count("at_mesh", at_mesh, 0)
    n_meshes = _validate.count("n_meshes", n_meshes, at_mesh + 1)
    spm = _validate.count("spm", spm, 1)
    sys0, sys1 = as_system(system), as_system(with_parameter(system, param, F1))
    check_dense(sys0, spm, "load_step")
    k0 = 0
    if y0 is None:
        y, _ = sys0.block(jnp.asarray(sys0.default_state()), 0, int(n_transient))
        y0, k0 = np.asarray(y).reshape(-1), int(n_transient)
    y = jnp.asarray(sys0.check_state(y0, allow_batch=False))
    parts = []
    for s, k, n in ((sys0, k0, at_mesh), (sys1, k0 + at_mesh, n_meshes - at_mesh)):
        if n == 0:
            continue
        parts.append((np.asarray(dense(s, y, k, n, spm, "load_step")),
                      np.full(n, s.parameter(param))))
        y = jnp.asarray(s.block(y, k, n)[0]).reshape(-1)
    states = np.concatenate([p[0] for p in parts])
    data = {"state": (("mesh", "sample", "dim"), states),
            param: (("mesh",), np.concatenate([p[1] for p in parts]))}
    if isinstance(sys0, AbstractObservable):
        x = np.asarray(observe(sys0, states))
        data.update(x=(("mesh", "sample"), x), amplitude=(("mesh",), 0.5 * np.ptp(x, 1)))
    ds = xr.Dataset(data, coords={"mesh": k0 + np.arange(len(states)), "sample": np.arange(spm),
                                  "dim": list(sys0.state_names)})
    ds.attrs.update(result_attrs("load_step", system, at_mesh=int(at_mesh), param=param,
                                 value_after=F1, **{f"{param}_after": F1},
                                 si=int(_si_scale(system) is not None)))
    return ds
