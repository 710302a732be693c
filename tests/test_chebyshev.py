"""Piecewise Chebyshev tables: accurate to their a priori bound, honest about their box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdsef.runtime import chebyshev as cb


def fourier(rng, d, outputs=2, m=200, lengthscale=0.45, weight_scale=0.5):
    A = rng.normal(0.0, 1.0 / lengthscale, (m, d))
    b = rng.uniform(0.0, 2.0 * np.pi, m)
    W = math.sqrt(2.0 / m) * rng.normal(0.0, weight_scale, (outputs, m))
    return W, A, b


def exact(W, A, b, U):
    """F = W cos(A u + b) and −∂F_k/∂u_i at index k·d + i, straight from the features."""
    th = U @ A.T + b
    values = np.cos(th) @ W.T
    minus_grad = np.einsum("nj,kj,ji->nki", np.sin(th), W, A).reshape(len(U), -1)
    return values, minus_grad


@pytest.mark.parametrize("d", [1, 2])
def test_values_within_the_a_priori_bound_and_derivatives_close(d):
    rng = np.random.default_rng(d)
    W, A, b = fourier(rng, d)
    lo, hi = np.full(d, -1.7), np.full(d, 1.3)
    table = cb.tabulate(W, A, b, lo, hi, derivatives=True)
    U = rng.uniform(lo, hi, (5000, d))
    values, inside = cb.evaluate(table, U)
    assert inside.all()
    ref_values, ref_grad = exact(W, A, b, U)
    bound = cb.TOLERANCE * max(1.0, np.abs(W).sum(axis=1).max())
    # the bound is for exact arithmetic; allow the rounding of an m-term sum on top
    assert np.abs(values[:, :2] - ref_values).max() <= bound + 64 * np.finfo(float).eps
    grad_scale = np.abs(ref_grad).max()
    assert np.abs(values[:, 2:] - ref_grad).max() <= 1e-9 * grad_scale


@pytest.mark.parametrize("d", [1, 2])
def test_one_point_agrees_with_the_batch(d):
    rng = np.random.default_rng(10 + d)
    W, A, b = fourier(rng, d, outputs=3)
    table = cb.tabulate(W, A, b, np.full(d, -1.0), np.full(d, 1.0), derivatives=True)
    U = rng.uniform(-1.0, 1.0, (50, d))
    batch, _ = cb.evaluate(table, U)
    one = np.array([cb.evaluate_one(table, u.tolist()) for u in U])
    np.testing.assert_allclose(one, batch, rtol=0, atol=1e-14 * max(1.0, np.abs(batch).max()))


def test_monomial_rows_reproduce_the_chebyshev_series():
    rng = np.random.default_rng(3)
    W, A, b = fourier(rng, 1)
    table = cb.tabulate(W, A, b, [-2.0], [2.0], derivatives=True)
    U = rng.uniform(-2.0, 2.0, (200, 1))
    ref, _ = cb.evaluate(table, U)
    for u, r in zip(U[:, 0], ref):
        q = (u - table.lo[0]) * table.inv_width
        cell = int(q)
        t = 2.0 * (q - cell) - 1.0
        acc = np.zeros(table.n_outputs)
        for row in table.monomials[cell]:  # highest degree first
            acc = acc * t + np.array(row)
        np.testing.assert_allclose(acc, r, rtol=0, atol=1e-12)


def test_derivative_outputs_are_the_interpolants_own_derivatives():
    # What keeps the tabulated flow's Jacobian consistent with the flow itself.
    rng = np.random.default_rng(4)
    W, A, b = fourier(rng, 1)
    table = cb.tabulate(W, A, b, [-1.0], [1.0], derivatives=True)
    width = 1.0 / table.inv_width
    centres = table.lo[0] + width * (np.arange(table.cells[0]) + 0.5)
    h = 1e-5 * width
    plus, _ = cb.evaluate(table, (centres + h)[:, None])
    minus, _ = cb.evaluate(table, (centres - h)[:, None])
    mid, _ = cb.evaluate(table, centres[:, None])
    central = -(plus[:, :2] - minus[:, :2]) / (2 * h)
    np.testing.assert_allclose(mid[:, 2:], central, rtol=0, atol=1e-7 * np.abs(mid[:, 2:]).max())


def test_points_outside_the_box_and_non_finite_points_are_reported():
    rng = np.random.default_rng(5)
    W, A, b = fourier(rng, 2)
    table = cb.tabulate(W, A, b, [-1.0, -1.0], [1.0, 1.0])
    top = np.asarray(table.lo) + np.asarray(table.cells) / table.inv_width
    U = np.array([[0.0, 0.0], [top[0] + 1e-9, 0.0], [0.0, table.lo[1] - 1e-9], [np.nan, 0.0], [np.inf, 0.0]])
    _, inside = cb.evaluate(table, U)
    assert inside.tolist() == [True, False, False, False, False]
    assert cb.evaluate_one(table, [0.0, 0.0]) is not None
    for u in U[1:]:
        assert cb.evaluate_one(table, u.tolist()) is None


def test_a_huge_box_is_capped_around_its_centre():
    rng = np.random.default_rng(6)
    W, A, b = fourier(rng, 1)
    table = cb.tabulate(W, A, b, [-1e6], [1e6 + 2.0])
    assert table.cells[0] <= cb.MAX_CELLS
    centre = table.lo[0] + 0.5 * table.cells[0] / table.inv_width
    assert centre == pytest.approx(1.0, abs=1e-6)
    _, inside = cb.evaluate(table, np.array([[1.0], [1e5]]))
    assert inside.tolist() == [True, False]


def test_bad_requests_are_refused():
    rng = np.random.default_rng(7)
    W, A, b = fourier(rng, 3)
    with pytest.raises(ValueError, match="1 or 2 inputs"):
        cb.tabulate(W, A, b, np.zeros(3), np.ones(3))
    W, A, b = fourier(rng, 1)
    with pytest.raises(ValueError, match="finite"):
        cb.tabulate(W, A, b, [0.0], [np.inf])
