"""Monte-Carlo check of fit's error bars: coverage and scatter (slow).

Truth B31 = 1.3, Br = -12 (the rest the base case); Gaussian noise of 1% of
max U on U and 0.005 on phi at 40 points; the data come from the same
model that is fitted (fit's default, the collocation solution at the data's
points: ``helpers.fit_data.synthetic``), so there is no discretisation bias.
200 replicas per mode (about 20-30 s per mode on 2 shared cores): the 1-se
coverage of 200 draws has a binomial standard error of 3.3%, so the 60-76%
window is 2.4 of them around the nominal 68.3%; the mean stderr of 200 fits
is compared with the scatter (known to 5%) within 0.8-1.25.

Measured (collocation model, 2026-12-22): with sigma columns 66.5% / 67.5%
(B31 / Br), ratios 0.976 / 0.990; without, 65.5% / 64.5%, ratios 0.971 /
0.974 (the finite-volume model at n = 128 on its own data: 66.5% / 67.0%,
0.976 / 0.988; 65.0% / 64.5%, 0.970 / 0.972). Before the per-variable
scales: B31 100% with ratio 8.4, Br 53.5% with 0.67.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.fit_data import N_CELLS, TRUTH, synthetic

import granpde

REPLICAS = 200
FREE = ("B31", "Br")


def monte_carlo(sigma_columns: bool) -> dict[str, np.ndarray]:
    U_max = float(synthetic(TRUTH)["U"].max())
    noise = (0.01 * U_max, 0.005)
    est, err = [], []
    for seed in range(REPLICAS):
        data = synthetic(TRUTH, noise=noise, seed=1000 + seed)
        if not sigma_columns:
            data = data.drop_vars(["U_sigma", "phi_sigma"])
        r = granpde.fit(data, FREE, n=N_CELLS)
        assert r.success
        est.append([getattr(r.params, q) for q in FREE])
        err.append([r.stderr[q] for q in FREE])
    return {"est": np.array(est), "err": np.array(err)}


@pytest.mark.slow
@pytest.mark.parametrize("sigma_columns", [True, False], ids=["sigma", "no_sigma"])
def test_one_standard_error_coverage_and_scatter(sigma_columns):
    mc = monte_carlo(sigma_columns)
    truth = np.array([getattr(TRUTH, q) for q in FREE])
    covered = np.abs(mc["est"] - truth) <= mc["err"]
    coverage = covered.mean(axis=0)
    ratio = mc["err"].mean(axis=0) / mc["est"].std(axis=0, ddof=1)
    print(f"coverage {coverage}, mean stderr / scatter {ratio} ({FREE})")
    for q, c, k in zip(FREE, coverage, ratio, strict=True):
        assert 0.60 <= c <= 0.76, (q, c)
        assert 0.8 <= k <= 1.25, (q, k)
