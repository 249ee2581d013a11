"""Steady cases with known answers: the base case with changes, and the closed-form
solution of the linear limit (used by the steady, collocation and bench tests)."""

from __future__ import annotations

import math

import numpy as np

from granpde import Params

BASE = Params()


def case(**changes) -> Params:
    """The base case with some parameters changed; ``c`` sets 2 M1 + M2 via M2."""
    if "c" in changes:
        c = changes.pop("c")
        changes["M2"] = c - 2 * changes.get("M1", BASE.M1)
    return BASE.replace(**changes)


def exact_linear(p: Params, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact U, phi for 2 M1 + M2 = 0, Br = 0, B32 = 0 (Newtonian, no compaction).

    y-balance: Bp phi' = phi G cos(alpha) -> phi = A exp(lam y), lam = G cos/Bp,
    and the mean (1/2) * int phi = N gives A = N lam / sinh(lam).
    x-balance: tau = 2 B31 (phi + phi^2) U' = tau0 - G sin(alpha) Q(y), Q = int phi,
    so U' = (tau0 - gx Q) / (2 B31 phi (1 + phi)), integrated in closed form with
    1/(phi(1+phi)) = 1/phi - 1/(1+phi) and Q = (phi - phi(-1)) / lam.
    """
    assert p.c_normal == 0 and p.Br == 0 and p.B32 == 0
    lam = p.g_y / p.Bp
    A = p.N * lam / math.sinh(lam)
    phi = A * np.exp(lam * y)
    phi_m = A * math.exp(-lam)  # phi(-1)

    def J(t):  # antiderivative of 1/(1+phi)
        return t - np.log1p(A * np.exp(lam * t)) / lam

    def I1(t):  # antiderivative of 1/(phi (1+phi))
        return -np.exp(-lam * t) / (A * lam) - J(t)

    def I2(t):  # antiderivative of Q/(phi (1+phi))
        return (J(t) - phi_m * I1(t)) / lam

    tau0 = p.g_x * (I2(1.0) - I2(-1.0)) / (I1(1.0) - I1(-1.0))  # from U(1) = 0
    U = (tau0 * (I1(y) - I1(-1.0)) - p.g_x * (I2(y) - I2(-1.0))) / (2 * p.B31)
    return U, phi


#: a stress corner (stress case parameters: granpde.studies.stress.case_params)
#: whose collocation start fails, and whose last resort fails too: Newton
#: from solve_bvp's 1e-4 answer stops with a correction of 1.7e-1, and from
#: the 1e-6 answer at 1.8e-1
NO_PROGRESS = {
    "S": 3000.0,
    "2M1+M2": 100.0,
    "alpha_deg": 90.0,
    "G": 10.0,
    "N": 0.05,
    "Br": -0.1,
    "k": 1000.0,
}

#: the stress corner whose collocation continuation stalls at s = 0.875 beside
#: an almost empty layer (phi about 5e-8): solved by solve_bvp's last resort,
#: resumed from where collocation's continuation stopped; Newton's
#: corrections stall at round-off at the target (phi ~ 2e-10 at the top,
#: k = 1000), so the estimate stops above tol 1e-10 (a ToleranceWarning)
STALLED = {
    "S": 1000.0,
    "2M1+M2": 30.0,
    "alpha_deg": 80.0,
    "G": 10.0,
    "N": 0.05,
    "Br": -10.0,
    "k": 1000.0,
}

LINEAR = dict(M1=0.0, M2=0.0, Br=0.0, B32=0.0, Bp=-1.0)


def record_solve_bvp(monkeypatch, option: str) -> list:
    """Count granpde.steady.bvp's scipy solve_bvp runs: the returned list
    gets each run's ``option`` (e.g. ``"max_nodes"``, ``"tol"``), in order."""
    from granpde.steady import bvp

    seen: list = []
    real = bvp.solve_bvp

    def counted(*args, **kwargs):
        out = real(*args, **kwargs)
        seen.append(kwargs[option])
        return out

    monkeypatch.setattr(bvp, "solve_bvp", counted)
    return seen
