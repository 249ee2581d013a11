"""Scene files: what to compute and what to produce, as a small TOML file.

A scene names a base parameter set, an optional sweep (one parameter, or several
zipped together), the solvers, their settings and the outputs. Loading a scene
validates all of it, every case's parameters included, before anything runs;
an error names the file, the key and the problem. See ``docs/scenes.md``.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .params import C_NORMAL, PARAM_INFO, Params

__all__ = ["Scene", "SceneError", "load_scene", "SOLVERS"]

SOLVERS = ("steady", "relax")
# C_NORMAL (from .params): sweep key for 2 M1 + M2; sets M2 at fixed M1


class SceneError(ValueError):
    """A scene file is invalid; the message names the file and the key."""


# key: (type(s), default, check or None, description)
_STEADY_KEYS = {
    "tol": (float, 1e-7, lambda v: 0 < v < 1, "in (0, 1)"),
    "points": (int, 201, lambda v: v >= 3, ">= 3"),
}
_RELAX_KEYS = {
    "n": (int, 256, lambda v: v >= 4, ">= 4"),
    "method": (str, "ros2", lambda v: v in ("ros2", "ptc"), "'ros2' or 'ptc'"),
    "tol": (float, 1e-8, lambda v: 0 < v < 1, "in (0, 1)"),
    "rtol": (float, 1e-3, lambda v: 0 < v < 1, "in (0, 1)"),
    "t_max": (float, 1e12, lambda v: v > 0, "> 0"),
    "mobility": (float, 1.0, lambda v: v > 0, "> 0"),
    "frames_per_decade": (float, 10.0, lambda v: v > 0, "> 0"),
    "max_frames": (int, 200, lambda v: v >= 2, ">= 2"),
}
_OUTPUT_KEYS = {
    "profiles": (bool, True, None, ""),
    "figure": (bool, True, None, ""),
    "trajectories": (bool, False, None, ""),
    "animation": (str, "", lambda v: v in ("", "gif", "mp4"), "'', 'gif' or 'mp4'"),
    "spacetime": (bool, False, None, ""),
    "residual_plot": (bool, False, None, ""),
    "watch_case": (int, -1, None, ""),
}
_TOP_KEYS = {
    "name",
    "title",
    "description",
    "params",
    "sweep",
    "solvers",
    "steady",
    "relax",
    "outputs",
    "warm_start",
    "grid",
}


@dataclass(frozen=True)
class Scene:
    """A validated scene.

    Attributes:
        path: the file it came from (None if built in Python).
        name, title, description: identification; ``name`` names the output folder.
        base: the base parameters.
        sweep: swept parameter names and their values (zipped if several).
        cases: the parameters of every case, in order.
        solvers: subset of ("steady", "relax").
        steady, relax, outputs: settings, every key filled with its default.
        warm_start: "auto" (start a case from its neighbour when close), or a bool.
    """

    path: Path | None
    name: str
    title: str
    description: str
    base: Params
    sweep: dict[str, list[float]]
    cases: list[Params]
    solvers: tuple[str, ...]
    steady: dict[str, Any] = field(default_factory=dict)
    relax: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    warm_start: str | bool = "auto"
    grid: dict[str, list[float]] = field(default_factory=dict)

    def label(self, i: int) -> str:
        """Legend text of case ``i``, e.g. ``"Br = -10"``."""
        if not self.sweep:
            return self.title or self.name
        return ", ".join(f"{k} = {v[i]:g}" for k, v in self.sweep.items())

    def relax_kwargs(self) -> dict[str, Any]:
        """The ``[relax]`` settings as keyword arguments of :func:`granpde.relax`."""
        keys = (
            "n",
            "method",
            "tol",
            "rtol",
            "t_max",
            "mobility",
            "frames_per_decade",
            "max_frames",
        )
        return {k: self.relax[k] for k in keys}

    @property
    def watch_index(self) -> int:
        """The case shown by ``granpde watch`` and animations."""
        i = self.outputs.get("watch_case", -1)
        return len(self.cases) // 2 if i < 0 else i


def _type_ok(value, kind) -> bool:
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def _check_numbers(where: str, values: Any, fail) -> None:
    """A sweep or grid entry must be a non-empty list of numbers."""
    if not isinstance(values, list) or not values:
        fail(where, f"must be a non-empty list of numbers, got {values!r}")
    for i, v in enumerate(values):
        if not _type_ok(v, float):
            fail(f"{where}[{i}]", f"must be a number, got {v!r}")


def _settings(where: str, table: Any, spec: dict, fail) -> dict:
    if table is None:
        table = {}
    if not isinstance(table, dict):
        fail(where, f"must be a table, got {type(table).__name__}")
    out = {}
    for key, value in table.items():
        if key not in spec:
            fail(f"{where}.{key}", f"unknown key; allowed: {', '.join(spec)}")
        kind, _default, check, allowed = spec[key]
        if not _type_ok(value, kind):
            fail(f"{where}.{key}", f"must be {kind.__name__}, got {value!r}")
        if kind is float:
            value = float(value)
            if not math.isfinite(value):
                fail(f"{where}.{key}", f"must be finite, got {value!r}")
        if check is not None and not check(value):
            fail(f"{where}.{key}", f"= {value!r} out of range: must be {allowed}")
        out[key] = value
    return {k: out.get(k, spec[k][1]) for k in spec}


def parse_scene(data: dict, path: Path | None = None) -> Scene:
    """Validate the content of a scene file (already parsed TOML)."""
    source = str(path) if path is not None else "<scene>"

    def fail(key: str, problem: str):
        msg = f"{source}: {key}: {problem}"
        raise SceneError(msg)

    for key in data:
        if key not in _TOP_KEYS:
            fail(key, f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    default_name = path.stem if path is not None else "scene"
    texts = {}
    for key, default in (("name", default_name), ("title", ""), ("description", "")):
        value = data.get(key, default)
        if not isinstance(value, str):
            fail(key, f"must be a string, got {value!r}")
        texts[key] = value
    if not texts["name"] or "/" in texts["name"] or texts["name"].startswith("."):
        fail("name", f"{texts['name']!r} is not a valid folder name")

    params = data.get("params", {})
    if not isinstance(params, dict):
        fail("params", "must be a table of parameter = value")
    for key, value in params.items():
        if key not in PARAM_INFO:
            fail(f"params.{key}", f"unknown parameter; known: {', '.join(PARAM_INFO)}")
        if not _type_ok(value, float):
            fail(f"params.{key}", f"must be a number, got {value!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            base = Params(**params)
        except (ValueError, TypeError) as err:
            fail("params", str(err))

    sweep = data.get("sweep", {})
    if not isinstance(sweep, dict):
        fail("sweep", "must be a table of parameter = [values]")
    length = None
    for key, values in sweep.items():
        if key == C_NORMAL:
            if "M2" in sweep or "M2" in params:
                fail(f"sweep.{key}", "sets M2 = (2M1+M2) - 2 M1; do not also set M2")
        elif key not in PARAM_INFO:
            fail(f"sweep.{key}", f"unknown parameter; known: {', '.join(PARAM_INFO)}")
        if key in params:
            fail(f"sweep.{key}", "is also set in [params]; set it in one place")
        _check_numbers(f"sweep.{key}", values, fail)
        if length is not None and len(values) != length:
            fail(
                f"sweep.{key}", f"has {len(values)} values; zipped lists need {length}"
            )
        length = len(values)
    sweep = {k: [float(v) for v in vs] for k, vs in sweep.items()}

    cases = []
    for i in range(length or 1):
        changes = {k: v[i] for k, v in sweep.items()}
        if C_NORMAL in changes:
            changes["M2"] = changes.pop(C_NORMAL) - 2 * changes.get("M1", base.M1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                cases.append(base.replace(**changes))
            except (ValueError, TypeError) as err:
                keys = ", ".join(f"sweep.{k}[{i}]" for k in sweep) or "params"
                fail(keys, str(err))

    solvers = data.get("solvers", ["steady"])
    if isinstance(solvers, str):
        solvers = [solvers]
    if not isinstance(solvers, list) or not solvers:
        fail("solvers", f"must be a list from {SOLVERS}, got {solvers!r}")
    for s in solvers:
        if s not in SOLVERS:
            fail("solvers", f"{s!r} is not one of {SOLVERS}")

    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        fail("grid", "must be a table of parameter = [values] (Cartesian product)")
    for key, values in grid.items():
        if key not in PARAM_INFO:
            fail(f"grid.{key}", f"unknown parameter; known: {', '.join(PARAM_INFO)}")
        if key in params or key in sweep:
            fail(
                f"grid.{key}", "is also set in [params] or [sweep]; set it in one place"
            )
        _check_numbers(f"grid.{key}", values, fail)
        for i, v in enumerate(values):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    base.replace(**{key: float(v)})
                except (ValueError, TypeError) as err:
                    fail(f"grid.{key}[{i}]", str(err))
    grid = {k: [float(v) for v in vs] for k, vs in grid.items()}

    warm = data.get("warm_start", "auto")
    if warm != "auto" and not isinstance(warm, bool):
        fail("warm_start", f"must be 'auto', true or false, got {warm!r}")

    outputs = _settings("outputs", data.get("outputs"), _OUTPUT_KEYS, fail)
    if outputs["watch_case"] >= len(cases):
        fail(
            "outputs.watch_case",
            f"= {outputs['watch_case']} but there are {len(cases)} cases",
        )
    needs_relax = (
        outputs["trajectories"]
        or outputs["animation"]
        or outputs["spacetime"]
        or outputs["residual_plot"]
    )
    if needs_relax and "relax" not in solvers:
        fail(
            "outputs",
            "trajectories, animation, spacetime and residual_plot need "
            "'relax' in solvers",
        )
    return Scene(
        path=path,
        name=texts["name"],
        title=texts["title"],
        description=texts["description"],
        base=base,
        sweep=sweep,
        cases=cases,
        solvers=tuple(s for s in SOLVERS if s in solvers),
        steady=_settings("steady", data.get("steady"), _STEADY_KEYS, fail),
        relax=_settings("relax", data.get("relax"), _RELAX_KEYS, fail),
        outputs=outputs,
        warm_start=warm,
        grid=grid,
    )


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Raises:
        SceneError: the file is missing, not TOML, or invalid; the message names
            the file, the key and the problem.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: scene file not found"
        raise SceneError(msg)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        msg = f"{path}: not valid TOML: {err}"
        raise SceneError(msg) from err
    return parse_scene(data, path)
