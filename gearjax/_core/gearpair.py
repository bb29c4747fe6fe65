"""The SI description of a spur gear pair (MODEL.md §1)."""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np

from . import model as _model
from . import pitch as _pitch
from . import validate as v
from .model import Model

__all__ = ["GearPair", "stiffness_from_contact_ratio"]

# Seed-table defaults (MODEL.md §1). The table gives no mesh frequency that shows the
# phenomena, so the default is omega_m = 1e4 rad/s, i.e. Omega = omega_m / omega_n = 1
# with the default k0 and m_eq: inside the impacting range Omega ≈ 0.8–2.6.
SEED = dict(
    Zp=21,
    Zg=26,
    m_eq=1.0,
    k0=1.0e8,
    zeta=0.05,
    backlash=20e-6,
    Fm=300.0,
    omega_m=1.0e4,
    kappa1=0.2,
    delta_p_amp=9e-6,
    delta_g_amp=10e-6,
)


def stiffness_from_contact_ratio(
    contact_ratio: float, k_single: float, k_double: float, n_harmonics: int = 8
):
    """Mean stiffness and harmonics of the rectangular single/double-contact wave.

    The mesh cycle starts when a new tooth pair enters, so double contact occupies the
    first fraction d = ε − 1 of each mesh period: k(t) = k_double for t mod T_m < d T_m,
    k_single otherwise. With Δk = k_double − k_single its Fourier series is
    k_0 = k_single + d Δk and n-th cosine amplitude 2 Δk sin(nπd)/(nπ) about the centre
    of the double-contact interval (MODEL.md §1).

    **Returns:** ``(k0, kappa, phi)`` with k0 in the units of ``k_single`` and the
    harmonics as ``stiffness_harmonics``/``stiffness_phases`` (κ_n >= 0, the sign folded
    into φ_n), so that k(t) = k0 [1 + Σ κ_n cos(n ω_m t + φ_n)].
    """
    eps = float(v.finite_array("contact_ratio", contact_ratio, ndim=0))
    if not 1.0 <= eps < 2.0:
        raise ValueError(
            f"contact_ratio must be in [1, 2) for a single/double-contact spur mesh, got {eps!r}"
        )
    ks = v.positive("k_single", k_single, "N/m")
    kd = v.positive("k_double", k_double, "N/m")
    if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics or n_harmonics < 1:
        raise ValueError(f"n_harmonics must be an integer >= 1, got {n_harmonics!r}")
    d = eps - 1.0
    dk = kd - ks
    k0 = ks + d * dk
    n = np.arange(1, int(n_harmonics) + 1)
    a = 2.0 * dk * np.sin(n * np.pi * d) / (n * np.pi)
    # centred at t = d T / 2: cos(n w (t - dT/2)) = cos(n w t - n pi d)
    phi = -n * np.pi * d
    phi = np.where(a < 0, phi + np.pi, phi)
    kappa = np.abs(a) / k0
    phi = np.angle(np.exp(1j * phi))  # wrap to (-pi, pi]
    return k0, kappa, phi


def read_json_object(source, kind: str) -> dict:
    """The fields of a ``kind`` (``"GearPair"``, ``"RotorBearingPair"``) in SI units from JSON
    text or a path to a JSON file (`GearPair.to_json`'s layout: the fields, with optional
    ``"gearjax": kind`` and ``"units": "SI"``); a ValueError naming what is wrong."""
    import json
    from pathlib import Path

    text = str(source)
    if not text.lstrip().startswith("{"):
        path = Path(source)
        if not path.exists():
            raise ValueError(f"from_json: {text!r} is neither JSON text nor an existing file")
        text = path.read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"from_json: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"from_json: expected a JSON object of {kind} fields")
    got, units = data.pop("gearjax", kind), data.pop("units", "SI")
    if got != kind or units != "SI":
        raise ValueError(f"from_json: expected a {kind} in SI units, got {got!r} in {units!r}")
    return data


class GearPair(eqx.Module):
    """A spur gear pair in SI units: the parameters of MODEL.md §1.

    Every field defaults to the seed table (MODEL.md §1) with ω_m = 1e4 rad/s (Ω = 1).

    **Fields:**
    - ``Zp``, ``Zg``: teeth on pinion and gear.
    - ``m_eq`` [kg]: equivalent mass; ``k0`` [N/m]: mean mesh stiffness; ``zeta``: damping ratio.
    - ``backlash`` [m]: the total backlash 2b.
    - ``Fm`` [N]: mean transmitted force; ``omega_m`` [rad/s]: mesh frequency.
    - ``stiffness_harmonics`` κ_n (relative to k0) and ``stiffness_phases`` φ_n [rad].
    - ``te_harmonics`` e_n [m] and ``te_phases`` ψ_n: static transmission error.
    - ``force_harmonics`` F_n [N] and ``force_phases`` χ_n: other excitation at mesh orders.
    - ``delta_p`` (Zp values) and ``delta_g`` (Zg values) [m]: pitch deviation per tooth.

    Bad input raises ``ValueError`` naming the field, the value and what is allowed.
    """

    Zp: int = eqx.field(static=True)
    Zg: int = eqx.field(static=True)
    m_eq: float
    k0: float
    zeta: float
    backlash: float
    Fm: float
    omega_m: float
    stiffness_harmonics: np.ndarray
    stiffness_phases: np.ndarray
    te_harmonics: np.ndarray
    te_phases: np.ndarray
    force_harmonics: np.ndarray
    force_phases: np.ndarray
    delta_p: np.ndarray
    delta_g: np.ndarray
    #: the drawing this pair was built from (`GearGeometry` JSON), or None
    geometry: str | None = eqx.field(static=True, default=None)

    def __init__(
        self,
        Zp: int = int(SEED["Zp"]),
        Zg: int = int(SEED["Zg"]),
        m_eq: float = SEED["m_eq"],
        k0: float = SEED["k0"],
        zeta: float = SEED["zeta"],
        backlash: float = SEED["backlash"],
        Fm: float = SEED["Fm"],
        omega_m: float = SEED["omega_m"],
        stiffness_harmonics=(SEED["kappa1"],),
        stiffness_phases=None,
        te_harmonics=(),
        te_phases=None,
        force_harmonics=(),
        force_phases=None,
        delta_p=None,
        delta_g=None,
        geometry=None,
    ):
        self.Zp = v.teeth("Zp", Zp)
        self.Zg = v.teeth("Zg", Zg)
        self.m_eq = v.positive("m_eq", m_eq, "kg")
        self.k0 = v.positive("k0", k0, "N/m")
        self.zeta = v.nonnegative("zeta", zeta)
        self.backlash = v.positive("backlash", backlash, "m (the total backlash 2b)")
        self.Fm = float(v.finite_array("Fm", Fm, ndim=0))
        self.omega_m = v.positive("omega_m", omega_m, "rad/s")
        self.stiffness_harmonics, self.stiffness_phases = v.harmonics(
            "stiffness_harmonics", stiffness_harmonics, "stiffness_phases", stiffness_phases
        )
        v.stiffness_positive(self.stiffness_harmonics, self.stiffness_phases)
        self.te_harmonics, self.te_phases = v.harmonics(
            "te_harmonics", te_harmonics, "te_phases", te_phases
        )
        self.force_harmonics, self.force_phases = v.harmonics(
            "force_harmonics", force_harmonics, "force_phases", force_phases
        )
        if delta_p is None:
            delta_p = _pitch.sinusoid(self.Zp, SEED["delta_p_amp"])
        if delta_g is None:
            delta_g = _pitch.sinusoid(self.Zg, SEED["delta_g_amp"])
        self.delta_p = v.per_tooth("delta_p", delta_p, self.Zp, "Zp")
        self.delta_g = v.per_tooth("delta_g", delta_g, self.Zg, "Zg")
        if geometry is not None and not isinstance(geometry, str):
            from .geometry import GearGeometry

            if isinstance(geometry, dict):
                geometry = GearGeometry.from_dict(geometry.get("gear_geometry", geometry))
            if not isinstance(geometry, GearGeometry):
                raise ValueError(f"geometry must be a GearGeometry (or its JSON), got "
                                 f"{type(geometry).__name__}")
            geometry = geometry.to_json()
        self.geometry = geometry

    @classmethod
    def from_torsional(
        cls,
        I_p: float,
        I_g: float,
        R_bp: float,
        R_bg: float,
        torque: float,
        **fields,
    ) -> "GearPair":
        """Build from the two-inertia torsional description.

        ``I_p``, ``I_g`` [kg m²] are the pinion and gear inertias, ``R_bp``, ``R_bg`` [m]
        the base radii and ``torque`` [N m] the pinion input torque T_p. Derives
        m_eq = I_p I_g / (I_p R_bg² + I_g R_bp²) and F_m = T_p / R_bp; every other
        field is passed through (``Fm`` and ``m_eq`` may not be given).
        """
        for bad in ("m_eq", "Fm"):
            if bad in fields:
                raise ValueError(f"{bad} is derived by from_torsional and may not be given")
        Ip = v.positive("I_p", I_p, "kg m^2")
        Ig = v.positive("I_g", I_g, "kg m^2")
        Rp = v.positive("R_bp", R_bp, "m")
        Rg = v.positive("R_bg", R_bg, "m")
        T = float(v.finite_array("torque", torque, ndim=0))
        m_eq = Ip * Ig / (Ip * Rg**2 + Ig * Rp**2)
        return cls(m_eq=m_eq, Fm=T / Rp, **fields)

    @classmethod
    def from_contact_ratio(
        cls, contact_ratio: float, k_single: float, k_double: float, n_harmonics: int = 8, **fields
    ) -> "GearPair":
        """Build with k0 and stiffness harmonics from the rectangular contact-ratio wave.

        See `gj.stiffness_from_contact_ratio`; other fields are passed through.
        """
        for bad in ("k0", "stiffness_harmonics", "stiffness_phases"):
            if bad in fields:
                raise ValueError(f"{bad} is derived by from_contact_ratio and may not be given")
        k0, kappa, phi = stiffness_from_contact_ratio(contact_ratio, k_single, k_double,
                                                      n_harmonics)
        return cls(k0=k0, stiffness_harmonics=kappa, stiffness_phases=phi, **fields)

    @classmethod
    def from_geometry(cls, geometry, torque: float, speed: float, damping_ratio: float = 0.05, *,
                      n_harmonics: int | None = None, tol: float = 0.05, grade: int | None = None,
                      seed: int = 0, samples: int = 1024, tip_relief=None) -> "GearPair":
        """The dynamic model of a gear pair given by its drawing (`gj.GearGeometry`).

        ``torque`` [N m] on the pinion, ``speed`` [rad/s] of the pinion, ``damping_ratio`` ζ.
        Derived: m_eq from the bodies' inertias; k0, κ_n, φ_n from the potential-energy
        mesh stiffness over the mesh cycle (`mesh_stiffness_waveform`), ``n_harmonics`` of
        them or the fewest within ``tol`` RMS (`stiffness_harmonics`); the backlash 2b =
        the normal backlash of the drawing (it must be > 0: thickness allowances or a centre
        distance beyond the zero-backlash one); F_m = torque / r_b1; ω_m = z₁ · speed; the
        pitch deviations of a manufactured pair of ISO 1328-1 class ``grade`` (one set per
        gear, seeds ``seed`` and ``seed + 1``; None: perfect gears). The static transmission
        error: none for unmodified involutes (the stiffness variation enters through k(t),
        and the model's static solution F_m / k(t) is then the loaded transmission error);
        with ``tip_relief`` = (C_a, L_a) [m], e(t) = δ(t) − F_m / k(t) with δ the loaded
        transmission error of `loaded_transmission_error` (the pairs sharing the load with
        their relief), so that the model's static solution e + F_m / k is δ (its mean, a
        constant offset, and the harmonics beyond those of k dropped). The drawing is
        recorded (``geometry``, also in the JSON).
        """
        from . import geometry as _geo

        if not isinstance(geometry, _geo.GearGeometry):
            raise ValueError(f"geometry must be a gj.GearGeometry, got {type(geometry).__name__}")
        if not geometry.normal_backlash > 0:
            raise ValueError("the drawing has no backlash (normal backlash 0): give "
                             "thickness_allowance or a center_distance beyond the zero-backlash "
                             "one")
        T = float(v.finite_array("torque", torque, ndim=0))
        w = v.positive("speed", speed, "rad/s (pinion)")
        t, k, _ = _geo.mesh_stiffness_waveform(geometry, int(samples))
        k0, kappa, phi, _ = _geo.stiffness_harmonics(t, k, n_harmonics, tol)
        te: object = ()
        te_phi = None
        if tip_relief is not None:
            _, delta = _geo.loaded_transmission_error(geometry, T / geometry.base_radius[0],
                                                      tip_relief, int(samples))
            c = np.fft.rfft(delta - (T / geometry.base_radius[0]) / k) / len(k)
            te = 2 * np.abs(c[1:len(kappa) + 1])
            te_phi = np.angle(c[1:len(kappa) + 1])
        dp = dg = None
        if grade is not None:
            dp = _geo.pitch_from_grade(geometry, grade, 0, seed)
            dg = _geo.pitch_from_grade(geometry, grade, 1, seed + 1)
        z1, z2 = geometry.teeth
        return cls(Zp=z1, Zg=z2, m_eq=geometry.m_eq, k0=k0, zeta=damping_ratio,
                   backlash=geometry.normal_backlash, Fm=T / geometry.base_radius[0],
                   omega_m=z1 * w, stiffness_harmonics=kappa, stiffness_phases=phi,
                   te_harmonics=te, te_phases=te_phi,
                   delta_p=dp if dp is not None else np.zeros(z1),
                   delta_g=dg if dg is not None else np.zeros(z2), geometry=geometry)

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(k0 / m_eq) [rad/s]."""
        return math.sqrt(self.k0 / self.m_eq)

    @property
    def r(self) -> int:
        """Combination period in meshes (MODEL.md §3)."""
        return _pitch.combination_period(self.delta_p, self.delta_g)

    def replace(self, **fields) -> "GearPair":
        """A copy with some fields changed (validated again)."""
        names = [
            "Zp", "Zg", "m_eq", "k0", "zeta", "backlash", "Fm", "omega_m",
            "stiffness_harmonics", "stiffness_phases", "te_harmonics", "te_phases",
            "force_harmonics", "force_phases", "delta_p", "delta_g",
        ]  # fmt: skip
        unknown = set(fields) - set(names)
        if unknown:
            raise ValueError(f"unknown GearPair field(s) {sorted(unknown)}; allowed: {names}")
        kw = {n: getattr(self, n) for n in names}
        # the drawing stays with the pair while no field it determines changes
        drawn = {"Zp", "Zg", "m_eq", "k0", "backlash", "stiffness_harmonics", "stiffness_phases"}
        kw["geometry"] = None if drawn & set(fields) else self.geometry
        if ("Zp" in fields) and "delta_p" not in fields:
            kw["delta_p"] = None
        if ("Zg" in fields) and "delta_g" not in fields:
            kw["delta_g"] = None
        kw.update(fields)
        return GearPair(**kw)

    _FIELDS = ("Zp", "Zg", "m_eq", "k0", "zeta", "backlash", "Fm", "omega_m",
               "stiffness_harmonics", "stiffness_phases", "te_harmonics", "te_phases",
               "force_harmonics", "force_phases", "delta_p", "delta_g")

    def to_dict(self) -> dict:
        """Every field as plain Python numbers and lists (SI units, as the fields)."""
        out = {}
        for n in self._FIELDS:
            val = getattr(self, n)
            out[n] = np.asarray(val).tolist() if np.ndim(val) else (int(val) if n in ("Zp", "Zg")
                                                                    else float(val))
        if self.geometry is not None:
            import json

            out["geometry"] = json.loads(self.geometry)["gear_geometry"]
        return out

    def to_json(self, path=None) -> str:
        """The pair as JSON text (``{"gearjax": "GearPair", "units": "SI", ...fields}``); written
        to ``path`` as well when given. Read back with `GearPair.from_json`."""
        import json

        text = json.dumps({"gearjax": "GearPair", "units": "SI", **self.to_dict()}, indent=1)
        if path is not None:
            from pathlib import Path

            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, source) -> "GearPair":
        """A pair from JSON text or a path to a JSON file written by `to_json` (or by hand:
        any subset of the fields, the others take their defaults)."""
        data = read_json_object(source, "GearPair")
        unknown = sorted(set(data) - set(cls._FIELDS) - {"geometry"})
        if unknown:
            raise ValueError(f"from_json: unknown GearPair field(s) {unknown}; allowed: "
                             f"{list(cls._FIELDS)}")
        return cls(**data)

    @classmethod
    def from_model(cls, model: Model) -> GearPair:
        """The SI `GearPair` a nondimensional `gj.Model` describes (inverse of `nondim`)."""
        b = float(model.b)
        k0 = float(model.k0)
        return cls(
            Zp=model.Zp,
            Zg=model.Zg,
            m_eq=float(model.m_eq),
            k0=k0,
            zeta=float(model.zeta),
            backlash=2 * b,
            Fm=float(model.Fm) * k0 * b,
            omega_m=float(model.Omega * model.omega_n),
            stiffness_harmonics=np.asarray(model.kappa),
            stiffness_phases=np.asarray(model.phi),
            te_harmonics=np.asarray(model.e) * b,
            te_phases=np.asarray(model.psi),
            force_harmonics=np.asarray(model.f) * k0 * b,
            force_phases=np.asarray(model.chi),
            delta_p=np.asarray(model.delta_p) * b,
            delta_g=np.asarray(model.delta_g) * b,
        )

    def nondim(self):
        """The nondimensional `gj.Model` of this pair (MODEL.md §2)."""
        b = self.backlash / 2.0
        return Model(
            Zp=self.Zp,
            Zg=self.Zg,
            Omega=self.omega_m / self.omega_n,
            zeta=self.zeta,
            Fm=self.Fm / (self.k0 * b),
            kappa=self.stiffness_harmonics,
            phi=self.stiffness_phases,
            e=self.te_harmonics / b,
            psi=self.te_phases,
            f=self.force_harmonics / (self.k0 * b),
            chi=self.force_phases,
            delta_p=self.delta_p / b,
            delta_g=self.delta_g / b,
            b=b,
            k0=self.k0,
            m_eq=self.m_eq,
        )


_model._FROM_MODEL[:] = [GearPair.from_model]
