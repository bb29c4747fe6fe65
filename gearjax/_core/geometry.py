"""A spur gear pair by its drawing: module, numbers of teeth, pressure angle, profile shifts,
face width, basic rack, thickness allowances, material and bodies (issue 25, part 1).

Derived quantities follow the involute-gear relations of ISO 21771 (DIN 3960) for external
spur gears (helix angle 0): pitch, base, tip and root radii, the working pressure angle from
the profile shifts (inv α_w = inv α + 2 (x₁ + x₂) tan α / (z₁ + z₂)) or from a given centre
distance, the tip shortening that keeps the standard bottom clearance, the undercut limits
(refused beyond the practical one of gear practice, z′ = 14 at 20°, warned between it and
the theoretical one, issue 34) and the form circles, the length of the path of contact (from
the form circle of an undercut gear) and the transverse contact ratio ε_α, the
circumferential backlash at the working pitch circle from the tooth-thickness allowances and
the centre-distance deviation, and the mass moments of inertia of the gear bodies (discs at
the root circle, with a bore) with the equivalent mass m_eq = I₁ I₂ / (I₁ r_b2² + I₂ r_b1²) of
MODEL.md §1.

The mesh stiffness of ISO 6336-1 method B (c′, c_γα) is `iso6336_stiffness`. All lengths are
in metres, angles in radians unless a name says degrees, E in Pa, density in kg/m³.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

from . import validate as v

__all__ = ["GearGeometry", "UndercutWarning", "iso6336_stiffness", "inv", "inv_inverse"]


class UndercutWarning(UserWarning):
    """A gear of `GearGeometry` that its generating rack undercuts slightly: its profile shift
    is below the theoretical undercut limit but at or above the practical one (the gear is
    accepted; its involute starts at the undercut form circle, `GearGeometry.form_radius`)."""


def inv(a: float) -> float:
    """The involute function tan a − a."""
    return math.tan(a) - a


def inv_inverse(y: float) -> float:
    """The angle a in [0, π/2) with inv a = y ≥ 0 (Newton from Cheng's start, to 1e-15)."""
    if not y >= 0 or not math.isfinite(y):
        raise ValueError(f"the involute function's value must be a finite number >= 0, got {y!r}")
    if y == 0:
        return 0.0
    a = (3 * y) ** (1 / 3) if y < 0.5 else math.atan(y + math.pi / 2) * 0.999
    for _ in range(60):
        f = inv(a) - y
        d = math.tan(a) ** 2
        step = f / d
        a -= step
        a = min(max(a, 1e-12), math.pi / 2 - 1e-12)
        if abs(step) < 1e-16 * max(1.0, a):
            break
    return a


def _real(name, value):
    return float(v.finite_array(name, value, ndim=0))


@dataclasses.dataclass(frozen=True)
class GearGeometry:
    """The drawing of an external spur gear pair (pinion 1, gear 2).

    **Fields** (SI): ``module`` m (m); ``teeth`` (z₁, z₂); ``pressure_angle_deg`` α (default
    20); ``face_width`` b (m); ``profile_shift`` (x₁, x₂) (default 0, 0); the basic rack's
    ``addendum_factor`` h*_a (1.0), ``dedendum_factor`` h*_f (1.25) and
    ``root_radius_factor`` ρ*_f (0.38); ``center_distance`` a_w (m; default None: the
    distance at which the shifted pair meshes without backlash, from the shifts) — given, it
    sets the working pressure angle and, with the shifts, the backlash; the
    ``thickness_allowance`` (A_s1, A_s2) (m, ≥ 0: the reductions of the circular tooth
    thickness at the reference circle that make the backlash); material
    ``youngs_modulus`` (2.06e11 Pa), ``poisson`` (0.3), ``density`` (7850 kg/m³); gear
    bodies: ``bore`` (d_bore1, d_bore2) (m, default 0: solid discs).

    **Undercut.** The generating rack is the basic rack's counterpart: its straight flank
    ends h*_FfP = h*_f − ρ*_f (1 − sin α) below its datum line (1.0000 for the standard rack
    h*_f = 1.25, ρ*_f = 0.38 at α = 20°), where its tip round begins (a ρ*_f larger than the
    rack's tip holds is taken as the full round, `rack_tip_radius`). The rack undercuts a
    gear when that point passes the interference point: x < x_th = h*_FfP − z sin²α / 2, the
    *theoretical* limit (z_g = 2 h*_FfP / sin²α = 17.1 teeth at x = 0, α = 20°). Gear
    practice allows a slight undercut down to the *practical* limiting number of teeth
    z′_g = 5/6 z_g, rounded to a whole tooth (14 at α = 20°; Niemann & Winter,
    *Maschinenelemente* II, and Roloff/Matek, *Maschinenelemente*, with the DIN 3960
    quantities, give z′_g = 14 and x_min = (14 − z)/17): x_pr = (z′_g − z) sin²α / 2
    (`undercut_limits`). A shift below x_pr is refused; one in [x_pr, x_th) is accepted with
    an `UndercutWarning` that names the gear, z, x and both limits, and the gear's involute
    starts at its undercut form circle (`form_radius`: where the envelope of the rack's tip
    round cuts the involute), from which the path of contact, the contact ratio and the
    mesh stiffness are computed (the mate's tip passes the undercut recess without contact).

    Refused by name, with the limit passed: non-positive or non-finite dimensions, fewer
    than 5 teeth, a pressure angle outside (10°, 35°), a rack tip round that leaves no
    straight flank (or, undercutting, has its centre beyond the reference circle); undercut
    beyond the practical limit (above), pointed teeth (tip thickness ≤ 0), interference (the
    mate's tip reaching below the base circle of a gear that is not undercut, or of an
    undercut one closer in than the reference centre distance, where the recess the rack cut
    is not known to clear it), a transverse contact ratio below 1, a centre distance at which
    the teeth would overlap (negative backlash), a bore at or beyond the root circle.
    """

    module: float
    teeth: tuple
    face_width: float
    pressure_angle_deg: float = 20.0
    profile_shift: tuple = (0.0, 0.0)
    addendum_factor: float = 1.0
    dedendum_factor: float = 1.25
    root_radius_factor: float = 0.38
    center_distance: float | None = None
    thickness_allowance: tuple = (0.0, 0.0)
    youngs_modulus: float = 2.06e11
    poisson: float = 0.3
    density: float = 7850.0
    bore: tuple = (0.0, 0.0)

    def __post_init__(self):
        set_ = lambda k, val: object.__setattr__(self, k, val)  # noqa: E731
        set_("module", v.positive("module", self.module, "m"))
        set_("face_width", v.positive("face_width", self.face_width, "m"))
        z = self.teeth
        if not (isinstance(z, (tuple, list)) and len(z) == 2):
            raise ValueError(f"teeth must be two integers (pinion, gear), got {z!r}")
        set_("teeth", (v.teeth("teeth[0]", z[0]), v.teeth("teeth[1]", z[1])))
        for k, zk in enumerate(self.teeth):
            if zk < 5:
                raise ValueError(f"teeth[{k}] must be >= 5 for an involute spur gear, got {zk}")
        a = _real("pressure_angle_deg", self.pressure_angle_deg)
        if not 10.0 < a < 35.0:
            raise ValueError(f"pressure_angle_deg must be in (10, 35) degrees, got {a!r}")
        set_("pressure_angle_deg", a)
        set_("profile_shift", self._pair("profile_shift", self.profile_shift, None))
        set_("thickness_allowance",
             self._pair("thickness_allowance", self.thickness_allowance, 0.0))
        set_("bore", self._pair("bore", self.bore, 0.0))
        for name in ("addendum_factor", "dedendum_factor"):
            set_(name, v.positive(name, getattr(self, name), ""))
        set_("root_radius_factor", v.nonnegative("root_radius_factor", self.root_radius_factor))
        if self.dedendum_factor <= self.addendum_factor:
            raise ValueError("dedendum_factor must exceed addendum_factor (bottom clearance > 0), "
                             f"got {self.dedendum_factor!r} <= {self.addendum_factor!r}")
        self._check_rack()
        if self.center_distance is not None:
            set_("center_distance", v.positive("center_distance", self.center_distance, "m"))
        set_("youngs_modulus", v.positive("youngs_modulus", self.youngs_modulus, "Pa"))
        nu = _real("poisson", self.poisson)
        if not 0.0 <= nu < 0.5:
            raise ValueError(f"poisson must be in [0, 0.5), got {nu!r}")
        set_("poisson", nu)
        set_("density", v.positive("density", self.density, "kg/m^3"))
        self._check_meshing()

    @staticmethod
    def _pair(name, value, lower):
        if not (isinstance(value, (tuple, list)) and len(value) == 2):
            raise ValueError(f"{name} must be two numbers (pinion, gear), got {value!r}")
        out = tuple(_real(f"{name}[{k}]", value[k]) for k in range(2))
        if lower is not None:
            for k, val in enumerate(out):
                if val < lower:
                    raise ValueError(f"{name}[{k}] must be >= {lower}, got {val!r}")
        return out

    def _check_rack(self):
        if self.rack_flank_depth <= 0:
            raise ValueError(f"root_radius_factor = {self.root_radius_factor!r} leaves the "
                             "generating rack no straight flank: h*_f − ρ*_f (1 − sin α) = "
                             f"{self.rack_flank_depth:.4f} (allowed: > 0)")

    # -- derived ----------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        """The reference pressure angle α (rad)."""
        return math.radians(self.pressure_angle_deg)

    @property
    def pitch_radius(self) -> tuple:
        """Reference radii r = m z / 2."""
        return tuple(self.module * z / 2 for z in self.teeth)

    @property
    def base_radius(self) -> tuple:
        """Base radii r_b = r cos α."""
        return tuple(r * math.cos(self.alpha) for r in self.pitch_radius)

    @property
    def reference_center_distance(self) -> float:
        """a = m (z₁ + z₂) / 2."""
        return self.module * sum(self.teeth) / 2

    @property
    def zero_backlash_pressure_angle(self) -> float:
        """α_w of the shifted pair meshing without backlash: inv α_w = inv α +
        2 (x₁ + x₂) tan α / (z₁ + z₂)."""
        x = sum(self.profile_shift)
        return inv_inverse(inv(self.alpha) + 2 * x * math.tan(self.alpha) / sum(self.teeth))

    @property
    def working_pressure_angle(self) -> float:
        """α_w at the working centre distance: cos α_w = a cos α / a_w."""
        if self.center_distance is None:
            return self.zero_backlash_pressure_angle
        c = self.reference_center_distance * math.cos(self.alpha) / self.center_distance
        return math.acos(c)

    @property
    def working_center_distance(self) -> float:
        """a_w: the given one, or the zero-backlash distance a cos α / cos α_w."""
        if self.center_distance is not None:
            return self.center_distance
        return self.reference_center_distance * math.cos(self.alpha) / \
            math.cos(self.zero_backlash_pressure_angle)

    @property
    def tip_shortening(self) -> float:
        """k m: the tip reduction that keeps the standard bottom clearance of a shifted pair,
        m (x₁ + x₂) − (a_w,0 − a) at the zero-backlash distance (≥ 0)."""
        a0 = self.reference_center_distance * math.cos(self.alpha) / \
            math.cos(self.zero_backlash_pressure_angle)
        return max(0.0,
                   self.module * sum(self.profile_shift) - (a0 - self.reference_center_distance))

    @property
    def tip_radius(self) -> tuple:
        """r_a = r + m (h*_a + x) − k m."""
        m, k = self.module, self.tip_shortening
        return tuple(r + m * (self.addendum_factor + x) - k
                     for r, x in zip(self.pitch_radius, self.profile_shift))

    @property
    def root_radius(self) -> tuple:
        """r_f = r − m (h*_f − x)."""
        m = self.module
        return tuple(r - m * (self.dedendum_factor - x) for r, x in zip(self.pitch_radius,
                                                                         self.profile_shift))

    @property
    def rack_tip_radius(self) -> float:
        """ρ*_fP of the generating rack's tip round, in modules: ``root_radius_factor``, or the
        full round if the rack's tip (π/2 − 2 h*_f tan α wide) cannot hold two of that size
        (ρ*_f,max = (π/4 − h*_f tan α) cos α / (1 − sin α): 0.472 at 20°, 0.318 at 25°)."""
        a = self.alpha
        full = (math.pi / 4 - self.dedendum_factor * math.tan(a)) * math.cos(a) / (1 - math.sin(a))
        return min(self.root_radius_factor, max(full, 0.0))

    @property
    def rack_flank_depth(self) -> float:
        """h*_FfP = h*_f − ρ*_fP (1 − sin α): where the generating rack's straight flank ends,
        in modules below its datum line (its tip round begins there)."""
        return self.dedendum_factor - self.rack_tip_radius * (1 - math.sin(self.alpha))

    @property
    def undercut_limits(self) -> tuple:
        """Per gear, (x_pr, x_th): the practical and the theoretical undercut limits of the
        profile shift. x_th = h*_FfP − z sin²α / 2 (the rack's flank end reaching the
        interference point; z_g = 2 h*_FfP / sin²α teeth at x = 0) and x_pr = (z′_g − z)
        sin²α / 2 with the practical limiting number of teeth z′_g = 5/6 z_g rounded to a
        whole tooth (14 at α = 20°: x_pr = (14 − z)/17.1, the (14 − z)/17 of Niemann & Winter
        and Roloff/Matek). Below x_pr the gear is refused; in [x_pr, x_th) it warns."""
        s2, h = math.sin(self.alpha) ** 2, self.rack_flank_depth
        z_prac = math.floor(5 * (2 * h / s2) / 6 + 0.5)
        return tuple((min((z_prac - z) * s2 / 2, h - z * s2 / 2), h - z * s2 / 2)
                     for z in self.teeth)

    @property
    def undercut(self) -> tuple:
        """Per gear, whether the generating rack undercuts it (x below the theoretical limit)."""
        return tuple(x < lim[1] for x, lim in zip(self.profile_shift, self.undercut_limits))

    @property
    def form_radius(self) -> tuple:
        """Form circle radii r_Ff (m): where each gear's usable involute begins. Not
        undercut: the point that the rack's flank end generates, roll distance
        r sin α − m (h*_FfP − x) / sin α from the base circle's tangency (ISO 21771);
        undercut: the point where the envelope of the rack's tip round cuts the involute
        (`_undercut_form_roll`), above the base circle."""
        return tuple(math.hypot(rb, _form_roll(self, k)) for k, rb in enumerate(self.base_radius))

    @property
    def base_pitch(self) -> float:
        """p_b = π m cos α."""
        return math.pi * self.module * math.cos(self.alpha)

    @property
    def path_of_contact(self) -> float:
        """g_α = √(r_a1² − r_b1²) + √(r_a2² − r_b2²) − a_w sin α_w, where a gear is undercut
        with the part of the path on it limited by its form circle: the contact starts no
        lower than the usable involute (ISO 21771's g_α from the start of active profile)."""
        _, start, end = _path_ends(self)
        return end - start

    @property
    def contact_ratio(self) -> float:
        """The transverse contact ratio ε_α = g_α / p_b."""
        return self.path_of_contact / self.base_pitch

    @property
    def tip_thickness(self) -> tuple:
        """Circular tooth thickness at the tip circle, s_a = d_a (s / d + inv α − inv α_a),
        with s the reference thickness π m / 2 + 2 x m tan α − A_s."""
        out = []
        for r, ra, rb, x, As in zip(self.pitch_radius, self.tip_radius, self.base_radius,
                                    self.profile_shift, self.thickness_allowance):
            s = math.pi * self.module / 2 + 2 * x * self.module * math.tan(self.alpha) - As
            aa = math.acos(rb / ra)
            out.append(2 * ra * (s / (2 * r) + inv(self.alpha) - inv(aa)))
        return tuple(out)

    @property
    def backlash(self) -> float:
        """Circumferential backlash at the working pitch circle (m): the working circular
        pitch less the two tooth thicknesses there, j_t = 2 r_w1 (z₁ + z₂)/z₁ (inv α_w −
        inv α_w,0) (a centre distance beyond the zero-backlash one) + (A_s1 + A_s2) cos α /
        cos α_w (the thickness allowances)."""
        aw = self.working_pressure_angle
        a0 = self.zero_backlash_pressure_angle
        rw1 = self.working_center_distance * self.teeth[0] / sum(self.teeth)
        geometric = 2 * rw1 * sum(self.teeth) / self.teeth[0] * (inv(aw) - inv(a0))
        thickness = sum(self.thickness_allowance) * math.cos(self.alpha) / math.cos(aw)
        return geometric + thickness

    @property
    def normal_backlash(self) -> float:
        """Backlash along the line of action, j_n = j_t cos α_w: the model's gap 2b."""
        return self.backlash * math.cos(self.working_pressure_angle)

    @property
    def inertia(self) -> tuple:
        """Mass moments of inertia (kg m²) of the bodies: discs of the root radius with the
        bore, ρ b π (r_f⁴ − r_i⁴) / 2 (the teeth add a few per cent; see docs)."""
        return tuple(self.density * self.face_width * math.pi * (rf ** 4 - (d / 2) ** 4) / 2
                     for rf, d in zip(self.root_radius, self.bore))

    @property
    def m_eq(self) -> float:
        """The equivalent mass (kg) of the relative motion along the line of action,
        I₁ I₂ / (I₁ r_b2² + I₂ r_b1²) (MODEL.md §1)."""
        (I1, I2), (rb1, rb2) = self.inertia, self.base_radius
        return I1 * I2 / (I1 * rb2 ** 2 + I2 * rb1 ** 2)

    # -- checks -----------------------------------------------------------------------
    def _check_meshing(self):
        self._check_undercut()
        a = self.alpha
        for k, (d, rf) in enumerate(zip(self.bore, self.root_radius)):
            if d / 2 >= rf:
                raise ValueError(f"bore[{k}] = {d!r} m must be below the root diameter "
                                 f"{2 * rf:.6g} m")
        if self.center_distance is not None:
            aw0 = self.reference_center_distance * math.cos(a) / \
                math.cos(self.zero_backlash_pressure_angle)
            if self.center_distance < aw0 - 1e-12 * aw0:
                raise ValueError(f"center_distance = {self.center_distance!r} m is below the "
                                 f"zero-backlash distance {aw0:.9g} m of these profile shifts: the "
                                 "teeth would overlap")
        for k, sa in enumerate(self.tip_thickness):
            if sa <= 0:
                raise ValueError(f"gear {k} has pointed teeth: the tip thickness is {sa:.3g} m "
                                 f"(profile_shift[{k}] = {self.profile_shift[k]!r} too large for "
                                 f"z = {self.teeth[k]}; allowed: tip thickness > 0)")
        self._check_interference()
        eps = self.contact_ratio
        if eps < 1.0:
            raise ValueError(f"the transverse contact ratio is {eps:.4f} < 1: the pair does not "
                             "mesh continuously (allowed: >= 1)")

    def _check_undercut(self):
        """Refuse a shift below the practical undercut limit; warn between it and the
        theoretical one (`undercut_limits`)."""
        for k, (z, x, (x_pr, x_th)) in enumerate(zip(self.teeth, self.profile_shift,
                                                       self.undercut_limits)):
            if x < x_pr - 1e-12:
                raise ValueError(
                    f"profile_shift[{k}] = {x!r} undercuts gear {k} (z = {z}) beyond the practical "
                    f"limit: allowed x >= {x_pr:.4f} ((z′_g − z) sin²α / 2, practical limiting "
                    f"number of teeth z′_g = 5/6 of 2 h*_FfP / sin²α, as a whole tooth); in "
                    f"[{x_pr:.4f}, {x_th:.4f}) the gear is accepted, slightly undercut, with an "
                    "UndercutWarning")
            if x < x_th:
                warnings.warn(
                    f"gear {k} (z = {z}, profile_shift[{k}] = {x!r}) is undercut by its generating "
                    f"rack: x is below the theoretical limit h*_FfP − z sin²α / 2 = {x_th:.4f} and "
                    f"at or above the practical limit {x_pr:.4f}; its involute starts at the form "
                    f"diameter {2e3 * self.form_radius[k]:.4f} mm", UndercutWarning, stacklevel=5)

    def _check_interference(self):
        """Refuse a mate's tip that reaches below a gear's base circle, unless the gear is
        undercut and the pair runs at the reference centre distance or wider: then the recess
        that the rack cut clears the tip of a mate cut by the same rack (a gear's tip reaches
        less far than the rack's), and the contact starts at the form circle (`_path_ends`).
        Closer in (x₁ + x₂ < 0) the mate's tip goes deeper than the rack went, so it is
        refused as before."""
        _, tips = _mate_tips(self)
        wide = self.working_center_distance >= self.reference_center_distance * (1 - 1e-12)
        for k, (reach, undercut) in enumerate(zip(tips, self.undercut)):
            if reach < -1e-12 * self.working_center_distance and not (undercut and wide):
                raise ValueError(f"interference: the tip of gear {1 - k} reaches below the base "
                                 f"circle of gear {k} (the path of contact starts {reach:.3g} m "
                                 "before the interference point; allowed: >= 0)")

    # -- files ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (list(val) if isinstance(val, tuple) else val) for k, val in d.items()}

    def to_json(self) -> str:
        return json.dumps({"gear_geometry": self.to_dict()}, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "GearGeometry":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown GearGeometry fields {sorted(unknown)}; allowed: "
                             f"{sorted(names)}")
        kw: dict = {k: (tuple(val) if isinstance(val, list) else val) for k, val in d.items()}
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str) -> "GearGeometry":
        d = json.loads(text)
        return cls.from_dict(d.get("gear_geometry", d))


# ISO 6336-1:2006, method B, eq. (102)-(104): q' = C1 + C2/zn1 + C3/zn2 + C4 x1 + C5 x1/zn1
# + C6 x2 + C7 x2/zn2 + C8 x1² + C9 x2² (mm·µm/N), c'_th = 1/q'
_ISO_C = (0.04723, 0.15551, 0.25791, -0.00635, -0.11654, -0.00193, -0.24188, 0.00529, 0.00182)


def iso6336_stiffness(g: GearGeometry, load_per_width: float | None = None,
                      rim_factor: float = 1.0, body_factor: float = 0.8) -> dict:
    """The single-tooth stiffness c′ and the mesh stiffness c_γα of ISO 6336-1 method B for
    a spur pair of steel (E = 206 GPa; other materials scale by E / 206 GPa).

    c′_th = 1 / q′ with q′ of eq. (102) (the constants C1–C9, profile shifts x and numbers
    of teeth z_n = z for spur gears); c′ = c′_th C_M C_R C_B cos β (β = 0) with the
    theoretical-to-actual factor C_M = ``body_factor`` (0.8), the gear-blank factor C_R =
    ``rim_factor`` (1 for solid discs), the basic-rack factor
    C_B = [1 + 0.5 (1.2 − h_fP/m)] [1 − 0.02 (20° − α_n)]; below a line load
    F_t K_A / b of 100 N/mm ``load_per_width`` (N/mm) scales c′ by (F_t K_A / b / 100)^0.25.
    c_γα = c′ (0.75 ε_α + 0.25).

    **Returns:** {"c_th", "c_single", "c_mesh"} in N/(mm·µm) (stiffness per unit face width),
    and "k_single", "k_mesh" in N/m for the face width of ``g``.
    """
    C = _ISO_C
    (z1, z2), (x1, x2) = g.teeth, g.profile_shift
    q = (C[0] + C[1] / z1 + C[2] / z2 + C[3] * x1 + C[4] * x1 / z1 + C[5] * x2 + C[6] * x2 / z2
         + C[7] * x1 ** 2 + C[8] * x2 ** 2)
    c_th = 1.0 / q
    CB = (1 + 0.5 * (1.2 - g.dedendum_factor)) * (1 - 0.02 * (20.0 - g.pressure_angle_deg))
    c1 = c_th * float(body_factor) * float(rim_factor) * CB * g.youngs_modulus / 2.06e11
    if load_per_width is not None:
        w = v.positive("load_per_width", load_per_width, "N/mm")
        if w < 100.0:
            c1 *= (w / 100.0) ** 0.25
    cg = c1 * (0.75 * g.contact_ratio + 0.25)
    width_mm = g.face_width * 1e3
    return {"c_th": c_th, "c_single": c1, "c_mesh": cg,
            "k_single": c1 * width_mm * 1e6, "k_mesh": cg * width_mm * 1e6}


# ---------------------------------------------------------------------------------------
# The potential-energy method
# ---------------------------------------------------------------------------------------
# Sainsot, Velex and Duverger (2004), "Contribution of gear body to tooth deflections — a
# new bidimensional analytical formula", J. Mech. Des. 126(4), 748–752: the fillet-
# foundation compliance cos²α_m/(E L) [L* (u_f/S_f)² + M* (u_f/S_f) + P* (1 + Q* tan²α_m)],
# each X* = A/θ_f² + B h² + C h/θ_f + D/θ_f + E h + F with h = r_f / r_int
_SAINSOT = {
    "L": (-5.574e-5, -1.9986e-3, -2.3015e-4, 4.7702e-3, 0.0271, 6.8045),
    "M": (60.111e-5, 28.100e-3, -83.431e-4, -9.9256e-3, 0.1624, 0.9086),
    "P": (-50.952e-5, 185.50e-3, 0.0538e-4, 53.300e-3, 0.2895, 0.9236),
    "Q": (-6.2042e-5, 9.0889e-3, -4.0964e-4, 7.8297e-3, -0.1472, 0.6904),
}
#: the fit's range of h = r_f / r_int (Sainsot et al.); a solid body is taken at its top
_H_MAX = 6.8


def _half_angle_at_base(g: GearGeometry, k: int) -> float:
    """α₂: half the tooth's angular thickness at the base circle, s/(2r) + inv α with the
    reference thickness s = π m / 2 + 2 x m tan α − A_s."""
    r = g.pitch_radius[k]
    s = math.pi * g.module / 2 + 2 * g.profile_shift[k] * g.module * math.tan(g.alpha) \
        - g.thickness_allowance[k]
    return s / (2 * r) + inv(g.alpha)


def tooth_compliance(g: GearGeometry, k: int, rho):
    """E·L × the compliance of one tooth of gear ``k`` (bending, shear, axial compression of
    the tooth as a cantilever from the base circle, Yang & Lin / Tian, and the fillet
    foundation of Sainsot et al.) loaded along the line of action at roll distances ``rho``
    (m, from the base circle's tangency point): dimensionless, an array like ``rho``."""
    import numpy as np

    rb, rf = g.base_radius[k], g.root_radius[k]
    a2 = _half_angle_at_base(g, k)
    rho = np.atleast_1d(np.asarray(rho, float))
    a1 = rho / rb - a2  # the load angle α₁: roll angle less α₂
    nu = g.poisson
    # Gauss–Legendre over α ∈ [−α₁, α₂] (smooth integrands), 48 nodes
    xg, wg = np.polynomial.legendre.leggauss(48)
    lo, hi = -a1[:, None], a2
    al = 0.5 * (hi - lo) * xg[None, :] + 0.5 * (hi + lo)
    w = 0.5 * (hi - lo) * wg[None, :]
    arm = (a2 - al) * np.cos(al)
    sec = np.sin(al) + (a2 - al) * np.cos(al)
    c1, s1 = np.cos(a1)[:, None], np.sin(a1)[:, None]
    bend = 1.0 + c1 * ((a2 - al) * np.sin(al) - np.cos(al))
    f = (3 * bend ** 2 * arm / (2 * sec ** 3) + 1.2 * (1 + nu) * arm * c1 ** 2 / sec
         + arm * s1 ** 2 / (2 * sec))
    tooth = np.sum(w * f, axis=1)
    # the fillet foundation
    r_int = g.bore[k] / 2 if g.bore[k] > 0 else rf / _H_MAX
    h = min(rf / r_int, _H_MAX)
    theta = math.asin(min(rb * math.sin(a2) / rf, 1.0))
    X = {n: A / theta ** 2 + B * h ** 2 + C * h / theta + D / theta + E * h + F
         for n, (A, B, C, D, E, F) in _SAINSOT.items()}
    u = rb / np.cos(a1) - rf * math.cos(theta)
    ratio = u / (2 * rf * theta)
    fillet = np.cos(a1) ** 2 * (X["L"] * ratio ** 2 + X["M"] * ratio
                                + X["P"] * (1 + X["Q"] * np.tan(a1) ** 2))
    return tooth + fillet


def mesh_stiffness_waveform(g: GearGeometry, n: int = 1024):
    """The mesh stiffness over one mesh cycle by the potential-energy method: t = 0, 1/n, …
    (fractions of the mesh period; t = 0 when a new pair enters at the start of the path of
    contact, so double contact is t < ε_α − 1, the convention of `stiffness_from_contact_ratio`).

    Each pair's stiffness is E b / (Hertz + tooth₁ + tooth₂) with the Hertzian compliance
    4 (1 − ν²)/π (Yang & Lin) and the teeth's of `tooth_compliance`; the pairs in contact
    are a base pitch apart along the line of action. **Returns** (t (n,), k (n,) in N/m,
    pairs in contact (n,))."""
    t, _, k, on, _ = _pairs(g, n)
    return t, k.sum(axis=1), on.sum(axis=1)


def _mate_tips(g: GearGeometry):
    """T₁T₂ = a_w sin α_w and, per gear k, the roll distance on gear k's base circle (from
    its tangency point) at which the mate's tip circle cuts the line of action."""
    line = g.working_center_distance * math.sin(g.working_pressure_angle)
    (ra1, ra2), (rb1, rb2) = g.tip_radius, g.base_radius
    return line, (line - math.sqrt(ra2 ** 2 - rb2 ** 2), line - math.sqrt(ra1 ** 2 - rb1 ** 2))


def _path_ends(g: GearGeometry):
    """(T₁T₂ = a_w sin α_w, the start and the end of the path of contact) as roll distances
    on gear 1's base circle (from its tangency point T₁): from the mate's tip to gear 1's
    tip, where an undercut gear's part starts no lower than its form circle (the mate's tip
    passes its undercut recess without contact)."""
    line, (reach1, reach2) = _mate_tips(g)
    cut1, cut2 = g.undercut
    start = max(reach1, _form_roll(g, 0)) if cut1 else reach1
    end = line - (max(reach2, _form_roll(g, 1)) if cut2 else reach2)
    return line, start, end


def _form_roll(g: GearGeometry, k: int) -> float:
    """The roll distance (m, on gear k's base circle from its tangency point) of gear k's form
    circle (`GearGeometry.form_radius`)."""
    r, a = g.pitch_radius[k], g.alpha
    depth = g.module * (g.rack_flank_depth - g.profile_shift[k])
    rho = r * math.sin(a) - depth / math.sin(a)
    if rho >= -1e-12 * r:  # at the theoretical limit to round-off: the base circle
        return max(rho, 0.0)
    return _undercut_form_roll(g, k)


def _undercut_form_roll(g: GearGeometry, k: int) -> float:
    """The form circle of an undercut gear k as a roll distance (m): where the curve that the
    generating rack's tip round cuts meets the involute.

    In the gear's frame with the rack rolling on the reference circle (rack travel s, gear
    angle s / r): the round (radius ρ = ρ*_f m, centre M(s)) cuts at its point whose normal
    passes through the pitch point C (the equation of meshing), K = M − ρ (C − M)/|C − M|,
    from the root (M below C) to s_F, where its flank end is on the line of action (beyond
    the interference point, so K(s_F) lies on the involute's second branch, inside the
    tooth). The curve descends through the base circle; between that crossing and s_F its
    polar angle crosses the involute's at the same radius once: the form point (bisection
    to the last bit)."""
    m, r, a = g.module, g.pitch_radius[k], g.alpha
    rb, ca, sa = g.base_radius[k], math.cos(a), math.sin(a)
    rho = g.rack_tip_radius * m
    yc = r + m * (g.profile_shift[k] - g.dedendum_factor) + rho  # the round's centre, s = 0
    xc = ((yc - r) * sa - rho) / ca

    def cut(s):  # (radius, polar angle) of the point the round cuts at travel s
        mx, my = xc + s, yc
        wx, wy = -mx, r - my
        w = math.hypot(wx, wy)
        kx, ky = mx - rho * wx / w, my - rho * wy / w
        return math.hypot(kx, ky), math.atan2(ky, kx) + s / r

    def gap(s):  # the cut point's polar angle less the involute's at its radius
        R, th = cut(s)
        # the involute's point of radius R is cut at C + t n on the line of action
        # n = (cos α, −sin α), at rack travel t / cos α
        t = r * sa - math.sqrt(max(R * R - rb * rb, 0.0))
        px, py = t * ca, r - t * sa
        d = th - math.atan2(py, px) - t / (ca * r)
        return (d + math.pi) % (2 * math.pi) - math.pi

    s_root, s_flank = -xc, (r - yc) / sa * ca - xc
    if yc >= r:  # the round's centre beyond the rolling line: no normal through C below it
        raise ValueError(f"root_radius_factor = {g.root_radius_factor!r} is too large for gear {k} "
                         f"(z = {g.teeth[k]}, profile_shift[{k}] = {g.profile_shift[k]!r}): the "
                         "centre of the undercutting rack's tip round lies beyond the reference "
                         "circle (allowed: ρ*_f < h*_f − x = "
                         f"{g.dedendum_factor - g.profile_shift[k]:.4f})")
    # how far the flank end passes the interference point (roll distance): the angles
    # between the two curves shrink as its cube, below round-off when it is under 2e-4 r_b,
    # where the form point's roll distance tends to half of it (to 2e-4 of it there)
    beyond = (r - yc) / sa + rho - r * sa
    if beyond < 2e-4 * rb:
        return beyond / 2
    s_base = _bisect(lambda s: cut(s)[0] - rb, s_root, s_flank)
    if not gap(s_base) < 0 < gap(s_flank):
        raise RuntimeError(f"no undercut form point bracketed for gear {k} of {g!r}")
    s_form = _bisect(gap, s_base, s_flank)
    return math.sqrt(max(cut(s_form)[0] ** 2 - rb ** 2, 0.0))


def _bisect(f, lo, hi):
    """A root of f in [lo, hi] (f(lo), f(hi) of opposite signs) by bisection to the last bit."""
    f_lo = f(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        f_mid = f(mid)
        if (f_mid < 0) == (f_lo < 0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _pairs(g: GearGeometry, n: int):
    """The (at most three) tooth pairs over one mesh cycle t = 0, 1/n, …: their roll
    distances on gear 1 (n, 3), potential-energy stiffnesses (n, 3) [N/m, 0 out of
    contact], whether in contact (n, 3), and `_path_ends`."""
    import numpy as np

    t = np.arange(n) / n
    line, start, end = _path_ends(g)
    rho = start + (t[:, None] + np.arange(3)[None]) * g.base_pitch
    on = rho <= end * (1 + 1e-12)
    hertz = 4 * (1 - g.poisson ** 2) / math.pi
    r1 = np.where(on, rho, start).ravel()
    comp = hertz + tooth_compliance(g, 0, r1) + tooth_compliance(g, 1, line - r1)
    k = np.where(on, (g.youngs_modulus * g.face_width / comp).reshape(on.shape), 0.0)
    return t, rho, k, on, (line, start, end)


def stiffness_harmonics(t, k, n_harmonics: int | None = None, tol: float | None = 0.05):
    """Mean and harmonics of a waveform k(t) sampled over one mesh period, k = k0 [1 + Σ κ_n
    cos(2π n t + φ_n)] (κ_n ≥ 0): ``n_harmonics`` of them, or the fewest whose series is
    within ``tol`` · k0 of the waveform in the root mean square over the period (the
    maximum error of a truncated series next to a jump stays at the Gibbs 9 % of the jump
    whatever the count, so a pointwise bound cannot be met; the RMS error falls as N^-1/2).
    **Returns** (k0, kappa (N,), phi (N,), the RMS deviation / k0)."""
    import numpy as np

    k = np.asarray(k, float)
    n = len(k)
    c = np.fft.rfft(k) / n
    k0 = float(c[0].real)
    tt = np.asarray(t, float)

    def rms(N):  # Parseval: the power of the harmonics left out
        return float(np.sqrt(2 * np.sum(np.abs(c[N + 1:]) ** 2)) / k0)

    if n_harmonics is None:
        if tol is None or not tol > 0:
            raise ValueError(f"tol must be a positive number when n_harmonics is None, got {tol!r}")
        N = 1
        while N < n // 2 - 1 and rms(N) > tol:
            N += 1
    else:
        N = v.count("n_harmonics", n_harmonics, 1)
        if N >= n // 2:
            raise ValueError(f"n_harmonics must be < {n // 2} for {n} samples, got {N}")
    series = np.full(n, k0)
    for h in range(1, N + 1):
        series += 2 * np.abs(c[h]) * np.cos(2 * np.pi * h * tt + np.angle(c[h]))
    err = float(np.sqrt(np.mean((series - k) ** 2)) / k0)
    return k0, 2 * np.abs(c[1:N + 1]) / k0, np.angle(c[1:N + 1]), err


# ---------------------------------------------------------------------------------------
# Accuracy grades: ISO 1328-1:2013
# ---------------------------------------------------------------------------------------
def _iso1328_round(x_um: float) -> float:
    """ISO 1328-1:2013 rounding of a tolerance (µm): above 10 µm to the whole µm, from 5 to
    10 µm to 0.5 µm, below 5 µm to 0.1 µm."""
    if x_um > 10.0:
        return float(round(x_um))
    if x_um >= 5.0:
        return round(x_um * 2) / 2
    return round(x_um, 1)


def pitch_tolerances(g: GearGeometry, grade: int, gear: int = 0) -> dict:
    """The single-pitch tolerance f_pT and the total cumulative pitch tolerance F_pT of
    ISO 1328-1:2013 (flank tolerance class ``grade`` 1–11) for gear ``gear`` (0 pinion, 1
    wheel) of ``g``: f_pT = (0.001 d + 0.4 m + 5) √2^(A−5) and F_pT = (0.002 d + 0.55 √d +
    0.7 m + 12) √2^(A−5) µm with d (reference diameter) and m in mm, rounded as the standard
    rounds. The standard's range: 5 ≤ z ≤ 1000, 5 ≤ d ≤ 15000 mm, 0.5 ≤ m ≤ 70 mm.
    **Returns** {"f_pT", "F_pT"} in metres."""
    if isinstance(grade, bool) or not isinstance(grade, int) or not 1 <= grade <= 11:
        raise ValueError(f"grade must be an ISO 1328-1:2013 flank tolerance class, an integer "
                         f"1 to 11, got {grade!r}")
    if gear not in (0, 1):
        raise ValueError(f"gear must be 0 (pinion) or 1 (wheel), got {gear!r}")
    d = 2 * g.pitch_radius[gear] * 1e3
    m = g.module * 1e3
    z = g.teeth[gear]
    for name, val, lo, hi in (("teeth", z, 5, 1000), ("reference diameter (mm)", d, 5.0, 15000.0),
                              ("module (mm)", m, 0.5, 70.0)):
        if not lo <= val <= hi:
            raise ValueError(f"ISO 1328-1:2013 covers {lo} <= {name} <= {hi}; gear {gear} has "
                             f"{val:.6g}")
    step = math.sqrt(2.0) ** (grade - 5)
    f_pT = _iso1328_round((0.001 * d + 0.4 * m + 5.0) * step)
    F_pT = _iso1328_round((0.002 * d + 0.55 * math.sqrt(d) + 0.7 * m + 12.0) * step)
    return {"f_pT": f_pT * 1e-6, "F_pT": F_pT * 1e-6}


def pitch_from_grade(g: GearGeometry, grade: int, gear: int = 0, seed: int = 0,
                     share: float = 0.7):
    """Per-tooth position deviations (m, along the line of action: the arc deviation at the
    reference circle × cos α) of one manufactured gear of accuracy class ``grade``: the
    input of `gj.GearPair`'s ``delta_p`` / ``delta_g``.

    The assumed distribution (a machined gear's pitch errors are a run-out part and a
    spacing part): tooth positions e_i = E sin(2π i / z + ψ) + Σ_{j<i} ε_j with a random
    phase ψ, the run-out amplitude E uniform in [0, ``share`` · F_pT / 2], and single-pitch
    spacing errors ε_j iid normal with σ = ``share`` · f_pT / 3, made cyclic (their mean
    removed, so the deviations close around the wheel). A set whose single-pitch
    deviations exceed f_pT or whose total cumulative deviation exceeds F_pT is drawn again
    (rejection: every set returned lies within the class's tolerances).
    """
    import numpy as np

    tol = pitch_tolerances(g, grade, gear)
    if not (isinstance(share, (int, float)) and 0 < share <= 1):
        raise ValueError(f"share must be a number in (0, 1], got {share!r}")
    z = g.teeth[gear]
    rng = np.random.default_rng(seed)
    i = np.arange(z)
    for _ in range(1000):
        E = rng.uniform(0, share * tol["F_pT"] / 2)
        psi = rng.uniform(0, 2 * np.pi)
        eps = rng.normal(0, share * tol["f_pT"] / 3, z)
        eps -= eps.mean()
        e = E * np.sin(2 * np.pi * i / z + psi) + np.concatenate([[0.0], np.cumsum(eps[:-1])])
        e -= e.mean()
        fp = np.diff(np.concatenate([e, e[:1]]))  # single-pitch deviations, cyclic
        if np.max(np.abs(fp)) <= tol["f_pT"] and np.ptp(e) <= tol["F_pT"]:
            return e * math.cos(g.alpha)
    raise RuntimeError("no deviation set within the tolerances in 1000 draws; lower share")


# ---------------------------------------------------------------------------------------
# Loaded transmission error, tip relief
# ---------------------------------------------------------------------------------------
def loaded_transmission_error(g: GearGeometry, force: float, tip_relief=None, n: int = 1024):
    """The loaded static transmission error δ(t) [m, along the line of action] over one mesh
    cycle under the normal force ``force`` [N]: the approach δ at which the pairs in contact,
    each a spring of the potential-energy stiffness k_j with an unloaded separation e_j,
    carry the force, Σ_j k_j max(0, δ − e_j) = F (a pair whose separation exceeds δ carries
    nothing). ``tip_relief`` = (C_a, L_a) [m]: a linear tip relief of depth C_a over a length
    L_a of the path of contact at the tip of both gears (e_j grows from 0 to C_a towards a
    tip); None: unmodified involutes, where δ = F / k(t). **Returns** (t, δ)."""
    import numpy as np

    F = v.positive("force", force, "N")
    if tip_relief is not None:
        try:
            Ca, La = (float(v.finite_array(f"tip_relief[{i}]", tip_relief[i], ndim=0))
                      for i in range(2))
        except (TypeError, IndexError):
            raise ValueError("tip_relief must be (depth C_a, length L_a) in m, got "
                             f"{tip_relief!r}") from None
        if not (Ca >= 0 and 0 < La <= g.path_of_contact / 2):
            raise ValueError(f"tip_relief must have a depth C_a >= 0 and a length 0 < L_a <= half "
                             f"the path of contact ({g.path_of_contact / 2:.4g} m), got "
                             f"{tip_relief!r}")
    t, rho, K, on, (_, start, end) = _pairs(g, n)
    E = np.zeros_like(rho)
    if tip_relief is not None:
        E = Ca * (np.clip((rho - (end - La)) / La, 0, 1) + np.clip((start + La - rho) / La, 0, 1))
    E = np.where(on, E, np.inf)
    order = np.argsort(E, axis=1)
    K, E = np.take_along_axis(K, order, 1), np.take_along_axis(E, order, 1)
    delta = np.full(n, np.nan)
    for m in range(1, 4):  # the m pairs of smallest separation carry the load
        kk = np.where(np.isfinite(E[:, :m]), K[:, :m], 0.0)
        ek = np.where(np.isfinite(E[:, :m]), E[:, :m], 0.0)
        d = (F + np.sum(kk * ek, 1)) / np.maximum(np.sum(kk, 1), 1e-300)
        nxt = E[:, m] if m < 3 else np.full(n, np.inf)
        ok = np.isnan(delta) & (np.sum(kk, 1) > 0) & (d >= E[:, m - 1] - 1e-18) & (d <= nxt)
        delta = np.where(ok, d, delta)
    return t, delta
