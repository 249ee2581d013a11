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

from ...core.errors import CollocationError
from ...core.norms import combined_error, profile_error
from ...core.params import Params
from .element import (
    Mesh,
    _differentiation,
    _on_elements,
    _resampling,
    _to_chebyshev,
    reference_element,
)
from .kernels import _root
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


def _features(
    problem: Problem, z: np.ndarray, params: Params
) -> list[tuple[float, float]]:
    """(position, width) of the places an element edge should go.

    The corner of phi (where its curvature peaks: the packed plateau meets the
    falling part, width about 4 / S) and, with shear thinning, the peak of U
    where U' = 0 and Pi(|U'|) is not smooth (width 1 / (k |U''|)).
    """
    mesh = problem.mesh
    p = mesh.degree
    x, _, bw = reference_element(p)
    d2U, dphi = problem.slopes(z, params)
    # phi'' at the nodes: spectral derivative of phi' element by element
    Dref = _differentiation(p)
    h = np.diff(mesh.edges)
    curv = (2.0 / h)[:, None] * (problem._element_values(dphi) @ Dref.T)
    slope = problem._element_values(dphi)
    out = []
    e, j = np.unravel_index(int(np.argmax(np.abs(curv))), curv.shape)
    yc, cc, sc = _peak(mesh, curv, slope, e * p + j)
    if abs(cc) > 1.0 and -1.0 < yc < 1.0:
        width = min(max(abs(sc) / abs(cc), 0.25 / params.S), 0.25)
        out.append((yc, width))
    w = problem.split(z)[1]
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


#: points per node interval at which :func:`_peak` samples the curvature
_PEAK_SAMPLES = 16


def _peak(
    mesh: Mesh, curv: np.ndarray, slope: np.ndarray, g: int
) -> tuple[float, float, float]:
    """(position, curvature, slope) of the largest |curvature| between the
    neighbours of global node g, from the elements' polynomials of curv and
    slope (both (elements, p + 1)).

    On the coarse mesh of a cold start the largest nodal value is up to half
    a node spacing from the true peak, often more than half the feature's
    width: the mesh fitted to it would be re-fitted once more.
    """
    x, _, bw = reference_element(mesh.degree)
    out = np.empty(3)
    _peak_kernel(
        mesh.edges,
        mesh.nodes,
        mesh.degree,
        x,
        bw,
        np.ascontiguousarray(curv),
        np.ascontiguousarray(slope),
        g,
        _PEAK_SAMPLES,
        out,
    )
    return float(out[0]), float(out[1]), float(out[2])


@numba.njit(cache=True)
def _peak_kernel(edges, nodes, p, x, bw, curv, slope, g, samples, out):
    """The search of :func:`_peak`: ``samples`` points per node interval on
    each element between nodes g - 1 and g + 1; out = (y, curv, slope)."""
    # min and max written out as numba's (min(a, b) = b if b < a else a):
    # the builtins' overloads are compiled per signature (issue 25)
    M = nodes.size
    e0, j0 = divmod(g if g < M - 2 else M - 2, p)
    if g == M - 1:
        e0, j0 = edges.size - 2, p
    out[0], out[1], out[2] = nodes[g], curv[e0, j0], slope[e0, j0]
    a, b = nodes[g - 1 if g - 1 > 0 else 0], nodes[g + 1 if g + 1 < M - 1 else M - 1]
    for e in range(edges.size - 1):
        if not (edges[e] < b and edges[e + 1] > a):
            continue
        lo = edges[e] if edges[e] > a else a
        hi = edges[e + 1] if edges[e + 1] < b else b
        for q in range(samples + 1):
            t = lo + (hi - lo) * q / samples
            s = (2.0 * t - edges[e] - edges[e + 1]) / (edges[e + 1] - edges[e])
            cv, sl, den, hit = 0.0, 0.0, 0.0, -1
            for i in range(p + 1):
                if s == x[i]:
                    hit = i
                    break
                c = bw[i] / (s - x[i])
                den += c
                cv += c * curv[e, i]
                sl += c * slope[e, i]
            if hit >= 0:
                cv, sl = curv[e, hit], slope[e, hit]
            else:
                cv, sl = cv / den, sl / den
            if abs(cv) > abs(out[1]):
                out[0], out[1], out[2] = t, cv, sl


def make_mesh(features: list[tuple[float, float]], degree: int) -> Mesh:
    """Edges at each feature, graded geometrically away from it; walls as edges."""
    edges = {-1.0, 1.0}
    for yc, width in features:
        edges.add(yc)
        d = width
        while d < 2.0:
            edges.update((max(-1.0, yc - d), min(1.0, yc + d)))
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
        problem.residual(z)
        problem.velocity(z)
