"""The structure the collocation meshes are fitted to (``collocation/adapt.py``,
issue 28): the model's phi'', the corners of phi, the pole of h(phi) beyond a
wall, and the levels they save (``docs/steady.md``, "Mesh")."""

from __future__ import annotations

import numpy as np
import pytest

from granpde import Params
from granpde.core import model
from granpde.steady import collocation as C
from granpde.steady.collocation import adapt
from granpde.studies.cases import FIGURE_CASES

#: strong normal stresses at a steep angle: 2 M1 + M2 = c at alpha = 80 (the
#: defaults' split M1 = c, M2 = -c), the rest the base case
STRONG = {c: Params(M1=float(c), M2=-float(c), alpha_deg=80.0) for c in (200, 1000)}


def cold(p: Params):
    """(problem, z) of the cold solve on the uniform mesh (the first level)."""
    problem = C.make_problem(p, C.Mesh(np.linspace(-1.0, 1.0, 9), 12))
    z = C.newton(problem, C.first_guess(problem, p), p, max_iterations=20)
    return problem, z


def test_model_curvature_is_the_second_derivative_of_phi():
    """phi'' from the slopes' directional difference equals the second
    derivative of the converged profile (finite differences on 40001 points):
    measured 67.16 against 67.18 at the base case's corner, the largest
    difference at the nodes 0.18 % of the peak (mostly the finite
    differences' own error); the slopes are Problem.slopes' bitwise."""
    p = Params()
    sol = C.solve_z(p, 1e-12)
    R, w, phi, c1, c2 = sol.problem.split(sol.z)
    d2U, slope, curv = adapt._curvature(w, phi, model.coefficients(p))
    np.testing.assert_array_equal(slope, sol.problem.slopes(sol.z)[1])
    np.testing.assert_array_equal(d2U, sol.problem.slopes(sol.z)[0])
    y = np.linspace(-1.0, 1.0, 40001)
    fd = np.gradient(np.gradient(sol.problem.profiles(sol.z, y)[1], y), y)
    at_nodes = np.interp(sol.problem.mesh.nodes, y, fd)
    top = np.max(np.abs(fd))
    assert np.max(np.abs(curv - at_nodes)) < 1e-2 * top
    assert np.max(np.abs(curv)) == pytest.approx(top, rel=1e-2)


@pytest.mark.parametrize("name", ["fig9_G5", "fig2"])
def test_cold_corner_curvature_is_near_the_converged_one(name):
    """On the cold mesh (8 elements of degree 12) the corner's width from the
    model's |phi''| is within 12 % of the converged one (G = 5: 0.0084
    against 0.0074; the spectral derivative of the cold phi' gave 0.0155, and
    the fitted mesh needed two more levels), its position within 2 % of it."""
    p = FIGURE_CASES[name]
    problem, z = cold(p)
    sol = C.solve_z(p, 1e-12)
    (yc, wc) = adapt._corners(
        problem, z, p, model.coefficients(p), curvature(problem, z, p)
    )[0]
    (yf, wf) = adapt._corners(
        sol.problem, sol.z, p, model.coefficients(p), curvature(sol.problem, sol.z, p)
    )[0]
    assert abs(yc - yf) < 0.1 * wf
    assert 0.8 < wf / wc <= 1.0


def curvature(problem, z, p):
    R, w, phi, c1, c2 = problem.split(z)
    return adapt._curvature(w, phi, model.coefficients(p))[2]


def test_every_sharp_corner_is_found_on_the_cold_mesh():
    """2 M1 + M2 = 1000 at alpha = 80 has four corners (phi'' -250 and -206
    where the plateaus meet the falling part, 20 near each wall): the cold
    mesh finds all four within a width of the converged ones. With the
    largest alone the refinement split one element per level: 11 levels,
    now 3."""
    p = STRONG[1000]
    problem, z = cold(p)
    sol = C.solve_z(p)
    found = adapt._features(problem, z, p)
    final = adapt._features(sol.problem, sol.z, p)
    assert len(found) == len(final) == 5  # four corners and the velocity peak
    for (a, wa), (b, wb) in zip(found[:4], final[:4], strict=True):
        assert abs(a - b) < wb and 1 / 3 < wa / wb < 3
    assert sol.levels == 3
    # and the mesh has an edge at each corner
    edges = sol.problem.mesh.edges
    for b, _ in final[:4]:
        assert np.min(np.abs(edges - b)) < 0.5 * _


def test_a_pole_beyond_the_top_wall_grades_the_mesh_towards_it():
    """Fig. 5: phi = 0.618 at the top, rising at 0.81 towards phi_c = 0.68,
    the pole of h(phi) at 1.05 + 0.021i; its first-order position from the
    cold mesh, 1.077 + 0.019i, gives a feature at the wall of width 0.079.
    The top element was 0.21 long and the one that needed a fourth level."""
    p = FIGURE_CASES["fig5"]
    problem, z = cold(p)
    walls = [f for f in adapt._features(problem, z, p) if f[0] == 1.0]
    assert len(walls) == 1
    assert 0.06 < walls[0][1] < 0.1
    sol = C.solve_z(p)
    assert sol.levels == 3
    edges = sol.problem.mesh.edges
    assert 1.0 - edges[-2] < 0.1
    # the base case: phi far from phi_c at both walls, no such feature
    base = cold(Params())
    assert not [f for f in adapt._features(*base, Params()) if abs(f[0]) == 1.0]


@pytest.mark.parametrize(
    "name", [*FIGURE_CASES, "c200", "c1000"], ids=[*FIGURE_CASES, "c200", "c1000"]
)
def test_figure_cases_and_strong_normal_stresses_take_three_levels(name):
    """Cold, fitted, the estimate: three levels for every figure case and for
    2 M1 + M2 up to 1000 at alpha = 80 (before: Fig. 5, fig4_c30, fig10 4,
    fig9_G5 5, 2 M1 + M2 = 200 7, 1000 11), the estimate below tol and the
    profiles within twice it of a finer solve (tol 1e-12, then degree + 8 on
    its edges; measured: the error 0.72-1.06 times the estimate)."""
    p = STRONG[int(name[1:])] if name in ("c200", "c1000") else FIGURE_CASES[name]
    sol = C.solve_z(p)
    assert sol.levels == 3
    assert sol.error_estimate <= 1e-10
    ref = C.solve_z(p, 1e-12)
    fine = C.make_problem(
        p, C.Mesh(ref.problem.mesh.edges, ref.problem.mesh.degree + 8)
    )
    zf = C.newton(fine, ref.problem.transfer(ref.z, fine), p)
    y = np.linspace(-1.0, 1.0, 2001)
    U, phi = sol.problem.profiles(sol.z, y)
    Ur, phir = fine.profiles(zf, y)
    err = max(np.max(np.abs(U - Ur)) / np.max(np.abs(Ur)), np.max(np.abs(phi - phir)))
    assert err <= max(2 * sol.error_estimate, 1e-12)


def test_graded_edges_leave_no_sliver_at_a_wall():
    """The base case's corner (-0.1906, width 0.0145) graded by 3: its edge
    at 0.9858 left a 0.014 element beside one of 0.40 (the round-off plateau
    of tol = 1e-16 at 1.1e-13 instead of 2e-14); such an edge is dropped."""
    mesh = adapt.make_mesh([(-0.1906, 0.0145), (0.3316, 0.25)], 16)
    h = np.diff(mesh.edges)
    assert h[-1] > 0.1 and h[0] > 0.1
    assert -0.1906 in mesh.edges and 0.3316 in mesh.edges
