"""The exact engine on the geared rotor–bearing pair (MODEL.md §8.1) against an independent
reference: scipy's DOP853 (rtol 1e-12, atol 1e-14) stopped at every switch of the mesh and of
both bearings (tests/rb_reference.py, written from the equations, not from the engine).

The reference is checked first on its own: against the exact matrix-exponential solution where
nothing switches, against the single-mesh reference of tests/reference.py, and in the rigid
bearing limit (γ → ∞, β = 0), where it approaches §2 like F̄/γ.

The engine tests skip (with the reason) only while ``gj.mesh_map`` does not yet take a
`RotorBearing` and gearjax does not export one; once ``gj.RotorBearing`` is exported, a
refusal is a failure.
"""

import numpy as np
import pytest
import scipy.linalg as sl
from rb_reference import linear_contact_system, rb_flow, single_flow
from reference import mesh_map_ref, params

import gearjax as gj

try:
    RotorBearing = gj.RotorBearing
except AttributeError:  # until the engine exports it
    from gearjax._core.rotorbearing import RotorBearing

ZP, ZG = 5, 7  # every pair below has these teeth and 2 stiffness, 1 error, 1 force harmonics
N_LONG = 30  # meshes of the long runs (the several-meshes test and the stiff limit share it)


def _mesh(rng, Omega=None):
    """A random impacting mesh: κ1 ~ 0.2, pitch deviations (r = 35), error and force harmonics."""
    u = rng.uniform
    return gj.Model(Zp=ZP, Zg=ZG, Omega=u(0.8, 2.0) if Omega is None else Omega,
                    zeta=u(0.03, 0.08), Fm=u(0.1, 0.5), kappa=(u(0.15, 0.25), u(0.0, 0.08)),
                    phi=u(0, 2 * np.pi, 2), e=(u(0.0, 0.15),), psi=(u(0, 2 * np.pi),),
                    f=(u(0.0, 0.1),), chi=(u(0, 2 * np.pi),), delta_p=u(-0.3, 0.3, ZP),
                    delta_g=u(-0.3, 0.3, ZG))


def _pair(rng):
    """A random pair: μ 0.3–2, γ 1–5, ζ_i 0.02–0.08, β 0.2–1."""
    u = rng.uniform
    return RotorBearing(_mesh(rng), mu_p=u(0.3, 2), mu_g=u(0.3, 2), gamma_p=u(1, 5),
                        gamma_g=u(1, 5), zeta_p=u(0.02, 0.08), zeta_g=u(0.02, 0.08),
                        beta_p=u(0.2, 1), beta_g=u(0.2, 1))


def _states(rng, rb, n):
    """n random states: |x̄| ≤ 3, bearings within their clearance ± 0.5, velocities ≤ 1."""
    bp, bg = float(rb.beta_p) + 0.5, float(rb.beta_g) + 0.5
    return np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-bp, bp, n),
                            rng.uniform(-bg, bg, n), rng.uniform(-1, 1, (n, 3))])


@pytest.fixture(scope="module")
def cases():
    """Three random pairs, each with a start mesh k and 12 random states."""
    rng = np.random.default_rng(20261218)
    out = []
    for _ in range(3):
        rb = _pair(rng)
        out.append((rb, int(rng.integers(0, 35)), _states(rng, rb, 12)))
    return out


@pytest.fixture(scope="module")
def first_map(cases):
    """``gj.mesh_map`` of the first state of the first pair; skips while the engine does not
    take a `RotorBearing` (and gearjax does not export one yet)."""
    rb, k, Y0 = cases[0]
    try:
        return np.asarray(gj.mesh_map(rb, Y0[0], k))
    except (TypeError, ValueError, AttributeError, NotImplementedError) as err:
        if hasattr(gj, "RotorBearing"):
            raise
        pytest.skip(f"gj.mesh_map does not take a RotorBearing yet: {err}")


# --- the reference on its own ---------------------------------------------------------------
def test_reference_is_the_matrix_exponential_where_nothing_switches():
    """κ = e = F̃ = δ = 0, mesh in forward contact and both bearings closed for three meshes
    (no event; the bearings' clearances still armed): y' = A y + c, solved exactly by the
    exponential of the augmented matrix [[A, c], [0, 0]]."""
    mesh = gj.Model(Zp=ZP, Zg=ZG, Omega=1.3, zeta=0.05, Fm=0.4, kappa=(0.0,))
    rb = RotorBearing(mesh, mu_p=0.7, mu_g=1.3, gamma_p=2.5, gamma_g=4.0, zeta_p=0.04,
                      zeta_g=0.06, beta_p=0.3, beta_g=0.5)
    y0 = np.asarray(rb.static_state()) + np.array([0.15, -0.03, 0.04, 0.1, -0.06, 0.05])
    T = float(mesh.T)
    tt = np.linspace(0, 3 * T, 61)
    log = []
    y3, Y = rb_flow(rb, y0, 0, 3, t_eval=tt, log=log)
    assert log == []
    s = Y[:, 0] + Y[:, 1] - Y[:, 2]
    assert s.min() > 1.05 and Y[:, 1].max() < -0.3 - 0.05 and Y[:, 2].min() > 0.5 + 0.05
    A, c = linear_contact_system(rb)
    aug = np.zeros((7, 7))
    aug[:6, :6], aug[:6, 6] = A, c
    want = np.array([(sl.expm(aug * t) @ np.r_[y0, 1.0])[:6] for t in tt])
    err_end = np.max(np.abs(y3 - want[-1]))
    err_all = np.max(np.abs(Y - want))
    print(f"reference vs expm: end {err_end:.2e}, 61 samples {err_all:.2e}")
    assert err_end <= 1e-11 and err_all <= 1e-11


def test_single_flow_is_the_single_mesh_reference():
    """`single_flow` (any-surface events, restart past them) against tests/reference.py's
    region-by-region `mesh_map_ref` over 30 impacting meshes."""
    mesh = _mesh(np.random.default_rng(3), Omega=1.5)
    x0 = np.array([2.0, 0.3])
    log = []
    y = single_flow(mesh, x0, 0, N_LONG, log=log)
    P, z = params(mesh), x0.copy()
    for k in range(N_LONG):
        z = mesh_map_ref(P, z, k)[0]
    err = np.max(np.abs(y - z))
    print(f"single_flow vs mesh_map_ref, {len(log)} switches: {err:.2e}")
    assert len(log) >= 4 and err <= 1e-10


def _stiff(mesh, gamma):
    """The pair with the same mesh and stiff bearings without clearance."""
    return RotorBearing(mesh, mu_p=1.0, mu_g=1.0, gamma_p=gamma, gamma_g=gamma, zeta_p=0.05,
                        zeta_g=0.05, beta_p=0.0, beta_g=0.0)


def _at_static_deflection(rb, x0):
    """(x̄, x̄') with both bearings at their static deflection under F̄_m, at rest."""
    Fm = float(rb.mesh.Fm)
    return np.array([x0[0], -Fm / float(rb.gamma_p), Fm / float(rb.gamma_g), x0[1], 0, 0])


def _stiff_mesh():
    """An impacting mesh whose motion from STIFF_X0 is not sensitive (the O(1/γ) difference
    is not amplified by chaos over 30 meshes); the shapes of `_mesh`."""
    rng = np.random.default_rng(3)
    return gj.Model(Zp=ZP, Zg=ZG, Omega=1.5, zeta=0.05, Fm=0.3, kappa=(0.2, 0.0),
                    e=(0.1,), psi=(0.4,), f=(0.0,), delta_p=rng.uniform(-0.2, 0.2, ZP),
                    delta_g=rng.uniform(-0.2, 0.2, ZG))


STIFF_X0 = np.array([2.0, 0.3])


def test_reference_rigid_bearings_approach_the_single_mesh():
    """β = 0 and γ = 1e2, 1e3, 1e4: after 5 impacting meshes the pair's x̄ differs from the
    single mesh's by O(F̄/γ): at least 5x less per decade of γ."""
    mesh = _stiff_mesh()
    log = []
    x1 = single_flow(mesh, STIFF_X0, 0, 5, log=log)[0]
    d = [abs(rb_flow(_stiff(mesh, g), _at_static_deflection(_stiff(mesh, g), STIFF_X0), 0,
                     5)[0] - x1) for g in (1e2, 1e3, 1e4)]
    print(f"reference, rigid limit ({len(log)} switches): |Δx̄| = " +
          ", ".join(f"{e:.2e}" for e in d))
    assert len(log) >= 2
    assert d[1] < d[0] / 5 and d[2] < d[1] / 5 and d[2] < 2e-4


# --- the engine ------------------------------------------------------------------------------
def test_mesh_map_one_state(cases, first_map):
    rb, k, Y0 = cases[0]
    err = np.max(np.abs(first_map - rb_flow(rb, Y0[0], k)))
    print(f"gj.mesh_map vs reference, one state: {err:.2e}")
    assert first_map.shape == (6,) and err <= 1e-9


def test_one_mesh_from_random_states(cases, first_map):
    """12 random impacting states on each of 3 random pairs, one batched call per pair (the
    pairs share every shape: one compilation)."""
    errs, switches, which = [], 0, set()
    for rb, k, Y0 in cases:
        out = gj.iterate(rb, Y0, 1, start=k, last_only=True)
        assert np.asarray(out.y).shape == Y0.shape
        assert np.all(np.asarray(out.status) == gj.Status.OK)
        log = []
        want = np.array([rb_flow(rb, y, k, log=log) for y in Y0])
        switches += len(log)
        which |= {e[2] for e in log}
        errs.append(np.max(np.abs(np.asarray(out.y) - want)))
    print(f"one mesh, 3 x 12 states ({switches} switches): max error per pair " +
          ", ".join(f"{e:.2e}" for e in errs))
    assert switches >= 36 and which == {0, 1, 2}  # the mesh and both bearings switch
    assert max(errs) <= 1e-9


def test_thirty_meshes_from_one_state(cases, first_map):
    """Every state of 30 meshes from one state (the reference chained mesh by mesh)."""
    rb, k, Y0 = cases[1]
    out = gj.iterate(rb, Y0[0], N_LONG, start=k)
    assert int(out.status) == gj.Status.OK
    y, log, want = Y0[0], [], []
    for j in range(N_LONG):
        y = rb_flow(rb, y, k + j, log=log)
        want.append(y)
    err = np.max(np.abs(np.asarray(out.y) - np.array(want)), axis=1)
    print(f"{N_LONG} meshes ({len(log)} switches): error after 1, 10, 30 meshes "
          f"{err[0]:.2e}, {err[9]:.2e}, {err[-1]:.2e}")
    assert len(log) >= 10 and {e[2] for e in log} == {0, 1, 2}
    assert np.max(err) <= 1e-8


def test_stiff_bearings_without_clearance_are_the_reference(first_map):
    """β_p = β_g = 0, γ = 1e2 (bearing frequency 10, four times the mesh's): the engine's
    first 10 of 30 meshes against the reference."""
    rb = _stiff(_stiff_mesh(), 1e2)
    y0 = _at_static_deflection(rb, STIFF_X0)
    out = gj.iterate(rb, y0, N_LONG)
    assert int(out.status) == gj.Status.OK
    err = np.max(np.abs(np.asarray(out.y)[9] - rb_flow(rb, y0, 0, 10)))
    print(f"pair at γ = 1e2, β = 0 vs reference after 10 meshes: {err:.2e}")
    assert err <= 1e-8


@pytest.mark.slow  # about 25 s: one compilation per γ
def test_stiff_bearings_without_clearance_give_the_single_mesh(first_map):
    """β_p = β_g = 0, γ = 1e2, 1e3, 1e4: the pair's x̄ after 30 meshes approaches the 1-DOF
    engine's (from the same x̄, x̄', bearings at static deflection) like F̄/γ (9.4x and 9.9x
    less per decade: 3.8e-2, 4.0e-3, 4.0e-4 by the reference)."""
    mesh = _stiff_mesh()
    one = gj.iterate(mesh, STIFF_X0, N_LONG)
    assert int(one.status) == gj.Status.OK
    x1 = np.asarray(one.y)[-1, 0]
    d = []
    for g in (1e2, 1e3, 1e4):
        rb = _stiff(mesh, g)
        out = gj.iterate(rb, _at_static_deflection(rb, STIFF_X0), N_LONG)
        assert int(out.status) == gj.Status.OK
        d.append(abs(np.asarray(out.y)[-1, 0] - x1))
    print(f"rigid limit after {N_LONG} meshes: |Δx̄| = " + ", ".join(f"{e:.2e}" for e in d))
    assert d[1] < d[0] / 5 and d[2] < d[1] / 5 and d[2] < 1e-3
