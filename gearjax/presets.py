"""Named gear-pair cases (`GearPair` objects in SI units) and rotor–bearing cases
(`RotorBearingPair` objects in SI units, MODEL.md §8.1).

Each preset's docstring states what it shows. ``gj.presets.names()`` lists the gear pairs,
``gj.presets.get(name)`` gives one; ``gj.presets.rotor_bearing_names()`` and
``gj.presets.rotor_bearing(name)`` do the same for the rotor–bearing pairs.
"""

from __future__ import annotations

import numpy as np

from ._core import pitch as _pitch
from ._core.bearings import Bearing, RotorBearingPair
from ._core.gearpair import GearPair

__all__ = ["seed", "perfect_p2", "neighboring_p2", "tight_n1", "grouped_r3", "grouped_r6",
           "chaos", "bistable", "names", "get", "initial_state", "rigid_bearings",
           "bearing_clearance", "preloaded_bearings", "rotor_bearing_names", "rotor_bearing"]


def seed() -> GearPair:
    """The seed table case (MODEL.md §1): Z = 21/26, m_eq = 1 kg, k0 = 1e8 N/m, κ_1 = 0.2,
    ζ = 0.05, 2b = 20 μm, F_m = 300 N, one-per-revolution sinusoidal pitch deviations of
    9 μm (pinion) and 10 μm (gear), so r = 546, at ω_m = 1e4 rad/s (Ω = 1; the table's
    own ω_m range, Ω = 0.05–0.3, is quasi-static and shows no impacts)."""
    return GearPair()


def perfect_p2() -> GearPair:
    """The perfect pair (δ = 0, r = 1) in principal parametric resonance: the seed pair with
    κ_1 = 0.3 at ω_m = 2e4 rad/s (Ω = 2, outside the table's ω_m range). Shows **P-2**: two
    points on Σ_μ = Σ_M, reached from every initial condition tried (32 random states in
    x̄ ∈ [−2, 4], x̄' ∈ [−2, 2])."""
    return GearPair(stiffness_harmonics=(0.3,), omega_m=2e4, delta_p=_pitch.zero(21),
                    delta_g=_pitch.zero(26))


def neighboring_p2() -> GearPair:
    """`perfect_p2` with a one-per-revolution sinusoidal pitch deviation of 1 μm on the
    pinion only (gear perfect), so r = Z_p = 21. Shows **N-2**: two points on Σ_M and two
    clusters of 21 points each on Σ_μ (the period-2 motion of the perfect pair, unravelled
    by the pitch deviation). Neighboring period-2 motion in the sense of MODEL.md §4."""
    return perfect_p2().replace(delta_p=_pitch.sinusoid(21, 1e-6))


def tight_n1() -> GearPair:
    """The seed pair with κ_1 = 0.3 at Ω = 1 and small one-per-revolution deviations
    (0.5 μm pinion, 0.56 μm gear; r = 546). The perfect pair is P-1 here; the deviations
    make it **N-1** with one tight cluster of 546 points on Σ_μ (diameter about 0.2 b) and a
    single point on Σ_M."""
    return GearPair(stiffness_harmonics=(0.3,), delta_p=_pitch.sinusoid(21, 0.5e-6),
                    delta_g=_pitch.sinusoid(26, 0.5e-6 * 10 / 9))


def grouped_r3() -> GearPair:
    """`perfect_p2` with a grouped pinion pattern (0, +0.1, −0.1) μm repeating every 3 teeth
    (gear perfect), so r = 3. Shows **N-2** with 2 clusters of 3 points on Σ_μ — six points in
    all, countable by eye — and two points on Σ_M."""
    return perfect_p2().replace(delta_p=_pitch.grouped(21, [0.0, 0.1e-6, -0.1e-6]))


def grouped_r6() -> GearPair:
    """`grouped_r3` plus a gear pattern (+0.05, −0.05) μm repeating every 2 teeth, so
    r = lcm(3, 2) = 6 is even. The period-2 motion of the perfect pair then has micro period
    p = 6 = r: **N-1**, but with **2 clusters of 3 points** (MODEL.md §4's example: the
    source text's "n clusters of r points" does not hold when r is even)."""
    return grouped_r3().replace(delta_g=_pitch.grouped(26, [0.05e-6, -0.05e-6]))


def chaos() -> GearPair:
    """A chaotic rattle of the perfect pair (r = 1): the seed pair (ζ = 0.05, κ_1 = 0.2)
    at F_m = 100 N with a static transmission error of 5 μm at the mesh frequency
    (e_1 = 0.5 b), ω_m = 1.2e4 rad/s (Ω = 1.2). A persistent chaotic attractor with
    contact loss and back-side impacts (about 8 % of the time): 64 random states in
    x̄ ∈ [−2, 4], x̄' ∈ [−2, 2] have no period after 10 000 meshes, and the largest
    Lyapunov exponent is +0.12 ± 0.002 per unit τ (`gj.lyapunov_spectrum` over 1000
    meshes; a two-trajectory estimate agrees), so `gj.classify` says ``chaos``.
    (At Ω = 1.3 the same pair is periodic.)"""
    return GearPair(Fm=100.0, te_harmonics=(5e-6,), omega_m=1.2e4, delta_p=_pitch.zero(21),
                    delta_g=_pitch.zero(26))


def bistable() -> GearPair:
    """Two coexisting motions of the perfect pair: `perfect_p2` at ω_m = 1.7e4 rad/s
    (Ω = 1.7, inside the hysteresis interval Ω ≈ 1.5–1.88 of the run-up/run-down sweep,
    docs/report_seed.md; outside the table's ω_m range). A small **P-1** (x̄ ≈ 1.34, in
    contact all the time) and a **P-2** with contact loss (x̄ between 0.58 and 1.83) share the
    section; `gj.basins` on x̄ ∈ [−2, 4], x̄' ∈ [−2, 2] gives them about 37 % and 63 % of the
    grid, in interleaved bands (basin entropy about 0.35 in 5 × 5 boxes), and a third,
    violent P-2 with back-side impacts (x̄ from −2.3 to 3.0) holds a few isolated points."""
    return perfect_p2().replace(omega_m=1.7e4)


def initial_state(pair) -> np.ndarray:
    """A default nondimensional initial state for a pair: static deflection plus one b,
    at rest (x̄ = F̄_m + 1, x̄' = 0); for a `gj.RotorBearingPair` its static equilibrium
    (both bearings closed, MODEL.md §8.1), (6,)."""
    if isinstance(pair, RotorBearingPair):
        return np.asarray(pair.nondim().static_state())
    return np.array([float(pair.nondim().Fm) + 1.0, 0.0])


_PRESETS = {"seed": seed, "perfect_p2": perfect_p2, "neighboring_p2": neighboring_p2,
            "tight_n1": tight_n1, "grouped_r3": grouped_r3, "grouped_r6": grouped_r6,
            "chaos": chaos, "bistable": bistable}


def names() -> list[str]:
    """Names of the available presets."""
    return sorted(_PRESETS)


def get(name: str) -> GearPair:
    """The preset called ``name``: a `gj.GearPair` (`names`), or a `gj.RotorBearingPair`
    for the name of a rotor–bearing preset (`rotor_bearing_names`: the command line's
    ``--preset`` takes both)."""
    if name in _ROTOR_BEARING:
        return _ROTOR_BEARING[name]()  # type: ignore[return-value]
    try:
        return _PRESETS[name]()
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r}; available: {names()} (rotor–bearing "
                         f"pairs: {rotor_bearing_names()})") from None


# -- rotor–bearing pairs (MODEL.md §8.1) ------------------------------------------------------

def rigid_bearings() -> RotorBearingPair:
    """The `chaos` gear pair (F_m = 100 N, e_1 = 5 μm, κ_1 = 0.2, ζ = 0.05, r = 1) at
    ω_m = 1.4e4 rad/s (Ω = 1.4, as `bearing_clearance`) on two very stiff bearings without
    clearance: m_i = 0.5 kg, k_i = 1e11 N/m, ζ_i = 0.05,
    b_i = 0 (μ_i = 0.5, γ_i = 1000, β_i = 0: only the mesh switches). It is the single mesh
    of MODEL.md §2 to O(F/γ): from 6 random states (each bearing at its static deflection
    ∓F̄_m/γ_i), the mesh compression s̄ = x̄ + ȳ_p − ȳ_g after one mesh differs from the
    single mesh's x̄ by at most 4e-3 b (4e-2 b with k_i = 1e10 N/m, γ_i = 100: the
    difference falls as 1/γ). The reference case for `bearing_clearance`."""
    stiff = Bearing(mass=0.5, stiffness=1e11, damping_ratio=0.05, clearance=0.0)
    return RotorBearingPair(chaos().replace(omega_m=1.4e4), stiff, stiff)


def bearing_clearance() -> RotorBearingPair:
    """The `chaos` gear pair on the seed bearings with clearance (`gj.Bearing()`:
    m_i = 0.5 kg, k_i = 2e8 N/m, ζ_i = 0.05, b_i = 5 μm; μ_i = 0.5, γ_i = 2, β_i = 0.5), at
    ω_m = 1.4e4 rad/s (Ω = 1.4, outside the table's ω_m range). Shows **bearing impacts**:
    the light load (F̄_m = 0.1) and the static transmission error lift the mesh out of
    contact, and with it both bearings leave their closed side. From 6 random states,
    after 200 meshes of transient, over 100 meshes (`gj.iterate`, contact statistics per
    clearance): at Ω = 1.4 every state makes 2 mesh impacts and 1 impact in each bearing
    per mesh, the mesh is out of contact 40 % of the time and each bearing free 64 %, and
    the motion is **P-1** (`gj.classify` from 4 random states after 400 meshes; 200 are not
    enough to settle it), the one attractor of the slice (x̄ ± 3 about the static state,
    x̄' ± 2, bearings static, `gj.basins` with ``plane=(0, 3)`` on a 5 × 5 grid); over
    Ω = 0.8, 1.0, …, 2.0 the bearings make 0.5–1.0 impacts per mesh each and are free
    59–69 % of the time (mesh contact lost 38–66 %); in `gj.bifurcation` over the same
    values (2 random states, 150 meshes of transient) neither bearing touches the other side
    of its clearance for Ω = 1.0–1.8."""
    return RotorBearingPair(chaos().replace(omega_m=1.4e4), Bearing(), Bearing())


def preloaded_bearings() -> RotorBearingPair:
    """The `perfect_p2` gear pair (F_m = 300 N, κ_1 = 0.3, Ω = 2) on the seed bearings with
    clearance (`gj.Bearing()`: μ_i = 0.5, γ_i = 2, β_i = 0.5). The clearances are there, but
    the mean load keeps both bearings closed: from 8 random states, after 300 meshes of
    transient, over 100 meshes, no bearing or mesh impact at Ω = 0.8, 1.0 and 1.4–2.6 (step
    0.2); the bearings open only near Ω = 0.6 (0.75 impacts per mesh in each clearance, on
    average over the states) and Ω = 1.2 (one state of 8 rattling, 0.5 per mesh). Compare
    `bearing_clearance`: the load, not the play, decides whether bearings rattle."""
    return RotorBearingPair(perfect_p2(), Bearing(), Bearing())


_ROTOR_BEARING = {"rigid_bearings": rigid_bearings, "bearing_clearance": bearing_clearance,
                  "preloaded_bearings": preloaded_bearings}


def rotor_bearing_names() -> list[str]:
    """Names of the available rotor–bearing presets (`RotorBearingPair`, SI)."""
    return sorted(_ROTOR_BEARING)


def rotor_bearing(name: str) -> RotorBearingPair:
    """The rotor–bearing preset called ``name`` (a `RotorBearingPair`, SI units)."""
    try:
        return _ROTOR_BEARING[name]()
    except (KeyError, TypeError):
        raise ValueError(f"unknown rotor-bearing preset {name!r}; available: "
                         f"{rotor_bearing_names()}") from None
