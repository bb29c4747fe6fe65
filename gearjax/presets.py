"""Named gear-pair cases (`GearPair` objects in SI units).

Each preset's docstring states what it shows. ``gj.presets.names()`` lists them.
"""

from __future__ import annotations

from ._gearpair import GearPair

__all__ = ["seed", "names", "get"]


def seed() -> GearPair:
    """The seed table case (MODEL.md §1): Z = 21/26, m_eq = 1 kg, k0 = 1e8 N/m, κ_1 = 0.2,
    ζ = 0.05, 2b = 20 μm, F_m = 300 N, one-per-revolution sinusoidal pitch deviations of
    9 μm (pinion) and 10 μm (gear), so r = 546, at ω_m = 1e4 rad/s (Ω = 1; the table's
    own ω_m range, Ω = 0.05–0.3, is quasi-static and shows no impacts)."""
    return GearPair()


_PRESETS = {"seed": seed}


def names() -> list[str]:
    """Names of the available presets."""
    return sorted(_PRESETS)


def get(name: str) -> GearPair:
    """The preset called ``name``."""
    try:
        return _PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; available: {names()}") from None
