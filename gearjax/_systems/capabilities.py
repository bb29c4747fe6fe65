"""Capabilities: what a system may have beyond the core contract, declared by inheriting.

`AbstractSystem` is the small contract every system keeps (a step map of a batch with a
status, its time scales, names and parameters). Anything else an analysis may need is a
*capability*: an abstract class a system inherits beside `AbstractSystem`, in the manner
of diffrax's ``AbstractAdaptiveSolver`` beside ``AbstractSolver``. An analysis asks for a
capability with `require` (or `isinstance`), never for a class, and a system without it
is refused by a TypeError that names the capability missing.

- `AbstractClearances`: clearances (a gear mesh, a bearing's radial play, …), one row per
  clearance with three named columns (closed one side, free, closed the other side), and
  the contact statistics of a batch of steps.
- `AbstractObservable`: the observable whose amplitude a severity uses (the DTE of a gear
  pair), declared, not "the first state component".
- `AbstractRefinable`: the same system with a step ``spm`` times shorter (a forced ODE:
  the field is explicit in time), so that defaults can sample within a step.
- `AbstractValueBatching`: several parameter values in one call (bifurcation diagrams).
- `AbstractSolved`: a system that has a solver of its own (the gear engine's `gj.Solver`).
- `AbstractDeviceStepper`: tables built once before a loop of many batch steps.
- `AbstractDenseOutput`: the states within a step of a system that cannot be refined.
- `AbstractVariableSpeed`: an excitation whose speed varies in time (`gj.run_up`).
- `AbstractMeshing`: a pair of toothed wheels in mesh: teeth, SI scales, static error and
  the direction of a torque impulse (diagnosis, synthetic encoders, torque shocks).

The functions at the end are the seam the analyses call: `contact_block`,
`contact_points`, `contact_columns`, `swing`, `step_extremes`, `stepper`, `dense`.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from jax import lax

from .._core.engine import OK
from .base import AbstractSolved, AbstractSystem, _points, _stats

__all__ = ["Clearance", "AbstractClearances", "AbstractObservable", "AbstractRefinable",
           "AbstractValueBatching", "AbstractSolved", "AbstractDeviceStepper",
           "AbstractDenseOutput", "AbstractVariableSpeed", "AbstractMeshing", "require",
           "has", "contact_columns", "contact_block", "contact_points", "observe", "swing",
           "step_extremes", "stepper", "dense", "check_dense", "CAPABILITIES"]


@dataclasses.dataclass(frozen=True)
class Clearance:
    """One clearance of a system: its ``name`` and the names of its three states, the
    middle one free (no contact). ``impact_sides``: the columns whose entry from the free
    state counts as an impact (both closed sides by default)."""

    name: str
    columns: tuple[str, str, str] = ("closed_minus", "free", "closed_plus")
    impact_sides: tuple[int, ...] = (0, 2)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Clearance name must be a non-empty string, got {self.name!r}")
        if len(tuple(self.columns)) != 3:
            raise ValueError(f"Clearance {self.name!r}: columns must be three names (closed "
                             f"one side, free, closed the other side), got {self.columns!r}")
        if not set(self.impact_sides) <= {0, 2}:
            raise ValueError(f"Clearance {self.name!r}: impact_sides must be columns 0 and/or "
                             f"2 (the closed sides), got {self.impact_sides!r}")


#: the gear mesh: forward (drive-side) contact, contact lost, back-side contact
GEAR_MESH = Clearance("mesh", ("forward", "lost", "back"), (0, 2))


class AbstractClearances(AbstractSystem):
    """Capability: the system has clearances, and contact statistics per clearance.

    **To implement:** ``clearances`` (a tuple of `Clearance`) and ``contact_side(y)``: for
    one state (d,), the column each clearance is in, an integer array (C,) of 0, 1 (free)
    or 2. **May override:** ``contact_block`` (the default samples ``contact_side`` at
    ``spm`` instants of each step where the system is `AbstractRefinable`, else at the
    step's end) — the gear engine gives the exact time fractions instead.
    """

    @property
    @abc.abstractmethod
    def clearances(self) -> tuple[Clearance, ...]:
        """The clearances, one row of the contact statistics each."""

    def contact_side(self, y):
        """The column (0, 1 free, 2) each clearance is in at state y (d,): int (C,)."""
        raise NotImplementedError(f"{type(self).__name__} declares clearances but neither "
                                  "contact_side nor contact_block")

    def contact_block(self, y, k0, n, spm: int = 16):
        """n steps of states (B, d) from step k0: (y_n, status, fractions (B, C, 3) of the
        time in each column, impacts (B, C): entries into an impact side over the n
        steps). Default: ``contact_side`` sampled ``spm`` times a step."""
        return _sampled_contacts(self, y, k0, n, spm)

    def contact_points(self, y, first, n_keep: int, step: int):
        """`section_points` with the contact statistics of the run: (points (B, n_keep,
        d), status (B,), contact (B, 3C) (the rows side by side), impacts per step (B,)
        (all clearances')). Default: the points, then `contact_block` over the same
        steps."""
        pts, st = self.section_points(y, first, n_keep, step)
        _, _, fr, imp = self.contact_block(y, first, n_keep * step)
        return (pts, st, fr.reshape(fr.shape[:1] + (-1,)),
                jnp.sum(imp, axis=-1) / (n_keep * step))


class AbstractObservable(AbstractSystem):
    """Capability: the scalar observable whose amplitude severities use (the DTE of a gear
    pair). **To implement:** ``observable(y)`` of one state (d,) and ``observable_name``.
    **May override:** ``swing`` and ``step_extremes`` (defaults sample the observable at
    ``spm`` instants of a step where the system is `AbstractRefinable`, else at its ends)."""

    @property
    @abc.abstractmethod
    def observable_name(self) -> str:
        """What the observable is, with its unit (labels, attrs)."""

    @abc.abstractmethod
    def observable(self, y):
        """The observable of one state y (d,): a scalar."""

    def swing(self, y, k0, n: int, spm: int = 32):
        """Half the observable's peak-to-peak over ``n`` steps from step ``k0`` for states
        (B, d) -> (B,), NaN for a trajectory that fails."""
        return _sampled_swing(self, y, k0, n, spm)

    def step_extremes(self, y, k, spm: int = 32):
        """The observable's largest and smallest value over one step from each state y (N,
        d) at its own step k (N,): (max (N,), min (N,)), NaN for a step that fails, sampled
        at per + 1 instants (both ends)."""
        return _sampled_extremes(self, y, k, spm)


class AbstractRefinable(AbstractSystem):
    """Capability: the same system with steps ``spm`` times shorter (step index k of the
    refined system is sub-step k of this one), for sampling within a step."""

    @abc.abstractmethod
    def refined(self, spm: int) -> AbstractSystem:
        """This system with step_time / spm as its step."""


class AbstractValueBatching(AbstractSystem):
    """Capability: several parameter values in one call (the bifurcation diagram's path).

    ``plan_values(systems)``: (groups of indices that may share a call, an argument shared
    by every call); ``sections_of_values(systems, size, shared, y0, n_transient,
    n_keep)``: numpy (points (P, B, n_keep, d), status (P, B), contact (P, B, 3C), impacts
    (P, B)) or None to go value by value; ``prewarm_after``: the program whose lowering
    starts the tangent program's compilation in the background (None: no prewarm)."""

    prewarm_after: ClassVar[str | None] = None

    @staticmethod
    @abc.abstractmethod
    def plan_values(systems):
        """(groups of indices, shared argument) for the systems of a diagram."""

    @staticmethod
    @abc.abstractmethod
    def sections_of_values(systems, size, shared, y0, n_transient: int, n_keep: int):
        """Σ_μ points of every system from the same states, in one call (or None)."""


class AbstractDeviceStepper(AbstractSystem):
    """Capability: ``stepper()`` -> ``(prep, fn)`` for a loop of many batch steps (the
    basins' device program): ``prep`` is computed once before the loop, ``fn(prep, y, k,
    n)`` is n steps (n traced) of states (B, d) from step k with the results of the seam's
    `contact_block` (contact (B, 3C), impacts (B,))."""

    @abc.abstractmethod
    def stepper(self):
        """(prep, fn) of the device loop."""


class AbstractDenseOutput(AbstractSystem):
    """Capability: the states at evenly spaced instants within each step (``dense(y, k0,
    n, spm)``: one state y (d,) from step k0, n steps -> samples (n, spm, d), the first at
    each step's start), where the system cannot be refined (the gear engine's exact mesh).
    A `gj.AbstractRefinable` system is sampled through ``refined`` instead (`dense`)."""

    @abc.abstractmethod
    def dense(self, y, k0, n: int, spm: int):
        """Samples (n, spm, d) of one trajectory from state y (d,) at step k0."""


class AbstractVariableSpeed(AbstractSystem):
    """Capability: a system whose excitation runs at a speed that may vary in time (a
    run-up through the mesh frequency).

    ``speed``: the speed of the system (the gear: Ω = ω_m/ω_n); ``with_speed(value)``:
    the system at another constant speed; ``speed_run(omega_fn, n, y0, k0, spm, rtol,
    atol)``: n steps from state y0 (d,) at step k0, time 0, at the speed ``omega_fn(t)``
    (t in ``time_unit``; a step is one cycle of the excitation's phase) -> numpy (samples
    (n, spm, d) at evenly spaced phases of each step, their times (n, spm), the column of
    each clearance at every sample (n, spm, C) (C = 0 without clearances), entries into an
    impact side per step (n, C))."""

    @property
    @abc.abstractmethod
    def speed(self) -> float:
        """The speed of the excitation (the gear: Ω)."""

    @abc.abstractmethod
    def with_speed(self, value) -> AbstractSystem:
        """This system at the constant speed ``value``."""

    @abc.abstractmethod
    def speed_run(self, omega_fn, n: int, y0, k0: int, spm: int, rtol: float, atol: float):
        """n steps at the speed omega_fn(t): (samples, times, sides, impacts), numpy."""


class AbstractMeshing(AbstractSystem):
    """Capability: a pair of toothed wheels in mesh (the tooth layout and the scales a rig
    measures in).

    ``teeth``: (Z_p, Z_g); ``length_scale``: metres per unit of the displacement (the gear
    pair: half the backlash b); ``time_scale``: seconds per unit of time (1/ω_n);
    ``static_error(psi)``: the static transmission error at mesh phase ψ (units of
    length_scale); ``torque_direction``: the unit vector (d,) of the state a torque impulse
    changes (the velocity of the observable: x̄' of a gear pair). The combination period is
    the core's ``r``, one step is one mesh."""

    @property
    @abc.abstractmethod
    def teeth(self) -> tuple[int, int]:
        """(Z_p, Z_g)."""

    @property
    @abc.abstractmethod
    def length_scale(self) -> float:
        """Metres per unit of the displacement."""

    @property
    @abc.abstractmethod
    def time_scale(self) -> float:
        """Seconds per unit of time."""

    @abc.abstractmethod
    def static_error(self, psi):
        """The static transmission error at mesh phase psi (units of length_scale)."""

    @property
    @abc.abstractmethod
    def torque_direction(self):
        """The unit vector (d,) a torque impulse moves the state along."""


#: the capability classes by name (refusals, docs)
CAPABILITIES = {c.__name__: c for c in (AbstractClearances, AbstractObservable,
                                        AbstractRefinable, AbstractValueBatching,
                                        AbstractSolved, AbstractDeviceStepper,
                                        AbstractDenseOutput, AbstractVariableSpeed,
                                        AbstractMeshing)}


def has(system, capability) -> bool:
    """Whether ``system`` declares ``capability`` (a capability class)."""
    return isinstance(system, capability)


def require(system, capability, what: str):
    """``system`` if it declares ``capability``, else a TypeError naming ``what`` needs,
    the capability missing and the system's class."""
    if not isinstance(system, capability):
        doc = " ".join((capability.__doc__ or "").split())  # its first sentence, on one line
        raise TypeError(f"{what} needs a system with the capability gj.{capability.__name__} "
                        f"({doc.split(':', 1)[-1].split('. ')[0].strip().rstrip('.')}); a "
                        f"{type(system).__name__} does not declare it")
    return system


# ---------------------------------------------------------------------------------------
# the seam the analyses call (defaults for a system without the capability)
# ---------------------------------------------------------------------------------------
def contact_columns(system) -> tuple[str, ...]:
    """The names of the contact statistics' columns the analyses carry: the gear mesh's
    (forward, lost, back) for one clearance named "mesh", "<clearance>.<column>" for
    several, and the three of the gear mesh (NaN) for a system without clearances."""
    if not isinstance(system, AbstractClearances):
        return GEAR_MESH.columns
    cl = system.clearances
    if len(cl) == 1:
        return tuple(cl[0].columns)
    return tuple(f"{c.name}.{col}" for c in cl for col in c.columns)


def contact_block(system, y, k0, n):
    """n steps of states (B, d) (or one (d,)): (y_n, status, contact (…, 3C) (the
    clearances' rows side by side; NaN (…, 3) without clearances), impacts (…) (all
    clearances'))."""
    return _stats(system, y, k0, n)


def contact_points(system, y, first, n_keep: int, step: int):
    """The states at the start of steps first, first + step, … (n_keep) from states y:
    (points (…, n_keep, d), status, contact (…, 3C) and impacts per step (…) averaged
    over the run; NaN without clearances)."""
    y = jnp.where(jnp.isfinite(y), y, 0.0)
    single = y.ndim == 1
    yb = y[None] if single else y
    if isinstance(system, AbstractClearances):
        pts, st, contact, impacts = system.contact_points(yb, first, n_keep, step)
    else:
        pts, st = system.section_points(yb, first, n_keep, step)
        contact = jnp.full(yb.shape[:1] + (3,), jnp.nan, yb.dtype)
        impacts = jnp.full(yb.shape[:1], jnp.nan, yb.dtype)
    if single:
        return pts[0], st[0], contact[0], impacts[0]
    return pts, st, contact, impacts



def observe(system, pts):
    """The observable at states (…, d): the system's own (`AbstractObservable`), or the
    first state component for a system that declares none."""
    if not isinstance(system, AbstractObservable):
        return pts[..., 0]
    flat = jnp.asarray(pts).reshape(-1, pts.shape[-1])
    return jax.vmap(system.observable)(flat).reshape(pts.shape[:-1])


def swing(system, y, k0, n: int, spm: int = 32):
    """Half the peak-to-peak of the system's observable (the first state component for a
    system that declares none, sampled at the steps' starts) over n steps: (B,)."""
    if isinstance(system, AbstractObservable):
        return system.swing(y, k0, n, spm)
    return _sampled_swing(system, y, k0, n, 1)


def step_extremes(system, y, k, spm: int = 32):
    """The observable's extremes over one step from each state (see
    `AbstractObservable.step_extremes`; the first state component at the step's ends for a
    system that declares no observable)."""
    if isinstance(system, AbstractObservable):
        return system.step_extremes(y, k, spm)
    return _sampled_extremes(system, y, k, 1)


def stepper(system):
    """``(prep, fn)`` of the basins' device loop: the system's own (`AbstractDeviceStepper`)
    or nothing to prepare and `contact_block`."""
    if isinstance(system, AbstractDeviceStepper):
        return system.stepper()
    return None, lambda _, y, k, n: contact_block(system, y, k, n)


def dense(system, y, k0, n: int, spm: int, what: str = "sampling within a step"):
    """Samples (n, spm, d) of one trajectory from state y (d,) at step k0, evenly spaced
    within each step, the first at its start: the system's own (`AbstractDenseOutput`), its
    refined steps (`AbstractRefinable`), or the steps' starts alone (``spm`` = 1: the core
    contract). Anything else is a TypeError naming the capabilities ``what`` needs."""
    y = jnp.asarray(y)
    check_dense(system, spm, what)
    if isinstance(system, AbstractDenseOutput):
        return system.dense(y, k0, int(n), int(spm))
    sub, per = _refined(system, spm)
    pts, _ = sub.section_points(y[None], jnp.asarray(k0) * per, int(n) * per, 1)
    return pts[0].reshape(int(n), per, -1)


def check_dense(system, spm: int, what: str = "sampling within a step"):
    """``system`` if `dense` can sample it ``spm`` times a step, else the TypeError naming
    the capabilities that needs (nothing is computed)."""
    if int(spm) > 1 and not isinstance(system, (AbstractDenseOutput, AbstractRefinable)):
        raise TypeError(f"{what} with spm = {spm} samples per step needs a system with the "
                        "capability gj.AbstractDenseOutput (states within a step) or "
                        f"gj.AbstractRefinable (shorter steps); a {type(system).__name__} "
                        "declares neither (spm = 1 samples the steps' starts: the core)")
    return system


# ---------------------------------------------------------------------------------------
def _sampled_swing(system, y, k0, n, spm):
    """The default swing: the observable (`observe`) at ``spm`` instants of every step
    (refined steps where the system is `AbstractRefinable`, else the steps' starts)."""
    sub, per = _refined(system, spm)
    pts, st = _points(sub, y, jnp.asarray(k0) * per, int(n) * per, 1)
    x = jnp.where((st == OK)[:, None], observe(system, pts), jnp.nan)
    return 0.5 * (jnp.max(x, axis=-1) - jnp.min(x, axis=-1))


def _sampled_extremes(system, y, k, spm):
    """The default step extremes: the observable at per + 1 instants of each state's own
    step (both ends)."""
    sub, per = _refined(system, spm)

    def one(yy, kk):
        pts, st = _points(sub, yy[None], kk * per, per + 1, 1)
        x = jnp.where(st[0] == OK, observe(system, pts[0]), jnp.nan)
        return jnp.max(x), jnp.min(x)

    return jax.vmap(one)(jnp.asarray(y), jnp.asarray(k))


def _refined(system, spm):
    """(the system sampled within a step, samples per step): its refined form where it is
    `AbstractRefinable`, else itself once per step."""
    if isinstance(system, AbstractRefinable):
        return system.refined(int(spm)), int(spm)
    return system, 1


def _sampled_contacts(system, y, k0, n, spm):
    """The default `AbstractClearances.contact_block`: the side of each clearance at the
    end of every sample of the n steps (n may be traced, as in the basins' device loop),
    the state's own side where n is 0."""
    sub, per = _refined(system, spm)
    C = len(system.clearances)
    impact = jnp.asarray([[j in c.impact_sides for j in range(3)] for c in system.clearances])

    def side(yy):
        return jax.vmap(system.contact_side)(jnp.where(jnp.isfinite(yy), yy, 0.0))

    def sample(carry, j):
        yy, st, prev, count, hit = carry
        y1, s1 = sub.block(jnp.where(jnp.isfinite(yy), yy, 0.0), j, 1)
        now = side(y1)
        into = impact[jnp.arange(C), now] & (prev == 1)
        return (y1, jnp.where(st == OK, s1, st), now,
                count + jax.nn.one_hot(now, 3, dtype=y.dtype), hit + into), None

    def one_step(i, carry):
        return lax.scan(sample, carry, (jnp.asarray(k0) + i) * per + jnp.arange(per))[0]

    s0 = side(y)
    init = (y, jnp.full(y.shape[:1], OK), s0, jnp.zeros(s0.shape + (3,), y.dtype),
            jnp.zeros(s0.shape, int))
    y1, st, _, count, hit = lax.fori_loop(0, n, one_step, init)
    total = n * per
    frac = jnp.where(total > 0, count / jnp.maximum(total, 1),
                     jax.nn.one_hot(s0, 3, dtype=y.dtype))
    bad = (st != OK)[:, None, None]
    return y1, st, jnp.where(bad, jnp.nan, frac), jnp.where(bad[..., 0], 0, hit)


def plan_values(systems):
    """(groups of indices that may share a call, an argument shared by every call) for the
    systems of a diagram: theirs (`AbstractValueBatching`), or one group, nothing shared."""
    if isinstance(systems[0], AbstractValueBatching):
        return type(systems[0]).plan_values(systems)
    return [list(range(len(systems)))], None


def sections_of_values(systems, size, shared, y0, n_transient: int, n_keep: int):
    """Σ_μ points of every system in one call (`AbstractValueBatching`), or None: the
    analysis goes value by value."""
    if isinstance(systems[0], AbstractValueBatching):
        return type(systems[0]).sections_of_values(systems, size, shared, y0, n_transient,
                                                   n_keep)
    return None


def prewarm_after(system):
    """The program whose lowering starts the tangent program's compilation during a
    diagram, or None (`AbstractValueBatching.prewarm_after`)."""
    return type(system).prewarm_after if isinstance(system, AbstractValueBatching) else None
