"""Lyapunov spectrum of a 4-d linear forced system: every exponent at the QR-iteration rate.

A proportionally damped 2-DOF chain, x'' + C x' + K x = f(t), K = [[2.5, -1.5], [-1.5, 2.5]]
(eigenvalues 1 and 4), C = 0.1 K: two underdamped modes with real parts -0.05 and -0.2, so
the exponents are [-0.05, -0.05, -0.2, -0.2] (the real parts of eig(A), each twice). The
forcing is additive, so the variational equation is y' = A y and the period map's Jacobian
is expm(A T) whatever the state.

The chain is a hard case for the coordinate frame: its mode shapes are real, so the
displacement axes span one direction of each mode plane, and a frame started on the first
two axes meets the slow plane only through rounding (a one-off log deficit ~ ln 1e-16). The
reference is a plain QR iteration of expm(A T) (scipy) from generic orthonormal frames,
with the same transient: its error is O(1/n) (the 2-d mode planes rotate, so the split of
each pair's exponent sum oscillates), and gearjax must be no worse than twice it.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg as sla  # noqa: E402

import gearjax as gj  # noqa: E402

K = np.array([[2.5, -1.5], [-1.5, 2.5]])
C = 0.1 * K
A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K, -C]])
OMEGA = 1.3
T = 2 * np.pi / OMEGA


def _chain(t, y, a):
    x, v = y[:2], y[2:]
    f = jnp.stack([a["F"] * jnp.cos(OMEGA * t), 0.0 * t])
    return jnp.concatenate([v, -jnp.asarray(K) @ x - jnp.asarray(C) @ v + f])


def _qr_iteration(M, Q, n):
    """n steps of Q, R = qr(M Q); (sum of log |diag R|, the last Q)."""
    S = np.zeros(M.shape[0])
    for _ in range(n):
        Q, R = np.linalg.qr(M @ Q)
        S += np.log(np.abs(np.diag(R)))
    return S, Q


def _qr_reference_error(n, transient, frames=8):
    """Per exponent, the largest |error| of the QR iteration over `frames` generic starting
    frames (pushed through `transient` periods first, logs discarded)."""
    M = sla.expm(A * T)
    exact = np.sort(np.linalg.eigvals(A).real)[::-1]
    errs = []
    for seed in range(frames):
        Q = np.linalg.qr(np.random.default_rng(seed).standard_normal((4, 4)))[0]
        Q = _qr_iteration(M, Q, transient)[1]
        errs.append(_qr_iteration(M, Q, n)[0] / (n * T) - exact)
    return np.max(np.abs(errs), axis=0)


@pytest.mark.parametrize("n, transient", [(400, 100), (200, 0)])
def test_linear_chain_exponents_at_the_qr_rate(n, transient):
    exact = np.sort(np.linalg.eigvals(A).real)[::-1]
    np.testing.assert_allclose(exact, [-0.05, -0.05, -0.2, -0.2], atol=1e-12)
    fs = gj.ForcedSystem(_chain, T, {"F": 1.0}, name="2-DOF chain")
    L = gj.lyapunov_spectrum(fs, jnp.array([0.3, 0.0, 0.0, 0.1]), n, transient=transient)
    assert L.status == 0
    err = np.abs(L.exponents - exact)
    ref = _qr_reference_error(n, transient)
    # every exponent, the inner ones of each pair included, at the QR-iteration rate
    assert np.all(err <= 2 * ref + 1e-6), (err, ref)
    # the sum is the trace of A (Liouville), whatever the frame
    np.testing.assert_allclose(L.exponents.sum(), np.trace(A), rtol=0, atol=1e-8)


def test_the_coordinate_frame_is_degenerate_for_this_chain():
    # why the case is hard: from the identity the QR iteration itself is off by ~37/(n T)
    # in exponents 2 and 3 (the second vector reaches the slow plane only through rounding)
    M = sla.expm(A * T)
    n = 400
    S, _ = _qr_iteration(M, np.eye(4), n)
    exact = np.sort(np.linalg.eigvals(A).real)[::-1]
    assert np.abs(S / (n * T) - exact)[1] > 1e-2
