"""The core: the model's parameters (`params`), its constitutive functions
(`model`: the one home of the physics), the exceptions of the solvers
(`errors`), the checks of every argument (`checks`), signals (`interrupt`),
deprecations (`deprecation`) and lazy names (`lazy`). Imports nothing of
granpde outside ``core``."""
