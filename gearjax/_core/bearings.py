"""Radial bearings with clearance and the geared rotor–bearing pair, in SI units (MODEL.md §8.1).

A `Bearing` is one radial bearing of MODEL.md §8.1: the moving mass m_i [kg] of a gear
centre, the bearing stiffness k_i [N/m], its damping ratio ζ_i (damping
c_i = 2 ζ_i sqrt(m_i k_i) [N s/m]) and the radial half-clearance b_i [m]. A
`RotorBearingPair` is a `gj.GearPair` (the mesh, §1) with one bearing under the pinion and
one under the gear; `RotorBearingPair.nondim` gives the nondimensional
`gearjax._core.rotorbearing.RotorBearing` the engine integrates, with §2's scales
(ω_n = sqrt(k_0/m_eq), lengths in units of the half-backlash b):
μ_i = m_i/m_eq, γ_i = k_i/k_0, β_i = b_i/b, ζ_i unchanged.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import equinox as eqx

from . import validate as v
from .gearpair import GearPair, read_json_object
from .rotorbearing import RotorBearing

__all__ = ["Bearing", "RotorBearingPair"]

#: the largest radial half-clearance [m] taken as a bearing's: beyond it the value was most
#: likely given in μm or mm instead of metres (a 1 cm half-clearance is no bearing)
MAX_CLEARANCE = 1e-2
#: the largest β_i = b_i / b accepted: a clearance a thousand times the mesh's half-backlash
#: means a unit slip in the clearance or the backlash
MAX_BETA = 1e3

_BEARING_FIELDS = ("mass", "stiffness", "damping_ratio", "clearance")
_SIDES = ("pinion_bearing", "gear_bearing")


def _clearance(value) -> float:
    """The half-clearance in metres, refused when negative or implausibly large."""
    c = float(v.finite_array("clearance", value, ndim=0))
    if c < 0:
        raise ValueError(f"clearance must be >= 0 m (the radial half-clearance b_i; 0: no "
                         f"clearance), got {c!r}")
    if c > MAX_CLEARANCE:
        raise ValueError(
            f"clearance = {c!r} m is not a plausible bearing half-clearance (allowed: 0 <= "
            f"clearance <= {MAX_CLEARANCE:g} m): give it in metres, e.g. 50e-6 for 50 μm")
    return c


class Bearing(eqx.Module):
    """One radial bearing of the geared rotor–bearing pair (MODEL.md §8.1), in SI units.

    **Fields:**
    - ``mass`` m_i [kg]: the moving mass of the gear centre it carries (> 0).
    - ``stiffness`` k_i [N/m]: the bearing stiffness along the line of action (> 0).
    - ``damping_ratio`` ζ_i (>= 0): the damping is c_i = 2 ζ_i sqrt(m_i k_i) [N s/m].
    - ``clearance`` b_i [m]: the radial half-clearance (>= 0; 0: no clearance, a linear
      spring). Values above 1e-2 m are refused as a unit slip (give metres: 5e-6, not 5).

    The defaults are the seed pair's bearings: m_i = 0.5 kg, k_i = 2e8 N/m, ζ_i = 0.05,
    b_i = 5e-6 m, i.e. μ_i = 0.5, γ_i = 2, β_i = 0.5 with the seed `gj.GearPair`.
    Bad input raises ``ValueError`` naming the field, the value and what is allowed.
    """

    mass: float
    stiffness: float
    damping_ratio: float
    clearance: float

    def __init__(self, mass: float = 0.5, stiffness: float = 2e8, damping_ratio: float = 0.05,
                 clearance: float = 5e-6):
        self.mass = v.positive("mass", mass, "kg (the moving mass m_i)")
        self.stiffness = v.positive("stiffness", stiffness, "N/m (the bearing stiffness k_i)")
        self.damping_ratio = v.nonnegative("damping_ratio", damping_ratio)
        self.clearance = _clearance(clearance)

    @property
    def damping(self) -> float:
        """The damping coefficient c_i = 2 ζ_i sqrt(m_i k_i) [N s/m]."""
        return 2.0 * self.damping_ratio * math.sqrt(self.mass * self.stiffness)

    @property
    def natural_frequency(self) -> float:
        """sqrt(k_i / m_i) [rad/s]: the bearing's own frequency with the clearance closed."""
        return math.sqrt(self.stiffness / self.mass)

    def replace(self, **fields) -> "Bearing":
        """A copy with some fields changed (validated again)."""
        unknown = set(fields) - set(_BEARING_FIELDS)
        if unknown:
            raise ValueError(f"unknown Bearing field(s) {sorted(unknown)}; allowed: "
                             f"{list(_BEARING_FIELDS)}")
        return Bearing(**{**self.to_dict(), **fields})

    def to_dict(self) -> dict:
        """The fields as plain floats (SI units, as the fields)."""
        return {n: float(getattr(self, n)) for n in _BEARING_FIELDS}

    @classmethod
    def from_dict(cls, data) -> "Bearing":
        """A bearing from a dict of its fields (any subset; the others take their defaults)."""
        if not isinstance(data, dict):
            raise ValueError(f"a Bearing is a JSON object of its fields {list(_BEARING_FIELDS)}, "
                             f"got {type(data).__name__}")
        unknown = sorted(set(data) - set(_BEARING_FIELDS))
        if unknown:
            raise ValueError(f"unknown Bearing field(s) {unknown}; allowed: "
                             f"{list(_BEARING_FIELDS)}")
        return cls(**data)


class RotorBearingPair(eqx.Module):
    """A spur gear pair on two radial bearings with clearance (MODEL.md §8.1), in SI units.

    **Fields:**
    - ``pair``: the gear mesh, a `gj.GearPair` (MODEL.md §1; default: the seed pair).
    - ``pinion_bearing``, ``gear_bearing``: the `Bearing` under the pinion centre (m_p, k_p,
      ζ_p, b_p) and under the gear centre (m_g, k_g, ζ_g, b_g); default `Bearing()`.

    `nondim` gives the nondimensional `RotorBearing` (μ_i = m_i/m_eq, γ_i = k_i/k_0,
    β_i = b_i/b with b = backlash/2). A clearance more than 1000 times b is refused
    (``ValueError`` naming the bearing): it is a unit slip in the clearance or the backlash.
    """

    pair: GearPair
    pinion_bearing: Bearing
    gear_bearing: Bearing

    def __init__(self, pair: GearPair | None = None, pinion_bearing: Bearing | None = None,
                 gear_bearing: Bearing | None = None):
        pair = GearPair() if pair is None else pair
        if not isinstance(pair, GearPair):
            raise ValueError(f"pair must be a gj.GearPair (the mesh, SI), got "
                             f"{type(pair).__name__}")
        self.pair = pair
        given = dict(pinion_bearing=pinion_bearing, gear_bearing=gear_bearing)
        for side, bearing in given.items():
            bearing = Bearing() if bearing is None else bearing
            if not isinstance(bearing, Bearing):
                raise ValueError(f"{side} must be a gj.Bearing, got {type(bearing).__name__}")
            beta = bearing.clearance / (pair.backlash / 2.0)
            if beta > MAX_BETA:
                raise ValueError(
                    f"{side}.clearance = {bearing.clearance!r} m is {beta:.4g} times the "
                    f"half-backlash b = {pair.backlash / 2.0!r} m (β = b_i/b; allowed: <= "
                    f"{MAX_BETA:g}): check the units of the clearance and of the backlash "
                    "(both in metres)")
            setattr(self, side, bearing)

    @classmethod
    def from_geometry(cls, geometry, torque: float, speed: float, damping_ratio: float = 0.05, *,
                      pinion_bearing: Bearing, gear_bearing: Bearing,
                      **kw) -> "RotorBearingPair":
        """The rotor–bearing pair of a drawing (`gj.GearGeometry`) on the given bearings.

        ``torque`` [N m] on the pinion, ``speed`` [rad/s] of the pinion and the mesh
        ``damping_ratio`` ζ, with ``kw`` (``n_harmonics``, ``tol``, ``grade``, ``seed``,
        ``samples``, ``tip_relief``), go to `gj.GearPair.from_geometry`; the bearings are
        given (the drawing does not determine them).
        """
        pair = GearPair.from_geometry(geometry, torque, speed, damping_ratio, **kw)
        return cls(pair, pinion_bearing, gear_bearing)

    @property
    def omega_n(self) -> float:
        """The mesh's natural frequency sqrt(k0 / m_eq) [rad/s]: the time scale of `nondim`."""
        return self.pair.omega_n

    @property
    def r(self) -> int:
        """Combination period in meshes (MODEL.md §3), that of the gear pair."""
        return self.pair.r

    def nondim(self) -> RotorBearing:
        """The nondimensional `RotorBearing` (MODEL.md §8.1): mesh = ``pair.nondim()``,
        μ_i = m_i/m_eq, γ_i = k_i/k_0, β_i = b_i/b (b = backlash/2), ζ_i as given."""
        p, g = self.pinion_bearing, self.gear_bearing
        m_eq, k0, b = self.pair.m_eq, self.pair.k0, self.pair.backlash / 2.0
        return RotorBearing(mesh=self.pair.nondim(), mu_p=p.mass / m_eq, mu_g=g.mass / m_eq,
                            gamma_p=p.stiffness / k0, gamma_g=g.stiffness / k0,
                            zeta_p=p.damping_ratio, zeta_g=g.damping_ratio,
                            beta_p=p.clearance / b, beta_g=g.clearance / b)

    @classmethod
    def from_nondim(cls, model: RotorBearing) -> "RotorBearingPair":
        """The SI pair a nondimensional `RotorBearing` describes (inverse of `nondim`; the
        scales b, k_0, m_eq are those its mesh carries)."""
        if not isinstance(model, RotorBearing):
            raise ValueError(f"model must be a RotorBearing, got {type(model).__name__}")
        mesh = model.mesh
        m_eq, k0, b = float(mesh.m_eq), float(mesh.k0), float(mesh.b)
        sides = {}
        for side, s in zip(_SIDES, ("p", "g")):
            sides[side] = Bearing(mass=float(getattr(model, "mu_" + s)) * m_eq,
                                  stiffness=float(getattr(model, "gamma_" + s)) * k0,
                                  damping_ratio=float(getattr(model, "zeta_" + s)),
                                  clearance=float(getattr(model, "beta_" + s)) * b)
        return cls(GearPair.from_model(mesh), **sides)

    def replace(self, **fields) -> "RotorBearingPair":
        """A copy with some fields changed (validated again): ``pair``, ``pinion_bearing``,
        ``gear_bearing``, or any `GearPair` field (passed to ``pair.replace``)."""
        own = {"pair", *_SIDES}
        unknown = set(fields) - own - set(GearPair._FIELDS)
        if unknown:
            raise ValueError(f"unknown RotorBearingPair field(s) {sorted(unknown)}; allowed: "
                             f"{sorted(own)} or a GearPair field {list(GearPair._FIELDS)}")
        kw = {n: getattr(self, n) for n in own}
        kw.update({n: fields[n] for n in own if n in fields})
        mesh_fields = {n: val for n, val in fields.items() if n not in own}
        if mesh_fields:
            kw["pair"] = kw["pair"].replace(**mesh_fields)
        return RotorBearingPair(**kw)

    def to_dict(self) -> dict:
        """``{"pair": GearPair.to_dict(), "pinion_bearing": {...}, "gear_bearing": {...}}``:
        plain Python numbers and lists, SI units."""
        return {"pair": self.pair.to_dict(), "pinion_bearing": self.pinion_bearing.to_dict(),
                "gear_bearing": self.gear_bearing.to_dict()}

    def to_json(self, path=None) -> str:
        """The pair as JSON text (``{"gearjax": "RotorBearingPair", "units": "SI", ...}``);
        written to ``path`` as well when given. Read back with `RotorBearingPair.from_json`."""
        text = json.dumps({"gearjax": "RotorBearingPair", "units": "SI", **self.to_dict()},
                          indent=1)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, source) -> "RotorBearingPair":
        """A pair from JSON text or a path to a JSON file written by `to_json` (or by hand:
        any of ``pair``, ``pinion_bearing``, ``gear_bearing``, each any subset of its fields;
        the others take their defaults)."""
        data = read_json_object(source, "RotorBearingPair")
        unknown = sorted(set(data) - {"pair", *_SIDES})
        if unknown:
            raise ValueError(f"from_json: unknown RotorBearingPair field(s) {unknown}; allowed: "
                             f"{['pair', *_SIDES]}")
        pair = data.get("pair", {})
        if not isinstance(pair, dict):
            raise ValueError(f"from_json: pair must be a JSON object of GearPair fields, got "
                             f"{type(pair).__name__}")
        return cls(GearPair.from_json(json.dumps(pair)),
                   **{s: Bearing.from_dict(data[s]) for s in _SIDES if s in data})
