"""A generic periodically forced ODE, analysed with the same tools as the gear model.

``gj.ForcedSystem(field, period, args)`` wraps a JAX vector field ``field(t, y, args)``
whose explicit time dependence has period ``period``. Its map is the stroboscopic map over
one forcing period (the analogue of the gear's micro map, with r = 1). Optional switching
functions ``switches = (g_1, g_2, …)``, each ``g(t, y, args) -> scalar``, mark surfaces
where the field is not smooth: the integrator stops at every sign change of a g (located by
a root finder), and restarts there, so no step crosses a kink. The state dimension is
inferred from the field (its output shape on probe states, `jax.eval_shape`); ``dim=``
overrides it and is checked against the field.

For a smooth field, ``steps_per_period=N`` replaces the adaptive solver (Dopri8, rtol
1e-10) by N fixed steps of Dopri8 per period (diffrax's tableau in a plain loop): much
cheaper for large batches (basins),
with an accuracy stated in docs/basins.md. It is refused together with ``switches`` (a
fixed step would cross a kink).
"""

from __future__ import annotations

from typing import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax import lax

from .._core.engine import EVENT_OVERFLOW, NONFINITE, OK
from .base import Setter
from .capabilities import AbstractObservable, AbstractRefinable

__all__ = ["ForcedSystem"]

# An event is stepped over by one fixed high-order step from te − ν to te + ν, ν = _NUDGE·P:
# the adaptive solve stops short of the switching surface, so none of its stages samples
# the field's other side (whose Jacobian differs); see docs/stability.md.
_NUDGE = 1e-9


#: the state lengths tried when the dimension is inferred from the field
_PROBE_DIMS = range(1, 17)


def _probe(field, args, d):
    """The shape of ``field(t, y, args)`` for a state y of length d (abstract evaluation:
    nothing is computed), or the exception it raised."""
    f = jnp.result_type(float)
    try:
        out = jax.eval_shape(lambda t, y: field(t, y, args), jax.ShapeDtypeStruct((), f),
                             jax.ShapeDtypeStruct((d,), f))
        return tuple(getattr(out, "shape", ()))
    except Exception as e:  # noqa: BLE001 (a field that refuses this length)
        return e


def _field_dim(field, args, dim):
    """The state dimension of ``field``: ``dim`` checked against the field's output, or,
    for ``dim=None``, inferred: the length n of dy/dt for a state of length 2 where a state
    of length n gives dy/dt of length n (2 and 3 both do: None, a field of any length);
    failing that, the state lengths 1–16 whose dy/dt has the state's shape (one: that
    length; several: None; none: refused)."""
    if dim is not None:
        if isinstance(dim, bool) or not isinstance(dim, (int, float, np.integer)) \
                or int(dim) != dim or dim < 1:
            raise ValueError(f"dim must be None (inferred from the field) or an integer >= 1, "
                             f"got {dim!r}")
        got = _probe(field, args, int(dim))
        if got != (int(dim),):
            what = (f"raises {type(got).__name__}: {str(got)[:120]}" if isinstance(got, Exception)
                    else f"returns dy/dt of shape {got}")
            raise ValueError(f"dim={int(dim)} does not fit the field: for a state y of shape "
                             f"({int(dim)},) field(t, y, args) {what}; give the field's state "
                             "dimension, or leave dim out to infer it")
        return int(dim)
    got = _probe(field, args, 2)  # the common case first: two probes
    if got == (2,):
        return None if _probe(field, args, 3) == (3,) else 2
    if isinstance(got, tuple) and len(got) == 1 and got[0] >= 1 \
            and _probe(field, args, got[0]) == got:
        return got[0]  # a state of length 2 gives dy/dt of length n, and n gives n
    fits, seen = [], {}
    for d in _PROBE_DIMS:
        seen[d] = _probe(field, args, d)
        if seen[d] == (d,):
            fits.append(d)
    if len(fits) == 1:
        return fits[0]
    if fits:  # a field that maps states of any length (elementwise): any dimension
        return None
    shapes = sorted({g for g in seen.values() if not isinstance(g, Exception)})
    two = seen[2]
    two = f"raised {type(two).__name__}: {str(two)[:120]}" if isinstance(two, Exception) \
        else f"returned shape {two}"
    raise ValueError(
        "field: the state dimension cannot be inferred: for no state length d from "
        f"{_PROBE_DIMS[0]} to {_PROBE_DIMS[-1]} does field(t, y (d,), args) return dy/dt of "
        f"shape (d,) (shapes returned: {shapes}; for d = 2 it {two}); give dim= (the state "
        "dimension)")


class ForcedSystem(AbstractObservable, AbstractRefinable):
    """A periodically forced ODE y' = field(t, y, args), forcing period ``period``.

    **Fields:**
    - ``field``: a JAX function ``(t, y, args) -> dy/dt`` (static).
    - ``period``: the forcing period (a JAX leaf; its unit is the unit of ``t``).
    - ``args``: a PyTree of parameters passed to ``field`` (JAX leaves: vmap-able).
    - ``switches``: a tuple of functions ``(t, y, args) -> scalar`` whose zero sets are where
      the field is non-smooth (static; empty for a smooth field).
    - ``rtol``, ``atol``: tolerances of the adaptive solver (Dopri8 with a PID controller).
    - ``max_steps``: steps per period; ``max_events``: switch crossings per period;
      ``bound``: a state with a component above this in size is flagged diverged.
    - ``steps_per_period``: ``None`` (default, adaptive) or N fixed Dopri8 steps per
      period (smooth fields only).
    - ``name``: for reports.
    - ``dim``: the state dimension. By default it is inferred from the field: the state
      lengths d (1 to 16) for which ``field(t, y (d,), args)`` returns dy/dt of shape (d,)
      (`jax.eval_shape`, nothing is computed); one such d is the dimension, several (a
      field that maps any length, as an elementwise one) leave it ``None`` (any, taken
      from the states), none is refused (give ``dim=``). A ``dim`` given overrides the
      inference and is checked against the field.

    Its parameters (for bifurcation diagrams, sweeps, tracking, continuation) are the keys
    of ``args`` when it is a dict.

    Exponents of a ForcedSystem are per unit ``t`` (or per period on request).

    Capabilities: `gj.AbstractObservable` (the observable is y[0]; a subclass overrides
    ``observable``) and `gj.AbstractRefinable` (sub-periods: amplitudes and contact
    statistics are sampled within a period). A subclass that adds `gj.AbstractClearances`
    (``clearances`` and ``contact_side``) gets contact statistics sampled the same way.
    """

    field: Callable = eqx.field(static=True)
    period: jax.Array
    args: object
    switches: tuple = eqx.field(static=True, default=())
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=20_000)
    max_events: int = eqx.field(static=True, default=64)
    bound: float = eqx.field(static=True, default=1e8)
    name: str = eqx.field(static=True, default="forced system")
    steps_per_period: int | None = eqx.field(static=True, default=None)
    dim: int | None = eqx.field(static=True, default=None)

    def __init__(self, field, period, args=None, *, switches=(), rtol=1e-10, atol=1e-12,
                 max_steps=20_000, max_events=64, bound=1e8, name="forced system",
                 steps_per_period=None, dim=None):
        if not callable(field):
            raise TypeError("field must be a function (t, y, args) -> dy/dt, got "
                            f"{type(field).__name__}")
        try:
            p = float(period)
        except (TypeError, jax.errors.ConcretizationTypeError):
            p = None
        if p is not None and not (p > 0 and p < float("inf")):
            raise ValueError(f"period must be a positive finite number, got {period!r}")
        switches = tuple(switches) if switches is not None else ()
        for g in switches:
            if not callable(g):
                raise TypeError("switches must be functions (t, y, args) -> scalar")
        if not (rtol > 0 and atol > 0):
            raise ValueError(f"rtol and atol must be > 0, got {rtol!r}, {atol!r}")
        self.field = field
        self.period = jnp.asarray(period, dtype=jnp.result_type(float))
        self.args = args
        self.switches = switches
        self.rtol, self.atol = float(rtol), float(atol)
        self.max_steps, self.max_events = int(max_steps), int(max_events)
        self.bound = float(bound)
        self.name = str(name)
        if steps_per_period is not None:
            if (isinstance(steps_per_period, bool) or int(steps_per_period) != steps_per_period
                    or steps_per_period < 1):
                raise ValueError("steps_per_period must be None (adaptive) or an integer >= 1, "
                                 f"got {steps_per_period!r}")
            if switches:
                raise ValueError("steps_per_period (fixed steps) needs a smooth field: a fixed "
                                 f"step would cross the {len(switches)} switching surface(s); "
                                 "drop switches or use the adaptive default (None)")
            steps_per_period = int(steps_per_period)
        self.steps_per_period = steps_per_period
        self.dim = _field_dim(field, args, dim)

    @property
    def step_time(self):
        """One forcing period, in the unit of t."""
        return self.period

    @property
    def step_name(self) -> str:
        return "period"

    def step(self, y, k):
        """The period map: one forcing period from period index k."""
        return _period_map(self, y, k)

    def describe(self) -> dict:
        out = {"system": "forced", "name": self.name, "time_unit": "t", "r": 1}
        if self.dim is not None:
            out.update(state_dim=self.dim, state_names=list(self.state_names),
                       state_units=list(self.state_units))
        return out

    # capabilities: the observable y[0] (a subclass overrides `observable`), sampled
    # within a period through `refined` (the field is explicit in t)
    @property
    def observable_name(self) -> str:
        return self.state_names[0] if self.dim else "y[0]"

    def observable(self, y):
        return y[0]

    def refined(self, spm: int) -> ForcedSystem:
        """This system with period/spm as its step (the field is explicit in t), each
        sub-period taking ceil(steps_per_period / spm) fixed steps where steps are fixed
        (a step no longer than the period map's)."""
        sub = self if self.steps_per_period is None else \
            with_steps(self, -(-self.steps_per_period // int(spm)))
        return eqx.tree_at(lambda s: s.period, sub, self.period / spm)

    def default_state(self):
        if self.dim is None:
            raise ValueError("a ForcedSystem without dim has no default state: give y0")
        return super().default_state()

    # parameters: the keys of the args dict
    def parameter_names(self) -> list[str]:
        return list(self.args) if isinstance(self.args, dict) else []

    def check_parameter(self, name):
        if not isinstance(self.args, dict) or name not in self.args:
            raise ValueError(f"param {name!r}: a ForcedSystem's parameter must be a key of its "
                             f"args dict; got keys {self.parameter_names()}")

    def parameter(self, name: str) -> float:
        self.check_parameter(name)
        assert isinstance(self.args, dict)  # (check_parameter refuses anything else)
        return float(self.args[name])

    def with_parameter(self, name: str, value) -> ForcedSystem:
        self.check_parameter(name)
        return eqx.tree_at(lambda s: s.args[name], self, jnp.asarray(float(value)))

    def parameter_setter(self, name: str):
        self.check_parameter(name)
        return self, Setter(("args", name)), self.parameter(name)

    @property
    def r(self) -> int:
        """The combination period of a generic system is 1: one map step per period."""
        return 1


def _local(system, origin):
    """The vector field and its args, in the time since ``origin`` where one is given: the
    solver's t (and the events' root finding in it) then stays within one period, whatever
    the period index, so that its absolute tolerances mean the same at t = 1e3 as at 0."""
    if origin is None:
        return diffrax.ODETerm(system.field), system.args
    f = system.field
    return diffrax.ODETerm(lambda s, y, a: f(a[0] + s, y, a[1])), (origin, system.args)


def _solve(system, t0, t1, y0, event=None, origin=None):
    term, args = _local(system, origin)
    return diffrax.diffeqsolve(
        term, diffrax.Dopri8(), t0=t0, t1=t1, dt0=None, y0=y0,
        args=args,
        stepsize_controller=diffrax.PIDController(rtol=system.rtol, atol=system.atol),
        saveat=diffrax.SaveAt(t1=True), max_steps=system.max_steps, throw=False,
        adjoint=diffrax.ForwardMode(), event=event)


def _fixed_period(system, y, t0, N=None):
    """N fixed steps of Dopri8 (diffrax's tableau) over one period: a plain loop, without
    the step-size and output machinery of an adaptive solve, which dominates the cost of a
    cheap field under vmap (about 50x). ``N``: the system's ``steps_per_period``, or a
    traced count (one compiled program for every N: the automatic choice's search)."""
    tab = diffrax.Dopri8.tableau
    N = system.steps_per_period if N is None else N
    h = system.period / N
    c = [float(ci) for ci in tab.c]
    a = [[float(x) for x in row] for row in tab.a_lower]
    b = [float(x) for x in tab.b_sol]
    f = system.field

    def step(i, yy):
        t = t0 + i * h
        ks = [f(t, yy, system.args)]
        for ci, row in zip(c, a):
            inc = sum((aj * kj for aj, kj in zip(row, ks) if aj != 0.0), jnp.zeros_like(yy))
            ks.append(f(t + ci * h, yy + h * inc, system.args))
        return yy + h * sum((bj * kj for bj, kj in zip(b, ks) if bj != 0.0), jnp.zeros_like(yy))

    return lax.fori_loop(0, N, step, y)


def _period_map(system: ForcedSystem, y, k):
    """One period [kP, (k+1)P] from state y (one trajectory): returns (y_next, status)."""
    t0 = k * system.period
    t1 = t0 + system.period
    if system.steps_per_period is not None:
        return _fixed_period(system, y, t0), OK
    if not system.switches:
        sol = _solve(system, t0, t1, y)
        y1 = sol.ys[0]
        ok = sol.result == diffrax.RESULTS.successful
        return y1, jnp.where(ok, OK, NONFINITE)

    # with switches: in the time since t0 (the root finder's tolerances are absolute in t)
    origin, t1 = t0, system.period
    conds = tuple((lambda g: (lambda t, y, args, **kw: g(args[0] + t, y, args[1])))(g)
                  for g in system.switches)
    event = diffrax.Event(conds, root_finder=optx.Newton(rtol=1e-12, atol=1e-14))

    def cond(st):
        t, yy, n, bad = st
        return (t < t1) & (n < system.max_events) & ~bad

    def body(st):
        t, yy, n, bad = st
        sol = _solve(system, t, t1, yy, event, origin)
        te = sol.ts[0]
        ye = sol.ys[0]
        hit = sol.result == diffrax.RESULTS.event_occurred
        # The field is continuous across a switching surface, so the state after the event
        # does not depend on the event time to first order: the event time carries no
        # tangent (zero in value; ill-conditioned at grazing if kept). The state is then
        # recomputed by a second solve that stops ν short of the surface, so that no stage
        # of the adaptive solver samples the other side (the tangent would see the wrong
        # Jacobian), and one fixed high-order step of 2ν crosses it.
        te = lax.stop_gradient(te)
        nud = system.period * _NUDGE
        ta = jnp.maximum(jnp.where(hit, te - nud, te), t)
        ye = jnp.where(hit, _solve(system, t, jnp.maximum(ta, t + 1e-300), yy,
                                          origin=origin).ys[0], ye)
        te = ta
        bad = bad | ~((sol.result == diffrax.RESULTS.successful)
                      | (sol.result == diffrax.RESULTS.event_occurred))
        tn = jnp.minimum(te + 2 * nud, t1)
        term, args = _local(system, origin)
        ys = diffrax.diffeqsolve(
            term, diffrax.Dopri8(), t0=te, t1=tn, dt0=tn - te, y0=ye,
            args=args, stepsize_controller=diffrax.ConstantStepSize(),
            saveat=diffrax.SaveAt(t1=True), max_steps=2, throw=False,
            adjoint=diffrax.ForwardMode()).ys[0]
        t_new = jnp.where(hit, tn, t1)
        y_new = jnp.where(hit, ys, ye)
        return t_new, y_new, n + hit.astype(n.dtype), bad

    t, y1, n, bad = lax.while_loop(cond, body, (jnp.zeros_like(t0), y, jnp.asarray(0),
                                                jnp.asarray(False)))
    status = jnp.where(bad, NONFINITE, jnp.where(t < t1, EVENT_OVERFLOW, OK))
    return y1, status


# ---------------------------------------------------------------------------------------
# The automatic fixed step
# ---------------------------------------------------------------------------------------
#: the step counts tried, each twice the last
_AUTO_FIRST, _AUTO_LAST = 8, 2048


@eqx.filter_jit
def _fixed_maps(system, y, t0, N):
    """The period map of states y (B, d) from t0 with N and with 2N fixed steps (N traced)."""
    one = jax.vmap(lambda yy: (_fixed_period(system, yy, t0, N),
                               _fixed_period(system, yy, t0, 2 * N)))
    return one(y)


@eqx.filter_jit
def _adaptive_maps(system, y, t0):
    return jax.vmap(lambda yy: _period_map(system, yy, jnp.zeros((), int))[0])(y)


def with_steps(system, N):
    """The system with ``steps_per_period = N`` (a static field: a new instance)."""
    import dataclasses

    return dataclasses.replace(system, steps_per_period=int(N))


def auto_fixed_step(system, states, tol: float | None = 1e-9, periods: int = 4,
                    sample: int = 64):
    """The fastest accurate integrator for a batch analysis of a `ForcedSystem`: for a
    smooth field without ``steps_per_period``, the smallest N (8, 16, …, 2048) of fixed
    Dopri8 steps per period whose period map differs from that of 2N steps by at most
    ``tol`` · max(1, |y|) (step doubling: the difference estimates N's error, which falls
    as N⁻⁸) on up to ``sample`` of the ``states`` and their images over ``periods``
    periods; then checked against the adaptive solver (rtol 1e-10) on a few of them.

    Returns (system, note): the system with ``steps_per_period = N`` and a note saying so,
    or the system unchanged and a note why — switches given (a fixed step would cross a
    kink), ``steps_per_period`` set already, ``tol`` None (off), or the target not met
    (the adaptive solver is kept, never a step count that misses the target). Any other
    system comes back unchanged with note None."""
    if not isinstance(system, ForcedSystem):
        return system, None
    if tol is None:
        return system, "adaptive (automatic fixed step off: step_tol=None)"
    if system.steps_per_period is not None:
        return system, (f"fixed, {system.steps_per_period} Dopri8 steps per period (the "
                        "system's own)")
    if system.switches:
        return system, (f"adaptive (Dopri8, rtol {system.rtol:g}, events): {len(system.switches)} "
                        "switching surface(s), which a fixed step would cross")
    given = np.asarray(states, float).reshape(-1, np.shape(states)[-1])
    given = given[np.all(np.isfinite(given), axis=1)]
    if not len(given):
        return system, "adaptive (no finite state to choose a fixed step from)"
    pick = np.random.default_rng(0).choice(len(given), min(sample, len(given)), replace=False)
    y = jnp.asarray(given[np.sort(pick)])
    t0 = jnp.zeros((), y.dtype)
    N, worst = _AUTO_FIRST, np.inf
    while N <= _AUTO_LAST:
        yy, worst = y, 0.0
        for j in range(periods):
            a, b = _fixed_maps(system, yy, t0 + j * system.period, jnp.asarray(N))
            a, b = np.asarray(a), np.asarray(b)
            ok = np.all(np.isfinite(a), 1) & np.all(np.isfinite(b), 1) & \
                (np.max(np.abs(b), 1) < system.bound)
            if np.any(ok):
                err = np.max(np.abs(a[ok] - b[ok]), 1) / np.maximum(1.0, np.max(np.abs(b[ok]), 1))
                worst = max(worst, float(err.max()))
            yy = jnp.asarray(np.where(ok[:, None], b, np.asarray(yy)))  # type: ignore[assignment]
        if worst <= tol:
            break
        N *= 2
    if N > _AUTO_LAST:
        return system, (f"adaptive (Dopri8, rtol {system.rtol:g}): no fixed step count up to "
                        f"{_AUTO_LAST} per period met step_tol {tol:g} (the difference of "
                        f"{_AUTO_LAST // 2} and {_AUTO_LAST} steps was {worst:.2g})")
    fixed = with_steps(system, N)
    # the adaptive solver as an independent check, on a few states
    few = y[:8]
    ref = np.asarray(_adaptive_maps(system, few, t0))
    got = np.asarray(_fixed_maps(fixed, few, t0, jnp.asarray(N))[0])
    ok = np.all(np.isfinite(ref), 1) & np.all(np.isfinite(got), 1)
    dev = float(np.max(np.abs(ref[ok] - got[ok]) / np.maximum(1.0, np.abs(ref[ok])))) if ok.any() \
        else 0.0
    if dev > max(100 * tol, 1e3 * system.rtol):
        return system, (f"adaptive (Dopri8, rtol {system.rtol:g}): {N} fixed steps per period "
                        f"passed step doubling but differ from the adaptive solver by {dev:.2g}")
    return fixed, (f"fixed, {N} Dopri8 steps per period (chosen automatically: step doubling "
                   f"{worst:.2g} <= step_tol {tol:g} on {len(y)} states over {periods} periods; "
                   f"{dev:.2g} from the adaptive solver)")
