"""Meshes fitted to the collocation solution, and the parts of its error estimate.

The features an element edge should go to (the corner of phi, the velocity
peak: :func:`_features`), the meshes graded away from them
(:func:`make_mesh`) and split across an exponentially dilute layer
(:func:`_split_dilute`), the per-element decay of the Chebyshev coefficients
(:func:`_tails`, :func:`_needed_degree`), and the two parts of the error
estimate: the difference to degree + 4 per element
(:func:`element_differences`) and the round-off part
(:func:`roundoff_estimate`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ...core import model
from ...core.errors import CollocationError
from ...core.norms import combined_error, profile_error
from ...core.params import Params
from .element import (
    Mesh,
    _evaluate,
    _on_elements,
    _resampling,
    _to_chebyshev,
    reference_element,
)
from .kernels import _curvature_kernel, _root
from .problem import Problem, first_guess

__all__ = [
    "make_mesh",
    "element_differences",
    "roundoff_estimate",
    "compile_outside_march",
]


#: element sizes: at most this anywhere, graded by this ratio away from a feature
_H_MAX = 0.5
_GRADING = 3.0
#: samples per node interval at which :func:`_corners` searches a peak of
#: |phi''| between the neighbours of a node where it is locally largest, and
#: at most this many such nodes (the largest)
_SAMPLES = 8
_CANDIDATES = 8
#: a further corner of phi counts where its |phi''| is at least this share of
#: the largest (and above :data:`_MIN_CURVATURE`) and it is narrower than
#: :data:`_SHARP`: with 2 M1 + M2 = 200 at alpha = 80 phi has two corners
#: (|phi''| 59 and 41), at 1000 four (245, 184 and two near-wall ones, 20)
_SHARE = 0.05
_MIN_CURVATURE = 1.0
_SHARP = 0.1
#: the relative step of the directional difference of the slopes in
#: :func:`_curvature`
_STEP = 1e-6


def _curvature(
    w: np.ndarray, phi: np.ndarray, coef: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U'', phi', phi'') of the model at the states (w, phi)
    (:func:`~granpde.steady.collocation.kernels._curvature_kernel`).

    U'' and phi' are the slopes of the balances (``Problem.slopes``'s
    formula); phi'' is their directional difference along (U'', phi'), the
    derivative of phi' along the solution. A function of the local state, it
    is not the spectral derivative of an unresolved element: on the cold
    mesh (8 elements of degree 12) it finds the corners' curvature within
    12 % of the converged one (G = 5: -237 against -269, where the spectral
    derivative said -110) and none of the spurious peaks the derivative's
    jumps put at element edges.
    """
    out = np.empty((3, w.size))
    _curvature_kernel(
        np.ascontiguousarray(w), np.ascontiguousarray(phi), coef, _STEP, out
    )
    return out[0], out[1], out[2]


def _corners(
    problem: Problem, z: np.ndarray, params: Params, coef, node_curv: np.ndarray
) -> list:
    """(position, width) of each corner of phi: the largest peak of |phi''|
    (where the packed plateau meets the falling part, width |phi'| / |phi''|,
    about 4 / S) and the further sharp ones (:data:`_SHARE`).

    Each is searched between the neighbours of a node where |phi''|
    (``node_curv``, at the nodes) is locally largest, at _SAMPLES points per
    node interval of the interpolated state, the position the vertex of the
    parabola through the largest sample and its neighbours
    (:func:`_peak_kernel`).
    """
    g = np.abs(node_curv)
    top = float(np.max(g))
    if not top > _MIN_CURVATURE:
        return []
    inner = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] > g[2:])) + 1
    # below the share at the nodes too: a node may miss a narrow peak's top
    inner = inner[g[inner] >= 0.5 * max(_SHARE * top, _MIN_CURVATURE)]
    inner = inner[np.argsort(-g[inner])][:_CANDIDATES]
    if inner.size == 0:
        return []
    peaks = _peak_search(problem, z, coef, inner)
    peaks = peaks[np.argsort(-peaks[:, 0])]
    top = peaks[0, 0]
    out = []
    for gc, yc, sc in peaks.tolist():
        if gc < max(_SHARE * top, _MIN_CURVATURE):
            break
        width = min(max(sc / gc, 0.25 / params.S), 0.25)
        if out and width > _SHARP:
            continue
        if any(abs(yc - a) < 2.0 * max(width, b) for a, b in out):
            continue
        if -1.0 < yc < 1.0:
            out.append((yc, width))
    return sorted(out)


def _peak_search(problem: Problem, z: np.ndarray, coef, cand: np.ndarray) -> np.ndarray:
    """:func:`_peak_kernel` at the candidate nodes ``cand`` of the state z:
    one row (largest |phi''|, its position, |phi'| there) per candidate."""
    mesh = problem.mesh
    x, _, bw = reference_element(mesh.degree)
    R, w, phi, c1, c2 = problem.split(z)
    out = np.empty((cand.size, 3))
    _peak_kernel(
        mesh.edges,
        mesh.nodes,
        mesh.degree,
        x,
        bw,
        np.vstack([w, phi]),
        cand,
        _SAMPLES,
        coef,
        _STEP,
        out,
    )
    return out


@numba.njit(cache=True)
def _peak_kernel(edges, nodes, p, x, bw, values, cand, samples, coef, step, out):
    """The search of :func:`_corners`: for each candidate node cand[i],
    2 samples + 1 points from node cand[i] - 1 to cand[i] + 1, the state
    (w, phi) = values there interpolated, phi'' of the model
    (:func:`~granpde.steady.collocation.kernels._curvature_kernel`); out[i]
    = (largest |phi''|, the vertex of the parabola through it and its
    neighbours, |phi'| there)."""
    n = 2 * samples + 1
    y = np.empty(cand.size * n)
    for i in range(cand.size):
        lo, hi = nodes[cand[i] - 1], nodes[cand[i] + 1]
        for q in range(n):
            y[i * n + q] = lo + (hi - lo) * q / (n - 1)
    v = np.empty((2, y.size))
    _evaluate(edges, p, x, bw, values, y, v)
    c = np.empty((3, y.size))
    _curvature_kernel(v[0], v[1], coef, step, c)
    for i in range(cand.size):
        j = i * n + 1
        for q in range(i * n + 1, i * n + n - 1):
            if abs(c[2, q]) > abs(c[2, j]):
                j = q
        a, b, d = abs(c[2, j - 1]), abs(c[2, j]), abs(c[2, j + 1])
        den = a - 2.0 * b + d
        shift = 0.5 * (a - d) / den if den < 0.0 else 0.0
        out[i, 0] = b
        out[i, 1] = y[j] + shift * (y[j + 1] - y[j])
        out[i, 2] = abs(c[1, j])


def _wall_poles(problem: Problem, z: np.ndarray, params: Params, slope) -> list:
    """(wall, width) where the pole of h(phi) nearest a wall lies just
    beyond it: phi at the wall a few 1 / S below (or above) phi_c and rising
    (falling) towards it. Fig. 5 (2 M1 + M2 = 100, alpha = 80): phi = 0.618
    at the top, phi' = 0.81, the pole (where S (phi - phi_c) = i pi / 2) at
    1.05 + 0.021i; the top element, 0.21 long, converged as 3.1^-p. Its
    first-order position y* = wall + (phi_c + i pi / (2 S) - phi) / phi'
    (at the wall) is within 0.03 of it on the cold mesh; the elements are
    graded from the wall with the first as long as |y* - wall|."""
    out = []
    phi = problem.split(z)[2]
    target = params.phi_c + 1j * math.pi / (2.0 * params.S)
    for j, wall, side in ((0, -1.0, -1.0), (-1, 1.0, 1.0)):
        if slope[j] == 0.0 or not math.isfinite(slope[j]):
            continue
        step = (target - phi[j]) / slope[j]
        if side * step.real > 0.0 and abs(step) < 0.25:
            out.append((wall, max(abs(step), 0.25 / params.S)))
    return out


def _features(
    problem: Problem, z: np.ndarray, params: Params
) -> list[tuple[float, float]]:
    """(position, width) of the places an element edge should go.

    The corners of phi (:func:`_corners`), the poles of h(phi) just beyond a
    wall (:func:`_wall_poles`) and, last, with shear thinning, the peak of U
    where U' = 0 and Pi(|U'|) is not smooth (width 1 / (k |U''|)).
    """
    mesh = problem.mesh
    p = mesh.degree
    x, _, bw = reference_element(p)
    R, w, phi, c1, c2 = problem.split(z)
    coef = model.coefficients(params)
    d2U, slope, curv = _curvature(w, phi, coef)
    out = _corners(problem, z, params, coef, curv)
    out += _wall_poles(problem, z, params, slope)
    if params.k > 0 and params.B32 > 0 and params.g_x > 0:
        s = np.flatnonzero(np.sign(w[1:]) != np.sign(w[:-1]))
        if s.size:
            j = int(s[0])
            yn = mesh.nodes
            ww = np.ascontiguousarray(w).reshape(1, -1)
            m = _root(mesh.edges, p, x, bw, ww, yn[j], yn[j + 1])
            curvU = abs(float(mesh.evaluate(d2U, np.array([m]))[0]))
            width = min(0.25, 1.0 / (params.k * max(curvU, 1e-300)))
            out.append((float(m), max(width, 1e-6)))
    return out


def make_mesh(features: list[tuple[float, float]], degree: int) -> Mesh:
    """Edges at each feature, graded geometrically away from it; walls as edges."""
    edges = {-1.0, 1.0}
    for yc, width in features:
        edges.add(yc)
        d = width
        while d < 2.0:
            # a graded edge nearer a wall than a third of its distance to
            # the feature would leave a sliver beside an element up to
            # _GRADING times longer (the base case: 0.014 at the top beside
            # 0.40, whose round-off plateau at tol = 1e-16 was 1.1e-13)
            for e in (yc - d, yc + d):
                if 1.0 - abs(e) >= d / _GRADING:
                    edges.add(e)
            d *= _GRADING
    e = sorted(edges)
    # drop edges closer than a quarter width to a wall (a sliver element)
    tiny = 0.25 * min(w for _, w in features) if features else 0.0
    keep = [e[0]]
    for v in e[1:-1]:
        if v - keep[-1] > tiny:
            keep.append(v)
    if len(keep) > 1 and 1.0 - keep[-1] < 1e-12:
        keep.pop()
    keep.append(1.0)
    # cap the element size
    out = [-1.0]
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        n = math.ceil((b - a) / _H_MAX - 1e-12)
        out.extend(a + (b - a) * i / n for i in range(1, n + 1))
    out[-1] = 1.0
    return Mesh(np.array(out), degree)


#: the largest drop of ln(phi) across one element where phi is small (below)
_LOG_DROP = 6.0
#: phi below this (relative to its maximum) counts as the dilute layer
_DILUTE = 1e-4


def _split_dilute(mesh: Mesh, problem: Problem, z: np.ndarray) -> Mesh:
    """mesh with the elements of an exponentially dilute layer split so that
    ln(phi) falls by at most _LOG_DROP across each.

    With weak compaction pressure and strong gravity (Bp = -0.1, G = 10,
    N = 0.5: phi ~ 1e-18 at the top, falling e-fold in 0.01) R there is the
    difference of the element's left edge value and phi's integral: over an
    element where R falls by e^40, all its digits cancel, the top's tiny
    stresses c1, c2 (which set U' there, O(1)) were noise, and Newton stalled.
    Elements over which R falls by at most e^6 lose at most 3 digits.
    """
    phi = problem.split(z)[2]
    top = float(np.max(phi))
    if not top > 0 or float(np.min(phi)) > _DILUTE * top:
        return mesh
    edges = [float(mesh.edges[0])]
    for a, b in zip(mesh.edges[:-1], mesh.edges[1:], strict=True):
        y = np.linspace(a, b, 33)
        v = problem.mesh.evaluate(phi[None, :], y)[0]
        v = np.maximum(v, 1e-300 * top)
        lo = float(np.min(v))
        if lo < _DILUTE * top:
            drop = float(np.max(np.log(v)) - np.log(lo))
            n = min(math.ceil(drop / _LOG_DROP - 1e-12), 64)
            edges.extend(a + (b - a) * i / n for i in range(1, n))
        edges.append(float(b))
    if len(edges) == mesh.edges.size:
        return mesh
    return Mesh(np.array(edges), mesh.degree)


def _tails(problem: Problem, z: np.ndarray) -> np.ndarray:
    """Per element, the size of the last two Chebyshev coefficients of phi and
    of h w / max|U| (w's share of U's error): how well the element resolves
    its own part of the solution."""
    p = problem.mesh.degree
    C = _to_chebyshev(p)
    R, w, phi, c1, c2 = problem.split(z)
    umax = float(np.max(np.abs(problem.velocity(z))))
    h = np.diff(problem.mesh.edges)
    cphi = C @ problem._element_values(phi).T
    cw = C @ problem._element_values(w).T
    tail = np.max(np.abs(cphi[-2:]), axis=0)
    if umax > 0:
        tail = np.maximum(tail, h * np.max(np.abs(cw[-2:]), axis=0) / umax)
    return tail


def _needed_degree(problem: Problem, z: np.ndarray, tol: float) -> np.ndarray:
    """Per element, the degree at which the Chebyshev coefficients of phi and
    h w / max|U| (as in :func:`_tails`) fall below tol / 10, extrapolated
    geometrically from their envelope between degree p / 2 and p - 1 (the
    last one is excluded: at odd/even alternation it can be near zero).
    """
    p = problem.mesh.degree
    C = _to_chebyshev(p)
    R, w, phi, c1, c2 = problem.split(z)
    umax = float(np.max(np.abs(problem.velocity(z))))
    h = np.diff(problem.mesh.edges)
    coef = np.abs(C @ problem._element_values(phi).T)
    if umax > 0:
        coef = np.maximum(coef, h * np.abs(C @ problem._element_values(w).T) / umax)
    # envelope: the largest coefficient from degree n on
    env = np.maximum.accumulate(coef[::-1], axis=0)[::-1]
    lo, hi = p // 2, p - 1
    target = 0.1 * tol
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.log(env[hi] / env[lo]) / (hi - lo)
        need = hi + np.log(target / env[hi]) / rate
    need = np.where(env[hi] <= target, p, need)
    # no decay (rate >= 0) or no information: as slow as it gets
    need = np.where((env[hi] > target) & ~(rate < 0), np.inf, need)
    return need


def element_differences(
    a: Problem, za: np.ndarray, b: Problem, zb: np.ndarray
) -> np.ndarray:
    """Per element of a (a and b share edges): max(|dU| / max|U_b|, |dphi|) at
    b's nodes and the midpoints between them
    (:func:`granpde.core.norms.combined_error`, its convention at zero
    velocity)."""
    # every element maps the same reference points: b's Lobatto points and
    # the midpoints between them, (2 q + 1) per element, edges included
    pa, pb = a.mesh.degree, b.mesh.degree
    va = _on_elements(
        a.mesh,
        np.vstack([a.velocity(za), a.split(za)[2]]),
        _resampling(pa, pb, True),
    )
    vb = _on_elements(
        b.mesh,
        np.vstack([b.velocity(zb), b.split(zb)[2]]),
        _resampling(pb, pb, True),
    )
    return combined_error(va[0], va[1], vb[0], vb[1], axis=1)


def _at_peak(problem: Problem, z: np.ndarray, params: Params, edges: np.ndarray):
    """Edges with the one nearest the velocity peak moved onto it (where
    Pi(|U'|) is not smooth), if that keeps every element at least half as
    long as before."""
    feats = _features(problem, z, params)
    if not (params.k > 0 and params.B32 > 0 and params.g_x > 0) or not feats:
        return edges
    yp = feats[-1][0]
    i = int(np.argmin(np.abs(edges - yp)))
    if 0 < i < edges.size - 1:
        left, right = edges[i] - edges[i - 1], edges[i + 1] - edges[i]
        shift = yp - edges[i]
        if abs(shift) <= 0.5 * (right if shift > 0 else left):
            edges = edges.copy()
            edges[i] = yp
    return edges


def roundoff_estimate(problem: Problem, z: np.ndarray, params: Params) -> float:
    """The round-off part of the error of a converged z: the effect on U and
    phi of one more Newton correction, max(|U(dz)| / max|U|, |dphi|).

    At a converged z the correction is J^-1 times the residual at machine
    precision, which is the round-off amplified by the conditioning of the
    final Newton system. Where the velocity peak lies in an exponentially
    dilute layer (S = 3000, 2M1+M2 = 30, alpha = 90, G = 10, N = 0.05,
    Br = -1000, k = 1000: phi ~ 2e-10 there) it is 2.7e-9 while solves on
    other meshes differ by 4.4e-9, and the difference to degree + 4 (started
    from z, Newton stalling at once) only 5.6e-10; on the catalogue cases it
    is 1e-16 to 7e-16.
    """
    try:
        z0, dz = problem.newton_step(z, params)
    except CollocationError:
        return math.inf
    M = problem.M
    # the error measure of the correction: U(z0 + dz) - U(z0) = U(dz) (linear)
    eU, ephi = profile_error(
        problem.velocity(dz),
        dz[2 * M : 3 * M],
        0.0,
        0.0,
        U_scale=np.max(np.abs(problem.velocity(z0))),
    )
    out = max(eU, ephi)
    return out if math.isfinite(out) else math.inf


def compile_outside_march(params: Params) -> None:
    """Call the compiled kernels a solve uses outside its Newton march (the
    residual, the velocity, the slopes, the interpolation and the searches
    of :func:`_features`) once, with a solve's argument types, on a small
    mesh: so that they are compiled (into numba's cache) while another
    process compiles the march (:mod:`granpde.cli.warmup`, issue 25).

    The iterate is the first guess with w = -y, whose sign change is the
    velocity peak's root search of a solve.
    """
    problem = Problem(params, Mesh(np.linspace(-1.0, 1.0, 3), 4))
    z = first_guess(problem, params)
    M = problem.M
    z[M : 2 * M] = -problem.mesh.nodes
    with np.errstate(all="ignore"):
        _features(problem, z, params)
        # the corner search, whatever the first guess's curvature
        _peak_search(problem, z, model.coefficients(params), np.array([1]))
        problem.residual(z)
        problem.velocity(z)
