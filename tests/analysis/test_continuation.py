"""The pseudo-arclength continuation engine on problems with known answers."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from granpde.analysis.continuation import (
    END_FRACTION,
    STATUS,
    BandedMatrix,
    ends_early,
    trace,
)

#: the fold of the continuous Bratu problem u'' + lambda e^u = 0, u(0)=u(1)=0
BRATU_FOLD = 3.513830719


def bratu(n: int, kind: str = "banded"):
    """Residual, Jacobian (of the asked kind) and dF/dlambda of Bratu's
    problem with n interior finite-difference points."""
    h = 1.0 / (n + 1)

    def F(u, lam):
        up = np.concatenate([[0.0], u, [0.0]])
        return (up[:-2] - 2 * up[1:-1] + up[2:]) / h**2 + lam * np.exp(u)

    def J(u, lam):
        ab = np.empty((3, n))
        ab[0] = ab[2] = 1.0 / h**2
        ab[1] = -2.0 / h**2 + lam * np.exp(u)
        B = BandedMatrix(1, 1, ab)
        if kind == "banded":
            return B
        if kind == "sparse":
            return B.tosparse().tocsr()
        return B.tosparse().toarray()

    return F, J, lambda u, lam: np.exp(u)


def bratu_theta(lam: float, upper: bool) -> float:
    """theta of the exact Bratu solution: theta = sqrt(2 lam) cosh(theta/4)."""
    from scipy.optimize import brentq

    g = lambda th: th - math.sqrt(2 * lam) * math.cosh(th / 4)  # noqa: E731
    # theta = 4.7987 is the fold
    return brentq(g, 4.7987, 60.0) if upper else brentq(g, 1e-12, 4.7987)


def test_bratu_fold_and_both_sides():
    n = 200
    F, J, Fp = bratu(n)
    r = trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp)
    assert r.success and r.status == 1, r.message
    # one fold, refined; the discrete fold converges to the continuous one
    assert r.folds.size == 1
    assert abs(r.folds[0] - BRATU_FOLD) < 1e-3
    i = r.fold_index[0]
    assert r.p[i] < r.folds[0] and r.p[i + 1] < r.folds[0]
    assert np.all(r.p <= r.folds[0] + 1e-12)
    # both sides: the lower branch at the start, the upper one at the end,
    # both at lambda = 0.5 and each against the exact solution
    assert r.p[0] == 0.5 and r.p[-1] == pytest.approx(0.5, abs=1e-12)
    for u, upper in ((r.z[0], False), (r.z[-1], True)):
        theta = bratu_theta(0.5, upper)
        exact = 2 * math.log(math.cosh(theta / 4))  # u(1/2)
        assert u.max() == pytest.approx(exact, rel=1e-3)
    assert r.z[-1].max() > 5 > 0.2 > r.z[0].max()
    # every point solves the discrete problem
    for u, lam in zip(r.z, r.p, strict=True):
        assert np.max(np.abs(F(u, lam))) < 1e-6
    # the arclength grows
    assert np.all(np.diff(r.arclength) > 0)


def test_bratu_fold_converges_at_second_order():
    folds = []
    for n in (100, 200):
        F, J, Fp = bratu(n)
        folds.append(trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp).folds[0])
    e100, e200 = (abs(f - BRATU_FOLD) for f in folds)
    assert 3.5 < e100 / e200 < 4.5


@pytest.mark.parametrize("kind", ["dense", "sparse"])
def test_jacobian_kinds_agree(kind):
    n = 50
    F, Jb, Fp = bratu(n, "banded")
    ref = trace(F, Jb, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp)
    F, J, Fp = bratu(n, kind)
    r = trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp)
    assert r.p.size == ref.p.size
    np.testing.assert_allclose(r.p, ref.p, atol=1e-10)
    np.testing.assert_allclose(r.folds, ref.folds, atol=1e-10)


def test_finite_difference_dresidual_dp():
    n = 50
    F, J, Fp = bratu(n)
    exact = trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp)
    approx = trace(F, J, np.zeros(n), 0.5, 4.0)
    assert approx.folds[0] == pytest.approx(exact.folds[0], abs=1e-8)


def circle():
    """z^2 + p^2 = 1: a closed-form branch with folds at p = +-1."""
    F = lambda z, p: np.array([z[0] ** 2 + p**2 - 1.0])  # noqa: E731
    J = lambda z, p: np.array([[2.0 * z[0]]])  # noqa: E731
    Fp = lambda z, p: np.array([2.0 * p])  # noqa: E731
    return F, J, Fp


def test_closed_form_branch_circle():
    F, J, Fp = circle()
    # start on the lower half at p = -0.5 (the guess is corrected first)
    r = trace(F, J, [-0.8], -0.5, 2.0, dresidual_dp=Fp, bounds=(-0.5, 2.0))
    assert r.status == 1, r.message
    # every point on the circle
    np.testing.assert_allclose(r.z[:, 0] ** 2 + r.p**2, 1.0, atol=1e-12)
    # it went round the fold at p = 1 onto the upper half and back to -0.5
    assert r.folds == pytest.approx([1.0], abs=1e-8)
    assert abs(r.fold_z[0, 0]) < 1e-4
    assert r.z[0, 0] < 0 < r.z[-1, 0]
    assert r.p[-1] == pytest.approx(-0.5, abs=1e-14)
    # the arclength is the angle swept: exact for circular arcs
    angle = np.unwrap(np.arctan2(r.z[:, 0], r.p))
    np.testing.assert_allclose(r.arclength, np.abs(angle - angle[0]), atol=1e-9)
    assert r.arclength[-1] == pytest.approx(2 * math.acos(-0.5), abs=1e-9)
    fold_angle = abs(0.0 - angle[0])
    assert r.fold_arclength[0] == pytest.approx(fold_angle, abs=1e-6)
    # the tangents are unit vectors tangent to the circle
    np.testing.assert_allclose(np.hypot(r.tangent[:, 0], r.tangent[:, 1]), 1.0)
    np.testing.assert_allclose(
        r.tangent[:, 0] * r.z[:, 0] + r.tangent[:, 1] * r.p, 0.0, atol=1e-10
    )


def test_reaches_stop_exactly():
    F, J, Fp = circle()
    r = trace(F, J, [-0.8], -0.5, 0.9, dresidual_dp=Fp)
    assert r.status == 0 and r.success
    assert r.p[-1] == 0.9
    assert r.z[-1, 0] == pytest.approx(-math.sqrt(1 - 0.81), abs=1e-12)
    assert r.folds.size == 0


def test_failure_keeps_last_good_point():
    F0, J, Fp = circle()

    def F(z, p):  # the residual is not defined beyond p = 0.3
        return np.full(1, np.nan) if p > 0.3 else F0(z, p)

    r = trace(F, J, [-0.8], -0.5, 0.9, dresidual_dp=Fp)
    assert not r.success and r.status == 3
    assert r.p.size >= 2 and r.p[-1] <= 0.3
    assert r.z.shape == (r.p.size, 1)
    assert f"after p={r.p[-1]:.10g}" in r.message
    assert r.message.startswith(STATUS[3])


def test_start_failure():
    F, J, Fp = circle()
    r = trace(F, J, [0.5], 2.0, 3.0, dresidual_dp=Fp)  # no solution at p = 2
    assert r.status == 4 and not r.success and r.p.size == 0
    assert "p=2" in r.message


def test_max_points():
    F, J, Fp = circle()
    r = trace(F, J, [-0.8], -0.5, 0.9, dresidual_dp=Fp, max_points=3)
    assert r.status == 2 and not r.success and r.p.size == 3


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"step": -1.0}, "step"),
        ({"step": True}, "step=True"),  # a bool is not a step (was taken as 1.0)
        ({"max_points": 1}, "max_points"),
        ({"max_points": True}, "max_points=True"),
        ({"bounds": (0.0, 0.5)}, "bounds"),
        ({"step": 1.0, "max_step": 0.1}, "max_step"),
    ],
)
def test_bad_arguments(kw, word):
    F, J, Fp = circle()
    with pytest.raises(ValueError, match=word):
        trace(F, J, [-0.8], -0.5, 0.9, **kw)


def test_same_start_and_stop():
    F, J, _ = circle()
    with pytest.raises(ValueError, match="p0"):
        trace(F, J, [-0.8], 0.5, 0.5)


def test_banded_matrix_layout():
    A = np.array([[1.0, 2, 0, 0], [3, 4, 5, 0], [0, 6, 7, 8], [0, 0, 9, 10]])
    ab = np.zeros((3, 4))
    for i in range(4):
        for j in range(4):
            if abs(i - j) <= 1:
                ab[1 + i - j, j] = A[i, j]
    np.testing.assert_array_equal(BandedMatrix(1, 1, ab).tosparse().toarray(), A)
    assert sp.issparse(BandedMatrix(1, 1, ab).tosparse())


def test_callback_stops_and_direction_restarts():
    F, J, Fp = circle()
    seen = []

    def stop_at_fold_side(z, p):
        seen.append(p)
        return z[0] > 0.3  # past the fold, on the upper half

    r = trace(
        F,
        J,
        [-0.8],
        -0.5,
        2.0,
        dresidual_dp=Fp,
        bounds=(-0.5, 2.0),
        callback=stop_at_fold_side,
    )
    assert r.status == 5 and not r.success and r.z[-1, 0] > 0.3
    assert seen == list(r.p) and r.folds.size == 1
    # go on from the last point, now with p decreasing
    r2 = trace(
        F, J, r.z[-1], r.p[-1], 2.0, dresidual_dp=Fp, bounds=(-0.5, 2.0), direction=-1
    )
    assert r2.status == 1 and r2.p[-1] == pytest.approx(-0.5)
    assert np.all(np.diff(r2.p) < 0) and r2.folds.size == 0
    with pytest.raises(ValueError, match="direction"):
        trace(F, J, [-0.8], -0.5, 0.9, direction=0)


def test_residual_undefined_beyond_the_stop_value():
    # F is defined only for p <= 1 (like an angle up to 90 degrees): the last
    # point lies exactly at p = 1, and dF/dp there is one-sided
    def F(z, p):
        return np.array([np.nan]) if p > 1.0 else np.array([z[0] - math.sqrt(2.0 - p)])

    J = lambda z, p: np.array([[1.0]])  # noqa: E731
    r = trace(F, J, [1.2], 0.0, 1.0)
    assert r.status == 0 and r.p[-1] == 1.0
    assert r.z[-1, 0] == pytest.approx(1.0, abs=1e-12)
    # the tangent at p = 1: (dz/dp, 1) with dz/dp = -1 / (2 sqrt(1)), normalised
    t = r.tangent[-1]
    assert t[0] / t[1] == pytest.approx(-0.5, rel=1e-6)


class _Factored:
    """A Jacobian given as a factorisation: only ``solve`` is available."""

    def __init__(self, A):
        from scipy.sparse.linalg import splu

        self.lu = splu(sp.csc_matrix(A))

    def solve(self, b):
        return self.lu.solve(b)


def test_jacobian_as_a_factorisation():
    # the bordered systems by block elimination give the same branch
    n = 50
    F, J, Fp = bratu(n)
    ref = trace(F, J, np.zeros(n), 0.5, 3.0, dresidual_dp=Fp)
    r = trace(
        F,
        lambda u, lam: _Factored(J(u, lam).tosparse()),
        np.zeros(n),
        0.5,
        3.0,
        dresidual_dp=Fp,
    )
    assert r.status == 0 and r.p.size == ref.p.size
    np.testing.assert_allclose(r.z, ref.z, atol=1e-10)


def test_chord_correctors_trace_the_same_branch():
    n = 50
    F, J, Fp = bratu(n)
    ref = trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp)
    r = trace(F, J, np.zeros(n), 0.5, 4.0, dresidual_dp=Fp, reuse=True)
    assert r.status == 1
    assert r.folds == pytest.approx(ref.folds, abs=1e-8)
    for u, lam in zip(r.z, r.p, strict=True):
        assert np.max(np.abs(F(u, lam))) < 1e-6


def test_stop_just_below_a_fold_ends_at_its_first_crossing():
    """stop 1e-4 below the fold of z^3 - z + p = 0 (p_f = 2 / (3 sqrt 3)) is
    crossed and crossed back within one step round the fold: the branch
    ended on the far side, at z = -1.1547 with status 0 (issue 27). Now it
    ends at the first crossing, z = 0.585 (the upper root at that p)."""

    def F(z, p):
        return np.array([z[0] ** 3 - z[0] + p])

    def J(z, p):
        return np.array([[3 * z[0] ** 2 - 1]])

    stop = 2 / (3 * np.sqrt(3)) - 1e-4
    res = trace(F, J, np.array([1.3]), -1.0, stop)
    assert res.status == 0
    assert res.p[-1] == stop
    # the upper of the two roots near the fold (z_f = 1/sqrt(3) = 0.577)
    assert res.z[-1][0] == pytest.approx(0.58493, abs=1e-4)
    assert abs(F(res.z[-1], stop)[0]) < 1e-10
    # every point before the last is below stop: the fold was not passed
    assert np.all(np.asarray(res.p)[:-1] < stop)


@pytest.mark.parametrize("c", [1.0, 100.0, 1e4])
def test_arclength_scales_with_the_size_of_z(c):
    """The S-curve (z / c)^3 - z / c = p through both folds, z scaled by c:
    the same 25 points for every c (before: 23, 324 and, at c = 1e4,
    max_points = 500 before the first fold, status 2)."""

    def F(z, p):
        return np.array([(z[0] / c) ** 3 - z[0] / c - p])

    def J(z, p):
        return np.array([[3 * z[0] ** 2 / c**3 - 1 / c]])

    res = trace(F, J, np.array([-1.5 * c]), -1.875, 1.875)
    assert res.status == 0
    assert res.z[-1][0] / c == pytest.approx(1.5, abs=1e-9)
    np.testing.assert_allclose(
        np.sort(res.folds), [-2 / (3 * np.sqrt(3)), 2 / (3 * np.sqrt(3))], atol=1e-9
    )
    assert len(res.p) < 60


def test_end_rule():
    # the one rule of trace and of the fast part: the end at once where it is
    # closer than a third of the next step (either sign of the step)
    assert END_FRACTION == pytest.approx(1 / 3)
    assert ends_early(0.0013, 0.083) and ends_early(0.15, -0.5)
    assert not ends_early(0.17, 0.5) and not ends_early(-0.1, 0.5)


def test_step_control_by_the_corrector_iterations():
    # ds times TARGET_NEWTON / its within [1/2, MAX_GROWTH]: 1.5 after up to
    # three iterations (the old factor), 5/4 after four, kept at five,
    # shortened after more, halved at most
    from granpde.analysis.continuation import (
        MAX_GROWTH,
        TARGET_NEWTON,
        step_factor,
    )

    assert (TARGET_NEWTON, MAX_GROWTH) == (5, 1.5)
    assert [step_factor(k, 0, False) for k in (1, 3, 4, 5, 6, 10, 20)] == [
        1.5,
        1.5,
        1.25,
        1.0,
        5 / 6,
        0.5,
        0.5,
    ]
    # with reuse, as before: 1.5 after a corrector without factorisation
    assert step_factor(8, 0, True) == 1.5 and step_factor(2, 1, True) == 1.0


def test_result_step_is_the_next_step():
    # a linear branch: every corrector converges in one iteration, so the
    # step grows by 1.5 a point up to max_step; the result's step is the one
    # the trace would take next (max_points ends it before the stop value)
    def F(z, p):
        return np.array([z[0] - 2.0 * p])

    def J(z, p):
        return np.array([[1.0]])

    res = trace(F, J, [0.0], 0.0, 100.0, step=0.01, max_step=1.0, max_points=5)
    assert res.status == 2
    # the weighted norm of a step along (2, 1)/sqrt(5): dp = ds / sqrt(5)
    np.testing.assert_allclose(
        np.diff(res.p), 0.01 * 1.5 ** np.arange(4) / math.sqrt(5), rtol=1e-9
    )
    assert res.step == pytest.approx(0.01 * 1.5**4, rel=1e-12)
