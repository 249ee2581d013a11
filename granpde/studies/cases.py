"""The case catalogue: the paper's figure cases and the hard corners.

One named :class:`~granpde.Params` per case, defined here once and used by
``granpde bench``, the developer benchmarks in ``benchmarks/`` and the tests,
so that "fig5" means the same parameters everywhere. The scenes of the paper
(``granpde/scenes/fig*.toml``) sweep around these cases; each figure case is one
curve of its figure.

* :data:`FIGURE_CASES`: one curve of each figure of the paper (Figures 2-10).
* :data:`HARD_CASES`: corners of parameter space that stress the solvers:
  horizontal and vertical plates, strong gravity, a stiff phi equation.
* :data:`CASES`: both, by name.
* :data:`EXTREME_CASES`: corners further out, which the steady solver's tests
  (and some of the relaxation's) cover; not in :data:`CASES`.
* :data:`PTC_TARGETS`: the pseudo-transient solver's targets on the cases of
  the issue of record (at most this many factorisations, and at most this
  fraction of ROS2's wall time).
* :data:`STEADY_FIGURES`, :data:`STEADY_HARD`: the steady solver's target
  cases (its benchmark and tests).
* :data:`BENCH_CASES`: the cases that ``granpde bench`` times.
* :data:`DILUTE`: a dilute case (phi far below phi_c, h(phi) about e^-10),
  where the finite-volume sensitivities are furthest off (the sensitivity
  tests and benchmark), one of :data:`ISSUE_CASES`, the parameter sets of
  issue 27 that the tests keep (the collocation's zero-division reproducer
  is the other).
"""

from __future__ import annotations

from types import MappingProxyType

from ..core.params import Params

__all__ = [
    "FIGURE_CASES",
    "HARD_CASES",
    "CASES",
    "EXTREME_CASES",
    "PTC_TARGETS",
    "BENCH_CASES",
    "STEADY_FIGURES",
    "STEADY_HARD",
    "DILUTE",
    "ISSUE_CASES",
    "get_case",
]

#: one curve of each figure of the paper, by name (``fig5`` is Figure 5's
#: 2 M1 + M2 = 100 at alpha = 80 deg; ``fig2`` is the default Params, the
#: Br = -10 curve of Figure 2 and the base of every other figure)
FIGURE_CASES = MappingProxyType(
    {
        "fig2": Params(),
        "fig2_Br-100": Params(Br=-100.0),
        "fig3_phic0.6": Params(phi_c=0.6),
        "fig4_c30": Params(M2=24.0),
        "fig5": Params(M2=94.0, alpha_deg=80.0),
        "fig6": Params(B31=0.5, B32=1.0, alpha_deg=80.0),
        "fig7_k100": Params(k=100.0, alpha_deg=80.0),
        "fig8_a45": Params(alpha_deg=45.0),
        "fig9_G5": Params(G=5.0),
        "fig10_N0.5": Params(N=0.5),
    }
)

#: corners of parameter space that are hard for the solvers, by name
HARD_CASES = MappingProxyType(
    {
        "alpha0": Params(alpha_deg=0.0),
        "alpha90": Params(alpha_deg=90.0),
        "G10": Params(G=10.0),
        "S3000": Params(S=3000.0),
    }
)

#: the parameter sets of issue 27 that the tests and benchmarks keep:
#: ``dilute`` (phi far below phi_c, h(phi) about e^-10: the finite-volume
#: dU/dBr, dU/dphi_c and dU/dS are 13-16 % off at n = 256, the collocation
#: ones 2e-6 to 6e-6) and ``zero-division`` (the reproducer of the
#: collocation's raw ZeroDivisionError, now a CollocationError)
ISSUE_CASES = MappingProxyType(
    {
        "dilute": Params(
            B31=0.6278410217102313,
            B32=1.3162833972001182,
            k=0.6502363581160673,
            M1=2.312863501565504,
            M2=2.167400592217777,
            Bp=-2.806329859318001,
            Br=-0.8561894833252578,
            phi_c=0.5786491924604016,
            S=78.29998945423054,
            alpha_deg=63.376160353371105,
            G=9.753498724963956,
            N=0.07432102528065418,
        ),
        "zero-division": Params(
            B31=0.3317858017419113,
            B32=1.1324063171282135,
            k=517.300514480766,
            M1=2.1661148925882765,
            M2=38.71938106848766,
            Bp=-0.9342939698690045,
            Br=-2.197681244968998,
            phi_c=0.6349029802691566,
            S=213.06991348870247,
            alpha_deg=62.56928146692276,
            G=8.41561280170118,
            N=0.11821196999114586,
        ),
    }
)

#: issue 27's dilute case, where the finite-volume sensitivities are furthest off
DILUTE = ISSUE_CASES["dilute"]

#: every case of the catalogue, by name
CASES = MappingProxyType({**FIGURE_CASES, **HARD_CASES})

#: corners beyond :data:`HARD_CASES`: very hard particles, a large Darcy-like
#: coefficient, vertical plates with Figure 5's strongest normal stresses
EXTREME_CASES = MappingProxyType(
    {
        "Br-1000": Params(Br=-1000.0),
        "k1000": Params(k=1000.0),
        "alpha90-c100": Params(alpha_deg=90.0, M2=94.0),
    }
)

#: name -> (largest number of factorisations, largest wall-time ratio to ROS2)
#: of the pseudo-transient solver (ptc) at n = 256
PTC_TARGETS = MappingProxyType(
    {
        **dict.fromkeys(("fig2", "fig5", "fig6", "alpha0", "alpha90"), (60, 0.15)),
        **dict.fromkeys(("G10", "S3000"), (150, 0.3)),
    }
)

#: the steady solver's target cases (the issue of record): the figure cases
#: (error <= 1e-9 at default settings, time <= ptc's) and the hard corners
#: (time <= 3x ptc's), shared by ``benchmarks/steady.py`` and the tests
STEADY_FIGURES = MappingProxyType(
    {
        "base": FIGURE_CASES["fig2"],
        "fig5": FIGURE_CASES["fig5"],
        "fig6": FIGURE_CASES["fig6"],
        "alpha0": HARD_CASES["alpha0"],
        "alpha90": HARD_CASES["alpha90"],
        "phi_c0.6": FIGURE_CASES["fig3_phic0.6"],
        "k0": Params(k=0.0),
    }
)
STEADY_HARD = MappingProxyType(
    {
        "G10": HARD_CASES["G10"],
        "S3000": HARD_CASES["S3000"],
        "N0.6": Params(N=0.6),
        "k1000-a80": Params(k=1000.0, alpha_deg=80.0),
        "Br-1000": EXTREME_CASES["Br-1000"],
    }
)

#: the cases that ``granpde bench`` runs its work-precision series on
BENCH_CASES = ("fig2", "fig5")


def get_case(name: str) -> Params:
    """The parameters of a case of the catalogue.

    Raises:
        KeyError: ``name`` is not in :data:`CASES` (the message lists them).
    """
    try:
        return CASES[name]
    except KeyError:
        msg = f"case {name!r} unknown; known: {', '.join(CASES)}"
        raise KeyError(msg) from None
