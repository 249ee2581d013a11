"""The relaxation: the staggered finite-volume discretisation on a py-pde grid
(`grid`, `discretization`, `banded`), its compiled time integrators
(`integrators`), the py-pde PDE, solvers and trackers (`pde`, `solver_base`,
`solvers`, `trackers`), `relax` (the trajectory) and the finite-volume steady
system with its one Newton (`fv_steady`)."""
