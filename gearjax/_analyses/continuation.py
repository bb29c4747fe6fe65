"""Pseudo-arclength continuation of periodic orbits of the section map (MODEL.md §6).

A branch is a curve of solutions u = (y, p) of G(y, p) = P^n(y; p) − y = 0, with P the
section map (the macro map of r meshes for a gear model, the period map of a
`gj.ForcedSystem`) and p one parameter. From a point u and the unit tangent t of the
branch (the null vector of the d × (d+1) Jacobian [G_y | G_p]), a predictor u + Δs t is
corrected by Newton's method on [G(u); tᵀ(u − u_pred)] = 0. Jacobians are forward-mode
(`jax.jacfwd`) through the exact engine, kinks included; a corrector that fails is
retried with half the step. The Floquet multipliers of every point are the eigenvalues of
the monodromy M = G_y + I.

Events are sign changes of test functions between consecutive points, located by
bisection along the arclength to ``event_tol`` in the parameter (a grazing: in the
arclength, so in the state too):

- ``fold`` (limit point): the tangent's parameter component t_p (``branch-point`` where
  [G_y | G_p] loses rank there: branches cross, e.g. at a period doubling seen in the
  doubled map);
- ``period-doubling``: Π (μ_i + 1) (a multiplier through −1);
- ``neimark-sacker``: Π_{i<j} (μ_i μ_j − 1) for a complex pair (never, for the damped 2-d
  gear pair: det M = exp(−2ζ n T) < 1);
- ``grazing``: a change of the impacts per period of one clearance (a new contact loss or
  impact; the event names the clearance: ``"mesh"`` for a gear pair, e.g. ``"bearing_p"``
  for a bearing of the rotor–bearing pair).

A branch that comes back to its first point with the same tangent direction (a closed
branch, an isola) ends there after one lap, ``stop_reason = "closed branch"``, its last
point the first one again and each event reported once.
"""

from __future__ import annotations

import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core import engine as _engine
from .._systems.base import AbstractSystem, as_system, common_solver, with_parameter
from .._systems.base import parameter_setter as _setter
from .._systems.capabilities import AbstractClearances, contact_block, contact_columns, swing

__all__ = ["continue_orbit", "switch_branch"]


def _solver(base, param, p0, stop, substeps):
    """The one solver for the whole branch (the system family's choice; None for systems
    without one): for a gear model, substeps for the more demanding end (the smallest Ω
    when Ω is the parameter), so one compilation serves the branch."""
    ends = [base]
    try:
        ends.append(with_parameter(base, param, float(stop)))
    except ValueError:  # the stop value itself is not a valid system: the start decides
        pass
    return common_solver(ends, _engine.Solver(substeps=substeps) if substeps else None)


@eqx.filter_jit
def _evaluate(base, setter, solver, steps, u):
    """G(u), [G_y | G_p], status, and the contact fractions (3C,) and impacts (C,) of each
    clearance over the period: one compilation serves the corrector and the statistics."""
    d = u.shape[0] - 1

    def G(u):
        sys = as_system(setter(base, u[d]), solver)
        if isinstance(sys, AbstractClearances):  # impacts per clearance, not their sum
            y1, st, fr, impacts = sys.contact_block(u[:d][None], jnp.asarray(0), steps)
            contact = fr.reshape(fr.shape[:1] + (-1,))
        else:
            y1, st, contact, impacts = contact_block(sys, u[:d][None], jnp.asarray(0), steps)
            impacts = impacts[:, None]
        g = y1[0] - u[:d]
        return g, (g, st[0], contact[0], impacts[0])

    J, (g, st, contact, impacts) = jax.jacfwd(G, has_aux=True)(u)
    return g, J, st, contact, impacts


def _residual_and_jacobian(base, setter, solver, steps, u):
    g, J, st, _, _ = _evaluate(base, setter, solver, steps, u)
    return g, J, st


def _stats(base, setter, solver, steps, u):
    _, _, _, contact, impacts = _evaluate(base, setter, solver, steps, u)
    return contact, impacts


def _null(J):
    """Unit null vector of the d × (d+1) Jacobian."""
    _, _, Vt = np.linalg.svd(J)
    return Vt[-1]


def _tests(J, t):
    d = J.shape[0]
    mu = np.linalg.eigvals(J[:, :d] + np.eye(d))
    pd = float(np.real(np.prod(mu + 1.0)))
    # Neimark–Sacker: |μ|² − 1 over the complex pairs; undefined (None) without a pair, so
    # a pair forming from two real multipliers inside the circle is not an event
    pairs = mu[np.imag(mu) > 1e-12]
    ns = float(np.prod(np.abs(pairs) ** 2 - 1.0)) if pairs.size else None
    return mu, {"fold": float(t[-1]), "period-doubling": pd, "neimark-sacker": ns}


def continue_orbit(system, orbit, param: str, stop: float, *, ds: float = 0.01,
                   ds_min: float = 1e-6, ds_max: float = 0.05, max_points: int = 500,
                   tol: float = 1e-10, max_newton: int = 8, event_tol: float = 1e-8,
                   substeps: int | None = None, progress: bool = False, _start=None):
    """Continue the periodic orbit ``orbit`` (a `gj.PeriodicOrbit`, or a state (d,)
    already on the orbit) of ``system`` in ``param`` until ``stop`` (or ``max_points``
    points, or a corrector failure at ``ds_min``, or the return of a closed branch to its
    first point: one lap, ``stop_reason = "closed branch"``, the last point a copy of the
    first).

    ``param``: a nondimensional name for a `gj.Model` (``Omega``, ``zeta``, ``Fm``,
    ``kappa1``, ``e1``, …) — a `gj.GearPair` is continued as its nondimensional model — or
    a key of a `gj.ForcedSystem`'s args. The section map is n iterations of the macro map
    (n = ``orbit.n``), the orbit's point at step ``orbit.start = 0``.

    **Returns:** an `xarray.Dataset` along dimension ``point``: ``param``, the section state
    ``y`` (point, dim), the multipliers ``multiplier_abs``/``multiplier_re``/``multiplier_im``
    (point, dim), ``stable``, the tangent's parameter component, for gear models the contact
    fractions and impacts per period; attrs ``events`` (JSON list: type, parameter, state,
    multipliers), ``stop_reason``, the settings.
    """
    base, setter, p0 = _setter(system, param)
    y0, n = _orbit_state(orbit)
    _check_steps(ds, ds_min, ds_max, tol, event_tol)
    if _start is None and float(stop) == p0:
        raise ValueError(f"stop = {stop} equals the starting value of {param}")
    solver = _solver(base, param, p0, stop, substeps)
    base, setter, solver = _traced_base(system, param, base, setter, solver)
    sys0 = as_system(base, solver)
    steps = n * sys0.r
    names = (tuple(c.name for c in sys0.clearances) if isinstance(sys0, AbstractClearances)
             else ())
    corr = _Corrector(base, setter, solver, steps, y0.shape[0], tol, max_newton,
                      gear=contact_columns(sys0) if names else None, names=names)
    direction = 1.0 if float(stop) > p0 else -1.0
    u, J, t, direction = _first_point(corr, y0, p0, stop, direction, _start)
    pts, events, stop_reason = _march(corr, u, J, t, stop, direction, ds, ds_min, ds_max,
                                      max_points, event_tol, param, progress)
    ds_out = _branch_dataset(corr, pts)
    from .common import result_attrs

    # the attrs every result has, but "system" is the system's name here (as it always was)
    ds_out.attrs.update({k: v for k, v in result_attrs("branch", base, prepared=sys0).items()
                         if k != "system"})
    ds_out.attrs.update(param=param, n=n, steps=steps, stop_reason=stop_reason,
                        events=json.dumps(events), system=sys0.describe()["system"])
    return ds_out


def _traced_base(system, param, base, setter, solver):
    """(base, setter, solver) that trace the parameter: the family's own, or the prepared
    system's where it traces through a prepared system (the rotor–bearing pair: which
    clearances switch is static there, and cannot be read from traced values). A gear
    model keeps its own (its prepared system traces through the model)."""
    if isinstance(base, AbstractSystem):
        return base, setter, solver
    try:
        prep = as_system(system, solver).parameter_setter(param)
    except (ValueError, TypeError, AttributeError, NotImplementedError):
        return base, setter, solver
    if not isinstance(prep[0], AbstractSystem):
        return base, setter, solver
    return prep[0], prep[1], None


def _orbit_state(orbit):
    """(the orbit's section state y0 (d,), its period n in section maps), checked."""
    from .stability import PeriodicOrbit

    if isinstance(orbit, PeriodicOrbit):
        if int(orbit.start) != 0:
            raise ValueError("orbit.start must be 0 (continuation works on the section at step "
                             f"0), got {orbit.start}")
        y0 = np.asarray(orbit.y, dtype=float)
        n = int(orbit.n)
    else:
        y0 = np.asarray(orbit, dtype=float)
        n = 1
    if y0.ndim != 1:
        raise ValueError(f"orbit must be one orbit (a state of shape (d,)), got shape {y0.shape}")
    if not np.all(np.isfinite(y0)):
        raise ValueError(f"orbit must be finite (no NaN or infinity), got {y0.tolist()}")
    return y0, n


def _check_steps(ds, ds_min, ds_max, tol, event_tol):
    for name, val in (("ds", ds), ("ds_min", ds_min), ("ds_max", ds_max), ("tol", tol),
                      ("event_tol", event_tol)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number, got {val!r}")
    if not ds_min <= ds <= ds_max:
        raise ValueError(f"need ds_min <= ds <= ds_max, got {ds_min}, {ds}, {ds_max}")


class _Corrector:
    """The branch's Newton corrector and its point records: ``correct`` (a predicted point
    onto the branch, in the hyperplane normal to the tangent), ``stats`` (contact fractions
    and impacts of each clearance of a point) and ``record`` (a point's multipliers, test
    functions, smallest singular value and statistics)."""

    def __init__(self, base, setter, solver, steps, d, tol, max_newton, gear, names=()):
        self.base, self.setter, self.solver = base, setter, solver
        self.steps, self.steps_j = steps, jnp.asarray(steps)
        self.d, self.tol, self.max_newton = d, tol, max_newton
        self.gear = gear  # the contact columns (None: no clearances): fractions, impacts,
        # grazing events and amplitudes
        self.names = names  # the clearances' names (grazing events say which)
        self.point_stats = {}  # contact fractions and impacts per clearance of points

    def correct(self, u_pred, t):
        d = self.d
        u = u_pred.copy()
        for it in range(self.max_newton):
            g, J, st, contact, impacts = _evaluate(self.base, self.setter, self.solver,
                                                   self.steps_j, jnp.asarray(u))
            g, J = np.asarray(g), np.asarray(J)
            if int(st) != 0 or not np.all(np.isfinite(J)):
                return None, None, it
            if np.max(np.abs(g)) <= self.tol * max(1.0, np.max(np.abs(u[:d]))):
                self.point_stats[u.tobytes()] = (np.asarray(contact), _ints(impacts))
                return u, J, it
            A = np.vstack([J, t[None]])
            rhs = -np.concatenate([g, [t @ (u - u_pred)]])
            try:
                u = u + np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                return None, None, it
        return None, None, self.max_newton

    def stats(self, u):
        """(contact fractions (3C,), impacts of each clearance (C,) as a tuple of ints)."""
        got = self.point_stats.get(np.asarray(u).tobytes())
        if got is None:  # a point the corrector did not produce (a switched branch's start)
            c, imp = _stats(self.base, self.setter, self.solver, self.steps_j, jnp.asarray(u))
            got = (np.asarray(c), _ints(imp))
        return got

    def record(self, u, J, t):
        mu, tests = _tests(J, t)
        row = {"u": u.copy(), "mu": mu, "t": t.copy(), "tests": tests,
               "smin": float(np.linalg.svd(J, compute_uv=False)[-1])}
        if self.gear:
            row["contact"], row["impacts_by"] = self.stats(u)
            row["impacts"] = sum(row["impacts_by"])
        return row

    def locate(self, kind, prev, h, event_tol, impacts=None, clearance=0):
        ev = _locate(kind, prev, h, self.correct, self.stats, self.base, self.setter,
                     self.solver, self.steps_j, event_tol, self.gear, impacts, clearance)
        if kind == "grazing":
            ev["clearance"] = self.names[clearance]
        return ev


def _ints(impacts):
    """The impacts per clearance as a tuple of ints."""
    return tuple(int(i) for i in np.asarray(impacts).reshape(-1))


def _first_point(corr, y0, p0, stop, direction, start):
    """(u, J, tangent, direction) of the branch's first point: the orbit corrected at fixed
    p (it may come from a looser shooting), or a branch switch's given point and tangent."""
    if start is None:
        u = np.concatenate([y0, [p0]])
        e_p = np.zeros(corr.d + 1)
        e_p[-1] = 1.0
        u, J, _ = corr.correct(u, e_p)
        if u is None:
            raise ValueError("the starting orbit does not converge at the starting parameter; "
                             "refine it with gj.find_periodic_orbit")
        t = _null(J)
        if t[-1] * direction < 0:
            t = -t
        return u, J, t, direction
    # branch switching: a point where branches cross, with the new branch's tangent
    u, t = (np.asarray(a, dtype=float) for a in start)
    direction = 1.0 if float(stop) > u[-1] else -1.0
    _, J, _ = _residual_and_jacobian(corr.base, corr.setter, corr.solver, corr.steps_j,
                                     jnp.asarray(u))
    return u, np.asarray(J), t, direction


def _march(corr, u, J, t, stop, direction, ds, ds_min, ds_max, max_points, event_tol, param,
           progress):
    """Predictor–corrector steps along the arclength until ``stop``, ``max_points``, a
    corrector failure at ``ds_min`` or a return to the first point (a closed branch, see
    `_Ring`): (point records, events, stop reason)."""
    pts = [corr.record(u, J, t)]
    events: list[dict] = []
    h = float(ds)
    stop_reason = "max_points"
    ring = _Ring(pts[0])
    while len(pts) < max_points:
        if (u[-1] - float(stop)) * direction >= 0:
            stop_reason = "stop reached"
            break
        u_new, J_new, iters = corr.correct(u + h * t, t)
        if u_new is None:
            h /= 2
            if h < ds_min:
                stop_reason = f"corrector failed at ds_min = {ds_min}"
                break
            continue
        t_new = _null(J_new)
        if t_new @ t < 0:
            t_new = -t_new
        h_close = ring.closes(u, t, u_new, t_new, h)
        if h_close is not None:
            # the lap ends on the first point itself: the events of the rest of the step,
            # up to the start, are new; those beyond it were found on the first step
            row = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in pts[0].items()}
            _events_of_step(corr, pts, row, h_close, event_tol, events)
            pts.append(row)
            stop_reason = "closed branch"
            break
        row = corr.record(u_new, J_new, t_new)
        _events_of_step(corr, pts, row, h, event_tol, events)
        pts.append(row)
        u, t = u_new, t_new
        if iters <= 3:
            h = min(h * 1.5, ds_max)
        if progress:
            print(f"\rcontinuation: {len(pts)} points, {param} = {u[-1]:.6g}, "
                  f"{len(events)} events", end="", flush=True)
    if progress:
        print()
    return pts, events, stop_reason


class _Ring:
    """The closed-branch test: the branch has come back to its first point u0, going the
    same way. Armed once a point has been farther from u0 than 3 × the longest step so far
    (so the first steps, and any step from there, stay clear of the test); then a step from
    u to u_new closes the branch when the chord u → u_new passes within h/2 of u0 (h: that
    step's length; distances in (y, p) as the tangent is normalised) ahead of u, with both
    tangents pointing the way the first one does (t · t0 > 0: a branch coming back along
    itself the other way is not a return)."""

    def __init__(self, first):
        self.u0, self.t0 = first["u"], first["t"]
        self.h_max = 0.0
        self.armed = False

    def closes(self, u, t, u_new, t_new, h):
        """None, or the arclength from u to the first point along t (the rest of the lap)."""
        self.h_max = max(self.h_max, h)
        if not self.armed:
            self.armed = bool(np.linalg.norm(u_new - self.u0) > 3.0 * self.h_max)
            return None
        if t @ self.t0 <= 0 or t_new @ self.t0 <= 0:
            return None
        seg = u_new - u
        lam = float(np.clip((self.u0 - u) @ seg / (seg @ seg), 0.0, 1.0))
        ahead = float(t @ (self.u0 - u))
        if lam > 0 and ahead > 0 and np.linalg.norm(u + lam * seg - self.u0) < 0.5 * h:
            return ahead
        return None


def _events_of_step(corr, pts, row, h, event_tol, events):
    """Append the events between the last point of ``pts`` and ``row``: sign changes of the
    test functions (folds, period doublings, Neimark–Sacker) and, for a system with contact
    statistics, a change of the impacts per period of a clearance (grazing, one event per
    clearance whose count changes), each located by bisection."""
    prev = pts[-1]
    prev["scale"] = max(p["smin"] for p in pts + [row])
    for kind in ("fold", "period-doubling", "neimark-sacker"):
        a, b = prev["tests"][kind], row["tests"][kind]
        if kind == "fold" and max(abs(a), abs(b)) < 1e-6:
            continue  # a branch at constant parameter (e.g. the line of period-2 orbits
            # of a linear, contact-keeping regime at its period doubling): t_p is noise
        if a is not None and b is not None and a * b < 0:
            events.append(corr.locate(kind, prev, h, event_tol))
    for j in range(len(corr.names) if corr.gear else 0):  # each clearance on its own
        if row["impacts_by"][j] != prev["impacts_by"][j]:
            events.append(corr.locate("grazing", prev, h, event_tol, row["impacts_by"][j], j))
    while (len(events) >= 2 and events[-1]["type"] == events[-2]["type"]
           and events[-1].get("clearance") == events[-2].get("clearance")
           and abs(events[-1]["param"] - events[-2]["param"]) < 10 * event_tol):
        events.pop()  # the same event found twice in a row (a step across a crossing)


def _branch_dataset(corr, pts):
    """The branch as a Dataset along ``point`` (the attrs are the caller's)."""
    import xarray as xr

    d = corr.d
    U = np.array([p["u"] for p in pts])
    MU = np.array([p["mu"] for p in pts])
    data = {
        "y": (("point", "dim"), U[:, :d]),
        "multiplier_abs": (("point", "dim"), np.abs(MU)),
        "multiplier_re": (("point", "dim"), MU.real),
        "multiplier_im": (("point", "dim"), MU.imag),
        "stable": (("point",), np.max(np.abs(MU), axis=1) < 1.0),
        "tangent_param": (("point",), np.array([p["t"][-1] for p in pts])),
    }
    if corr.gear:
        data["contact"] = (("point", "region"), np.array([p["contact"] for p in pts]))
        data["impacts"] = (("point",), np.array([p["impacts"] for p in pts]))
        data["amplitude"] = (("point",), np.array([
            _amplitude(corr.base, corr.setter, corr.solver, corr.steps, p["u"]) for p in pts]))
    return xr.Dataset(data, coords={"param": (("point",), U[:, -1]),
                                    **({"region": list(corr.gear)} if corr.gear else {})})


def _amplitude(base, setter, solver, steps, u):
    """Half the peak-to-peak DTE x̄ over one period of the orbit (32 samples per mesh)."""
    sys = as_system(setter(base, jnp.asarray(u[-1])), solver)
    return float(swing(sys, jnp.asarray(u[:-1])[None], 0, int(steps))[0])


def switch_branch(system, branch, event: int, stop: float, *, h: float | None = None, **kw):
    """Continue the period-doubled branch (n → 2n) born at the period-doubling event number
    ``event`` of ``branch`` (a result of `continue_orbit` of ``system``), starting at the
    event's point along the critical eigenvector (multiplier −1) of the period-n map.

    ``stop``, ``**kw``: as for `continue_orbit`. **Returns:** the new branch (its ``n`` is
    twice the old one's)."""
    events = json.loads(branch.attrs["events"])
    if not isinstance(event, (int, np.integer)) or not 0 <= event < len(events):
        raise ValueError(f"event must index the branch's events (0..{len(events) - 1}), got "
                         f"{event!r}")
    ev = events[event]
    if ev["type"] != "period-doubling":
        raise ValueError(f"event {event} is a {ev['type']!r}, not a period doubling")
    param, n = branch.attrs["param"], int(branch.attrs["n"])
    base, setter, _ = _setter(system, param)
    y = np.asarray(ev["state"])
    p = float(ev["param"])
    solver = _solver(base, param, p, stop, kw.get("substeps"))
    base, setter, solver = _traced_base(system, param, base, setter, solver)
    steps = n * as_system(base, solver).r
    u = np.concatenate([y, [p]])
    _, J, _ = _residual_and_jacobian(base, setter, solver, jnp.asarray(steps), jnp.asarray(u))
    d = y.shape[0]
    mu, V = np.linalg.eig(np.asarray(J)[:, :d] + np.eye(d))
    v = np.real(V[:, int(np.argmin(np.abs(mu + 1.0)))])
    t = np.concatenate([v / np.linalg.norm(v), [0.0]])
    from .stability import PeriodicOrbit

    orbit = PeriodicOrbit(y=y, n=2 * n, steps=2 * steps, start=0, residual=np.zeros(()),
                          converged=np.ones((), bool), iterations=np.zeros((), int))
    kw.setdefault("ds", 0.01 if h is None else h)
    kw["ds_min"] = min(kw.get("ds_min", 1e-6), kw["ds"])
    kw["ds_max"] = max(kw.get("ds_max", 0.05), kw["ds"])
    return continue_orbit(system, orbit, param, stop, _start=(u, t), **kw)


def _locate(kind, prev, h, correct, stats, base, setter, solver, steps_j, event_tol, gear,
            impacts=None, clearance=0):
    """Bisection along the arclength from ``prev`` for the sign change of test ``kind``
    (for ``grazing``: the change of the impacts per period of clearance number
    ``clearance`` from ``prev``'s to ``impacts``, the count at arclength ``h``).

    Test functions are bisected to ``event_tol`` in the parameter (a fold, where the
    parameter is stationary, also to 1e-6 in the arclength). A grazing is bisected to
    ``event_tol`` in the arclength, so in the state as well as in the parameter (the
    parameter alone would stop early where the branch is nearly vertical). Its indicator
    is the side of the smaller count: the bisection looks for where the count leaves the
    smaller of the two. The engine counts each entry into contact once, however shallow
    the orbit's new contact episode next to a grazing, so that is the first change from
    ``prev``'s count too; the rule dates from when it over-counted there (more impacts,
    never fewer, in a band of ~1e-5 in Ω; fixed in issue 34) and keeps the bisection on
    the genuine grazing should a count ever flicker on the side of the new episode."""
    u_a, t_a = prev["u"], prev["t"]
    ref = prev["tests"].get(kind) if kind != "grazing" else prev["impacts_by"][clearance]
    low = min(ref, impacts) if kind == "grazing" and impacts is not None else ref
    lo, hi = 0.0, h
    best = None
    for _ in range(60):
        # a corrector that fails at the midpoint (it can, next to a grazing) is retried
        # off-centre before the bisection gives up
        for frac in (0.5, 0.4, 0.6, 0.25, 0.75):
            mid = lo + frac * (hi - lo)
            u, J, _ = correct(u_a + mid * t_a, t_a)
            if u is not None:
                break
        if u is None:
            break
        t = _null(J)
        if t @ t_a < 0:
            t = -t
        mu, tests = _tests(J, t)
        if kind == "grazing":
            count = stats(u)[1][clearance]
            same = count == ref if ref == low else count != low
        else:
            same = tests[kind] is not None and tests[kind] * ref > 0
        best = (u, mu)
        if same:
            lo = mid
        else:
            hi = mid
        if kind == "grazing":
            if hi - lo < event_tol:
                break
        elif abs((hi - lo) * t_a[-1]) < event_tol and (kind != "fold" or hi - lo < 1e-6):
            break
    u, mu = best if best is not None else (u_a, prev["mu"])
    if kind == "fold":
        # where two branches cross (e.g. the period-n orbit inside the 2n map at a period
        # doubling) [G_y | G_p] loses rank and the tangent is not defined: a branch point
        _, J, _ = _residual_and_jacobian(base, setter, solver, steps_j, jnp.asarray(u))
        smin = np.linalg.svd(np.asarray(J), compute_uv=False)[-1]
        if smin < 1e-3 * prev["scale"]:  # a genuine fold keeps [G_y | G_p] at full rank
            kind = "branch-point"
    return {"type": kind, "param": float(u[-1]), "state": [float(x) for x in u[:-1]],
            "multipliers": [[float(m.real), float(m.imag)] for m in mu]}
