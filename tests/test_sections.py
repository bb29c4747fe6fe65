"""Sections and identification of the motion (issue 4): crafted cases with known answers."""

import matplotlib

matplotlib.use("Agg")

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from reference import mesh_map_ref, params  # noqa: E402

import gearjax as gj  # noqa: E402

Z21, Z26 = np.zeros(21), np.zeros(26)
ICS = jnp.array([[1.5, 0.0], [3.0, 0.0], [0.0, 0.0], [-1.0, 1.0]])


def _perfect_p1(**kw):
    """Perfect pair away from resonance: P-1 (Ω = 1, κ = 0.2, F = 0.4, ζ = 0.05)."""
    return gj.Model(Zp=21, Zg=26, Omega=1.0, zeta=0.05, Fm=0.4, kappa=(0.2,), delta_p=Z21,
                    delta_g=Z26).replace(**kw)


# ------------------------------------------------------------------ the analysis alone
def test_analyse_points_synthetic_known_answers():
    rng = np.random.default_rng(0)
    # period 6 = r, two clusters of 3 (centres far apart, members 0.01 apart): MODEL §4 example
    centres = np.array([[0.0, 0.0], [2.0, 1.0]])
    base = np.array([centres[k % 2] + 0.01 * np.array([k, -k]) for k in range(6)])
    pts = np.tile(base, (8, 1))
    a = gj.analyse_points(pts, r=6)
    assert int(a["micro_period"]) == 6 and int(a["n_clusters"]) == 2
    assert list(a["cluster_sizes"]) == [3, 3]
    np.testing.assert_allclose(float(a["cluster_spread"]), np.hypot(0.04, 0.04), rtol=1e-12)
    # the clusters are the residue classes mod 2
    ids = np.asarray(a["cluster_id"])
    assert len(set(ids[0::2])) == 1 and len(set(ids[1::2])) == 1 and ids[0] != ids[1]
    # period 2r with r = 3: two clusters of 3
    pts = np.tile(np.concatenate([base[0::2], base[1::2]]), (7, 1))
    a = gj.analyse_points(pts, r=3)
    assert int(a["micro_period"]) == 6 and int(a["n_clusters"]) == 2
    # r = 1: a period-4 orbit with 4 separate points; a non-repeating sequence is aperiodic
    p4 = np.tile(rng.normal(size=(4, 2)) * 3, (10, 1))
    assert int(gj.analyse_points(p4, r=1)["micro_period"]) == 4
    assert int(gj.analyse_points(p4, r=1)["n_clusters"]) == 4
    noise = rng.normal(size=(40, 2))
    assert int(gj.analyse_points(noise, r=1)["micro_period"]) == 0
    # a period slightly broken: found only when tol allows it
    broken = p4 + 1e-4 * rng.normal(size=p4.shape)
    assert int(gj.analyse_points(broken, r=1)["micro_period"]) == 0
    assert int(gj.analyse_points(broken, r=1, tol=1e-2)["micro_period"]) == 4
    # batch == one at a time, with a NaN member
    batch = np.stack([pts[:40], p4, noise, np.full_like(noise, np.nan)])
    ab = gj.analyse_points(batch, r=1)
    for i in range(3):
        ai = gj.analyse_points(batch[i], r=1)
        assert int(ab["micro_period"][i]) == int(ai["micro_period"])
        assert int(ab["n_clusters"][i]) == int(ai["n_clusters"])
    assert not ab["finite"][3] and int(ab["micro_period"][3]) == 0


# ------------------------------------------------------------------ crafted gear cases
def test_linear_regime_is_p1_and_matches_closed_form():
    # Always in contact (large load, small TE), κ = 0: a damped linear oscillator forced at Ω,
    # whose steady state is known in closed form; the classifier must say P-1 and the section
    # point must be that steady state.
    Om, z, F, e = 0.7, 0.05, 5.0, 0.3
    m = gj.Model(Zp=5, Zg=7, Omega=Om, zeta=z, Fm=F, kappa=(), e=(e,), psi=(0.0,),
                 delta_p=np.zeros(5), delta_g=np.zeros(7))
    mo = gj.classify(m, jnp.array([F + 1.0, 0.0]), n_transient=300, n_keep=64)
    assert mo.label == "P-1" and int(mo.n_clusters) == 1
    assert np.allclose(mo.contact, [1.0, 0.0, 0.0]) and float(mo.impacts) == 0.0
    # x'' + 2ζx' + x = F + 1 + e cos Ωτ  →  x = F + 1 + Re(e e^{iΩτ} / (1 − Ω² + 2iζΩ))
    H = e / (1 - Om**2 + 2j * z * Om)
    exact = np.array([F + 1.0 + H.real, -Om * H.imag])
    np.testing.assert_allclose(mo.points[0], exact, atol=1e-9)


def test_perfect_pair_p2_confirmed_by_independent_solver():
    m = gj.presets.perfect_p2().nondim()
    mo = gj.classify(m, ICS)
    assert list(mo.label) == ["P-2"] * 4
    assert list(mo.n_clusters) == [2] * 4
    # independent check: the reference solver returns to the point after 2 meshes, not after 1
    y = np.asarray(mo.points[0, 0])
    P = params(m)
    k = mo.first
    y1, _, _ = mesh_map_ref(P, y, k)
    y2, _, _ = mesh_map_ref(P, y1, k + 1)
    assert np.max(np.abs(y2 - y)) < 1e-8
    assert np.max(np.abs(y1 - y)) > 0.1


def test_n1_tight_cluster_scales_with_the_deviation():
    pat = lambda a: gj.pitch.grouped(21, [0.0, a, -a])  # noqa: E731  r = 3
    m1 = _perfect_p1(delta_p=pat(0.02))
    m2 = _perfect_p1(delta_p=pat(0.01))
    assert m1.r == 3
    mo1 = gj.classify(m1, ICS[0])
    mo2 = gj.classify(m2, ICS[0])
    for mo in (mo1, mo2):
        assert mo.label == "N-1" and int(mo.micro_period) == 3 and int(mo.n_clusters) == 1
    # a tight cluster, of a size proportional to the deviation (small-perturbation limit)
    assert float(mo1.cluster_spread) < 0.1
    np.testing.assert_allclose(float(mo1.cluster_spread) / float(mo2.cluster_spread), 2.0,
                               rtol=0.05)
    # and the perfect pair is P-1 at the cluster's centre
    mo0 = gj.classify(_perfect_p1(), ICS[0])
    assert mo0.label == "P-1"
    assert np.max(np.abs(mo2.points[:3] - mo0.points[0])) < 3 * float(mo2.cluster_spread)


def test_n2_two_clusters_and_even_r_example():
    mo3 = gj.classify(gj.presets.grouped_r3().nondim(), ICS)
    assert list(mo3.label) == ["N-2"] * 4
    assert all(int(c) == 2 for c in mo3.n_clusters)
    assert all(list(s) == [3, 3] for s in mo3.cluster_sizes)
    assert mo3[0].macro_points().shape[0] >= 2
    # the two macro points of one period are distinct and lie in different clusters
    ids = mo3[0].cluster_id
    j = np.nonzero((mo3.first + np.arange(len(ids))) % 3 == 0)[0][:2]
    assert ids[j[0]] != ids[j[1]]
    # r even, underlying period 2 (MODEL.md §4): p = r = 6, n = 1, c = 2 clusters of 3
    mo6 = gj.classify(gj.presets.grouped_r6().nondim(), ICS)
    assert list(mo6.label) == ["N-1"] * 4
    assert all(int(p) == 6 for p in mo6.micro_period)
    assert all(list(s) == [3, 3] for s in mo6.cluster_sizes)


@pytest.mark.slow  # heavy (about 40 s); run with -m slow
def test_chaotic_and_diverging_cases():
    m = gj.presets.chaos().nondim()
    mo = gj.classify(m, ICS, n_transient=2000)
    assert list(mo.label) == ["chaos"] * 4
    assert np.all(mo.lyapunov > 5 * mo.lyapunov_error) and np.all(mo.lyapunov > 0.05)
    assert list(gj.classify(m, ICS[:1], n_transient=100, lyapunov=False).label) == ["aperiodic"]
    assert np.all(mo.residual > 1e-2)  # far from any period, not a near miss
    assert np.all(mo.contact[:, 2] > 0.01)  # back-side impacts
    # sensitive dependence, with the independent solver: two states 1e-8 apart separate by
    # orders of magnitude within 60 meshes (a periodic attractor would bring them together)
    y = np.asarray(mo.points[0, 0])
    P = params(m)
    a, b = y.copy(), y + np.array([1e-8, 0.0])
    for k in range(mo.first, mo.first + 60):
        a, _, _ = mesh_map_ref(P, a, k, max_step=0.2)
        b, _, _ = mesh_map_ref(P, b, k, max_step=0.2)
    assert np.linalg.norm(a - b) > 1e-5
    # undamped, in the first parametric-resonance tongue: the amplitude grows without bound
    m = gj.Model(Zp=21, Zg=26, Omega=2.0, zeta=0.0, Fm=0.3, kappa=(0.5,), delta_p=Z21, delta_g=Z26)
    both = gj.classify(m, jnp.array([[10.0, 0.0], [-8.0, 3.0]]))
    assert list(both.label) == ["diverged"] * 2 and list(both.status) == [1, 1]
    # a diverging member does not affect the others of a batch
    mixed = gj.classify(_perfect_p1(),
                        jnp.array([[1.5, 0.0], [jnp.nan, 0.0], [3.0, 0.0], [0.0, 0.0]]))
    assert list(mixed.label) == ["P-1", "diverged", "P-1", "P-1"]


def test_batch_equals_one_at_a_time_and_r_independent_of_omega():
    m = gj.presets.grouped_r6().nondim()
    batch = gj.classify(m, ICS)
    for i in range(len(ICS)):
        one = gj.classify(m, ICS[i])
        assert one.label == batch.label[i]
        for f in ("micro_period", "n_clusters", "residual", "cluster_spread", "impacts"):
            np.testing.assert_array_equal(getattr(one, f), getattr(batch, f)[i])
        np.testing.assert_array_equal(one.points, batch.points[i])
        np.testing.assert_array_equal(one.contact, batch.contact[i])
    for Om in (0.3, 1.7, 2.9):
        assert m.replace(Omega=Om).r == 6
        assert gj.presets.grouped_r6().replace(omega_m=Om * 1e4).nondim().r == 6


def test_presets_show_what_their_docstrings_say():
    one = lambda name: gj.classify(gj.presets.get(name).nondim(),  # noqa: E731
                                   gj.presets.initial_state(gj.presets.get(name)))
    mo = one("neighboring_p2")
    assert (mo.label, mo.r, int(mo.n_clusters), list(mo.cluster_sizes)) == ("N-2", 21, 2, [21, 21])
    macro = mo.macro_points()
    assert np.max(np.abs(macro[0] - macro[2])) < 1e-8 and np.max(np.abs(macro[0] - macro[1])) > 0.1
    mo = one("tight_n1")
    assert (mo.label, mo.r, int(mo.n_clusters)) == ("N-1", 546, 1)
    assert float(mo.cluster_spread) < 0.5
    mo = one("seed")
    assert (mo.label, mo.r) == ("N-1", 546)
    assert one("perfect_p2").label == "P-2"
    assert one("grouped_r3").label == "N-2"
    assert one("chaos").label == "chaos"


def test_poincare_micro_and_macro_agree():
    m = gj.presets.grouped_r3().nondim()
    mic = gj.poincare(m, ICS, 30, 24, "micro")
    mac = gj.poincare(m, ICS, 10, 8, "macro")
    assert mic.points.shape == (4, 24, 2) and mac.points.shape == (4, 8, 2)
    assert mic.first == 30 and mac.first == 30
    np.testing.assert_allclose(mac.points, mic.points[:, ::3], atol=1e-12)
    np.testing.assert_allclose(mac.contact, mic.contact, atol=1e-12)
    one = gj.poincare(m, ICS[1], 10, 8, "macro")
    np.testing.assert_array_equal(one.points, mac.points[1])


def test_motion_save_load_roundtrip(tmp_path):
    mo = gj.classify(gj.presets.grouped_r6().nondim(), ICS)
    path = mo.save(tmp_path / "motion.npz")
    back = gj.Motion.load(path)
    assert list(back.label) == list(mo.label) and back.r == mo.r and back.first == mo.first
    for f in gj.Motion._PER_ITEM:
        if f != "label":
            np.testing.assert_array_equal(np.asarray(getattr(back, f)), np.asarray(getattr(mo, f)))
    assert "N-1" in mo.summary() and mo.counts() == {"N-1": 4}


def test_bad_arguments_name_the_field():
    m = gj.presets.grouped_r6().nondim()
    with pytest.raises(ValueError, match="scale"):
        gj.poincare(m, ICS[0], 10, 10, "meso")
    with pytest.raises(ValueError, match="n_keep"):
        gj.classify(m, ICS[0], n_keep=7)  # < 2 r = 12
    with pytest.raises(ValueError, match="tol"):
        gj.classify(m, ICS[0], tol=0.0)
    with pytest.raises(ValueError, match="n_transient"):
        gj.poincare(m, ICS[0], -1, 10)
    with pytest.raises(ValueError, match="unknown preset"):
        gj.presets.get("nope")


# ------------------------------------------------------------------ diagnostics and figures
def test_spectrum_amplitudes_and_orders():
    spm, n = 32, 42
    tau = np.arange(n * spm) / spm  # in meshes (T = 1 for this synthetic record)
    x = (0.7 * np.cos(2 * np.pi * 1.0 * tau) + 0.2 * np.cos(2 * np.pi * (1 + 2 / 21) * tau + 0.3)
         + 5.0)
    traj = gj.Trajectory(tau=tau, x=x, v=np.zeros_like(x), contact=np.ones(x.size, int),
                         mesh=np.repeat(np.arange(n), spm), status=np.asarray(0))
    s = gj.spectrum(traj, window=None)
    amp = dict(zip(np.round(s.order, 9), s.amplitude))
    assert abs(amp[1.0] - 0.7) < 1e-12 and abs(amp[round(1 + 2 / 21, 9)] - 0.2) < 1e-12
    assert np.sort(s.amplitude)[-3] < 1e-12  # nothing else (the mean was removed)
    h = gj.spectrum(traj)  # Hann: the peak keeps its amplitude on a bin
    assert abs(h.amplitude[np.argmin(np.abs(h.order - 1.0))] - 0.7) < 1e-12
    pin, gear = gj.shaft_orders(21, 26, max_order=1)
    assert len(pin) == 21 and np.isclose(gear[0], 1 / 26)


def test_figures_draw_with_labels():
    import matplotlib.pyplot as plt

    from gearjax import plot

    pair = gj.presets.grouped_r3()
    m = pair.nondim()
    mo = gj.classify(m, ICS[0])
    traj = gj.simulate(m, jnp.asarray(mo.points[0]), 12, 16, start=mo.first)
    spec = gj.spectrum(traj, m)
    fig = plot.identification(mo, traj, spec, m)
    assert "N-2" in fig._suptitle.get_text()
    ax = plot.motion(mo, m, si=True)
    assert "μm" in ax.get_xlabel()
    ax = plot.phase_portrait(traj)
    assert ax.get_ylabel().startswith("x̄'")
    ax = plot.spectrum(spec)
    assert "mesh orders" in ax.get_xlabel()
    with pytest.raises(ValueError, match="one motion"):
        plot.motion(gj.classify(m, ICS[:2]))
    plt.close("all")


def test_slow_transient_is_not_called_quasi_periodic():
    # Always in contact at the edge of the parametric tongue (κ1 = 0.2 ≈ 4ζ, Ω = 2): the
    # leading multiplier is just inside the circle, so after 300 meshes there is no period
    # and λ_max ≈ 0, like a torus. Shooting shows a slow approach to a stable P-1.
    m = gj.Model(Zp=21, Zg=26, Omega=2.0, zeta=0.05, Fm=0.1, kappa=(0.2,), delta_p=Z21, delta_g=Z26)
    y0 = jnp.array([[1.3, 0.05], [1.0, 0.3], [1.6, -0.2], [0.9, 0.0]])
    raw = gj.classify(m, y0, shoot=0)
    fixed = gj.classify(m, y0)
    slow = np.asarray(raw.label) == "QP"
    assert np.any(slow)
    assert set(np.asarray(fixed.label)[slow]) == {"P-1"}
    assert set(np.asarray(fixed.settled_by)[slow]) == {"shooting"}
    # independent of the shooting: much later the same trajectories are nearly periodic-1
    i = int(np.nonzero(slow)[0][0])
    y = jnp.asarray(raw.points[i, -1])
    late = gj.iterate(m, y, 20000, start=raw.first + raw.points.shape[1] - 1, last_only=True).y
    step_late = np.abs(np.asarray(gj.mesh_map(m, late, 0)) - np.asarray(late)).max()
    step_now = np.abs(raw.points[i, -1] - raw.points[i, -2]).max()
    assert step_late < 0.5 * step_now  # still shrinking: an approach, not a torus


def test_large_cluster_sets_kd_path_equals_prims_tree():
    # sets of more than 256 points (neighbouring motions of long combination cycles) go
    # through the KD-tree path; on sets Prim's vectorised tree also takes (p <= 256) both
    # give the same clusters, numbered alike, the same sizes and diameter
    from gearjax._analyses.sections import _clusters_kd, clusters

    rng = np.random.default_rng(7)
    for _ in range(25):
        p, nc = int(rng.integers(20, 256)), int(rng.integers(1, 12))
        x = (rng.uniform(-3, 3, (nc, 2))[rng.integers(0, nc, p)]
             + rng.normal(size=(p, 2)) * rng.uniform(0.005, 0.08))
        thr = float(rng.uniform(0.05, 0.4))
        ids, count, sizes, diam = clusters(x[None], np.array([thr]))
        kd = _clusters_kd(x, thr)
        np.testing.assert_array_equal(ids[0], kd[0])
        assert count[0] == kd[1]
        np.testing.assert_array_equal(sizes[0], kd[2])
        assert diam[0] == pytest.approx(kd[3], rel=1e-12, abs=1e-15)
