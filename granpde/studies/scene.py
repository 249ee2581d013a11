"""Scene files: what to compute and what to produce, as a small TOML file.

A scene names a base parameter set, an optional sweep (one parameter, or several
zipped together), the solvers, their settings and the outputs. Loading a scene
validates all of it, every case's parameters included, before anything runs;
an error names the file, the key and the problem. See ``docs/scenes.md``.

The ``[steady]`` and ``[relax]`` tables are the fields of
:class:`~granpde.settings.steady.SteadySettings` and
:class:`~granpde.settings.relax.RelaxSettings` (plus ``points``, the uniform points of
the steady profiles written), with the same defaults; ``keep_trajectory``
follows from ``[outputs]``.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.checks import MAX_POINTS
from ..core.errors import SceneError, SettingsError
from ..core.params import C_NORMAL, PARAM_INFO, ParameterWarning, Params
from ..settings.relax import RelaxSettings
from ..settings.steady import SteadySettings
from .executor import MAX_CASES

__all__ = [
    "Scene",
    "load_scene",
    "parse_scene",
    "resolve_scene",
    "packaged_scenes",
    "SOLVERS",
    "SCENES_DIR",
]

#: the scenes shipped with granpde (the paper's figures, the quickstart, an
#: example sweep): ``granpde run fig5`` reads ``SCENES_DIR / "fig5.toml"``
SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"

SOLVERS = ("steady", "relax")
#: longest scene name (it names a folder)
MAX_NAME = 100
# most uniform points of the steady profiles (``[steady] points``): ten
# variables of 8 bytes each per point and case are held and written
# (limits.MAX_POINTS, the limit of branch points too)


# key: (type, default, check or None, description)
_OUTPUT_KEYS = {
    "profiles": (bool, True, None, ""),
    "figure": (bool, True, None, ""),
    "trajectories": (bool, False, None, ""),
    "animation": (str, "", lambda v: v in ("", "gif", "mp4"), "'', 'gif' or 'mp4'"),
    "spacetime": (bool, False, None, ""),
    "residual_plot": (bool, False, None, ""),
    "watch_case": (int, -1, None, ""),
}
#: outputs that need the whole trajectory of a relaxation
TRAJECTORY_OUTPUTS = ("trajectories", "animation", "spacetime", "residual_plot")
#: the ``[relax]`` keys that set the frame times of ``granpde watch``, which
#: draws a trajectory whether or not the scene's run keeps one
WATCH_FRAME_KEYS = ("t_first", "frames_per_decade")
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
        steady, relax: the solver settings (``relax.keep_trajectory`` set from
            the outputs).
        points: uniform points of the steady profiles written.
        outputs: the ``[outputs]`` table, every key filled with its default.
        warm_start: "auto" (start a case from its neighbour when close), or a bool.
        grid: a Cartesian ``[grid]`` (for ``granpde sweep``).
        watch_frames: ``[relax]`` ``t_first`` and ``frames_per_decade`` where
            the scene keeps no trajectory (so ``relax`` has none): the frame
            times of a watch alone (:meth:`watch_settings`).
    """

    path: Path | None
    name: str
    title: str
    description: str
    base: Params
    sweep: dict[str, list[float]]
    cases: list[Params]
    solvers: tuple[str, ...]
    steady: SteadySettings = field(default_factory=SteadySettings)
    relax: RelaxSettings = field(default_factory=RelaxSettings)
    points: int = 201
    outputs: dict[str, Any] = field(default_factory=dict)
    warm_start: str | bool = "auto"
    grid: dict[str, list[float]] = field(default_factory=dict)
    watch_frames: dict[str, float] = field(default_factory=dict)

    def label(self, i: int) -> str:
        """Legend text of case ``i``, e.g. ``"Br = -10"``."""
        if not self.sweep:
            return self.title or self.name
        return ", ".join(f"{k} = {v[i]:g}" for k, v in self.sweep.items())

    @property
    def packaged(self) -> bool:
        """Whether the scene is one shipped with granpde (:data:`SCENES_DIR`)."""
        return self.path is not None and self.path.resolve().parent == SCENES_DIR

    @property
    def keeps_trajectory(self) -> bool:
        """Whether an output needs the whole trajectory of the relaxation."""
        return any(self.outputs.get(k) for k in TRAJECTORY_OUTPUTS)

    @property
    def watch_index(self) -> int:
        """The case shown by ``granpde watch`` and animations."""
        i = self.outputs.get("watch_case", -1)
        return len(self.cases) // 2 if i < 0 else i

    def watch_settings(self) -> RelaxSettings:
        """The settings of ``granpde watch``: ``relax`` with a trajectory, its
        frame times the scene's ``t_first`` and ``frames_per_decade`` (given
        or default) whether or not the run keeps a trajectory."""
        return self.relax.replace(keep_trajectory=True, **self.watch_frames)


def _type_ok(value, kind) -> bool:
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def _check_numbers(where: str, values: Any, fail) -> None:
    """A sweep or grid entry must be a non-empty list of distinct finite numbers."""
    if not isinstance(values, list) or not values:
        fail(where, f"must be a non-empty list of numbers, got {values!r}")
    for i, v in enumerate(values):
        if not _type_ok(v, float):
            fail(f"{where}[{i}]", f"must be a number, got {v!r}")
        try:
            finite = math.isfinite(float(v))
        except OverflowError:
            finite = False
        if not finite:
            fail(f"{where}[{i}]", f"must be a finite number, got {str(v)[:30]}")


def _outputs_table(table: Any, fail) -> dict:
    if table is None:
        table = {}
    if not isinstance(table, dict):
        fail("outputs", f"must be a table, got {type(table).__name__}")
    out = {}
    for key, value in table.items():
        if key not in _OUTPUT_KEYS:
            fail(f"outputs.{key}", f"unknown key; allowed: {', '.join(_OUTPUT_KEYS)}")
        kind, _default, check, allowed = _OUTPUT_KEYS[key]
        if not _type_ok(value, kind):
            fail(f"outputs.{key}", f"must be {kind.__name__}, got {value!r}")
        if check is not None and not check(value):
            fail(f"outputs.{key}", f"= {value!r} out of range: must be {allowed}")
        out[key] = value
    return {k: out.get(k, spec[1]) for k, spec in _OUTPUT_KEYS.items()}


def _settings_table(where: str, table: Any, cls, fail, extra=()) -> dict:
    """A ``[steady]``/``[relax]`` table, type-checked against ``cls``'s fields."""
    if table is None:
        table = {}
    if not isinstance(table, dict):
        fail(where, f"must be a table, got {type(table).__name__}")
    allowed = [n for n in cls.names() if n != "keep_trajectory"] + list(extra)
    for key, value in table.items():
        if key not in allowed:
            fail(f"{where}.{key}", f"unknown key; allowed: {', '.join(allowed)}")
        kind = int if key in extra else cls.spec(key).kind
        if kind in (int, float, bool, str) and not _type_ok(value, kind):
            fail(f"{where}.{key}", f"must be {kind.__name__}, got {value!r}")
    return dict(table)


def _make_settings(where: str, cls, values: dict, fail, **forced):
    try:
        return cls(**values, **forced)
    except SettingsError as err:
        if err.name is None:
            fail(where, str(err))
        fail(
            f"{where}.{err.name}",
            f"= {err.value!r} out of range: must be {err.allowed}",
        )


def _texts(data: dict, path: Path | None, fail) -> dict[str, str]:
    texts = {}
    default_name = path.stem if path is not None else "scene"
    for key, default in (("name", default_name), ("title", ""), ("description", "")):
        value = data.get(key, default)
        if not isinstance(value, str):
            fail(key, f"must be a string, got {value!r}")
        texts[key] = value
    name = texts["name"]
    if (
        not name
        or len(name) > MAX_NAME
        or any(c in name for c in '/\\:*?"<>|')
        or not name.isprintable()
        or name.startswith(".")
    ):
        fail(
            "name",
            f"{name[:40]!r} is not a valid folder name: 1 to {MAX_NAME} printable "
            "characters, none of / \\ : * ? \" < > |, not starting with '.'",
        )
    return texts


def _parameter_table(
    data: dict, section: str, shape: str, fail, *, extra=(), elsewhere=None
) -> Iterator[tuple[str, Any]]:
    """The keys and values of table ``section``, whose keys are parameters (or
    ``extra`` keys) set to ``shape``, none of them also set in one of the
    tables ``elsewhere`` (section name -> table)."""
    table = data.get(section, {})
    if not isinstance(table, dict):
        fail(section, f"must be a table of parameter = {shape}")
    elsewhere = elsewhere or {}
    for key, value in table.items():
        if key not in PARAM_INFO and key not in extra:
            fail(
                f"{section}.{key}", f"unknown parameter; known: {', '.join(PARAM_INFO)}"
            )
        if any(key in other for other in elsewhere.values()):
            where = " or ".join(f"[{name}]" for name in elsewhere)
            fail(f"{section}.{key}", f"is also set in {where}; set it in one place")
        yield key, value


def _params_table(data: dict, fail) -> tuple[dict, Params]:
    params = data.get("params", {})
    for key, value in _parameter_table(data, "params", "value", fail):
        if not _type_ok(value, float):
            fail(f"params.{key}", f"must be a number, got {value!r}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ParameterWarning)  # re-checked per case
            return params, Params(**params)
    except (ValueError, TypeError, OverflowError) as err:
        fail("params", str(err))


def _sweep_table(data: dict, params: dict, fail) -> dict[str, list[float]]:
    sweep = data.get("sweep", {})
    length = None
    for key, values in _parameter_table(
        data, "sweep", "[values]", fail, extra=(C_NORMAL,), elsewhere={"params": params}
    ):
        if key == C_NORMAL and ("M2" in sweep or "M2" in params):
            fail(f"sweep.{key}", "sets M2 = (2M1+M2) - 2 M1; do not also set M2")
        _check_numbers(f"sweep.{key}", values, fail)
        if length is not None and len(values) != length:
            fail(
                f"sweep.{key}", f"has {len(values)} values; zipped lists need {length}"
            )
        if len(values) > MAX_CASES:
            fail(f"sweep.{key}", f"has {len(values)} values; at most {MAX_CASES}")
        length = len(values)
    return {k: [float(v) for v in vs] for k, vs in sweep.items()}


def _cases(base: Params, sweep: dict, fail) -> list[Params]:
    length = len(next(iter(sweep.values()))) if sweep else 1
    cases = []
    for i in range(length):
        changes = {k: v[i] for k, v in sweep.items()}
        if C_NORMAL in changes:
            changes["M2"] = changes.pop(C_NORMAL) - 2 * changes.get("M1", base.M1)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ParameterWarning)  # re-checked per case
                cases.append(base.replace(**changes))
        except (ValueError, TypeError) as err:
            keys = ", ".join(f"sweep.{k}[{i}]" for k in sweep) or "params"
            fail(keys, str(err))
    return cases


def _solvers(data: dict, fail) -> tuple[str, ...]:
    solvers = data.get("solvers", ["steady"])
    if isinstance(solvers, str):
        solvers = [solvers]
    if not isinstance(solvers, list) or not solvers:
        fail("solvers", f"must be a list from {SOLVERS}, got {solvers!r}")
    for s in solvers:
        if s not in SOLVERS:
            fail("solvers", f"{s!r} is not one of {SOLVERS}")
    return tuple(s for s in SOLVERS if s in solvers)


def _grid_table(data: dict, base: Params, params: dict, sweep: dict, fail) -> dict:
    grid = data.get("grid", {})
    shape = "[values] (Cartesian product)"
    elsewhere = {"params": params, "sweep": sweep}
    for key, values in _parameter_table(data, "grid", shape, fail, elsewhere=elsewhere):
        _check_numbers(f"grid.{key}", values, fail)
        if len(set(values)) != len(values):
            dup = next(v for v in values if values.count(v) > 1)
            fail(f"grid.{key}", f"lists {dup!r} twice; grid values must differ")
        for i, v in enumerate(values):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ParameterWarning)
                    base.replace(**{key: float(v)})
            except (ValueError, TypeError) as err:
                fail(f"grid.{key}[{i}]", str(err))
    return {k: [float(v) for v in vs] for k, vs in grid.items()}


def _check_outputs(outputs: dict, cases: list, solvers: tuple, fail) -> None:
    if outputs["watch_case"] >= len(cases):
        fail(
            "outputs.watch_case",
            f"= {outputs['watch_case']} but there are {len(cases)} cases",
        )
    if any(outputs[k] for k in TRAJECTORY_OUTPUTS) and "relax" not in solvers:
        fail(
            "outputs",
            "trajectories, animation, spacetime and residual_plot need "
            "'relax' in solvers",
        )


def parse_scene(data: dict, path: Path | None = None) -> Scene:
    """Validate the content of a scene file (already parsed TOML)."""
    source = str(path) if path is not None else "<scene>"

    def fail(key: str, problem: str):
        msg = f"{source}: {key}: {problem}"
        raise SceneError(msg)

    for key in data:
        if key not in _TOP_KEYS:
            fail(key, f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    texts = _texts(data, path, fail)
    params, base = _params_table(data, fail)
    sweep = _sweep_table(data, params, fail)
    cases = _cases(base, sweep, fail)
    solvers = _solvers(data, fail)
    grid = _grid_table(data, base, params, sweep, fail)
    warm = data.get("warm_start", "auto")
    if warm != "auto" and not isinstance(warm, bool):
        fail("warm_start", f"must be 'auto', true or false, got {warm!r}")
    outputs = _outputs_table(data.get("outputs"), fail)
    _check_outputs(outputs, cases, solvers, fail)
    steady = _settings_table(
        "steady", data.get("steady"), SteadySettings, fail, ["points"]
    )
    points = steady.pop("points", 201)
    if not 3 <= points <= MAX_POINTS:
        fail(
            "steady.points", f"= {points!r} out of range: must be in [3, {MAX_POINTS}]"
        )
    relax = _settings_table("relax", data.get("relax"), RelaxSettings, fail)
    keep = any(outputs[k] for k in TRAJECTORY_OUTPUTS)
    # without a trajectory the run has no frames, but a watch has: kept apart
    # (not ignored with a warning), checked as settings with a trajectory
    frames = {} if keep else {k: relax.pop(k) for k in WATCH_FRAME_KEYS if k in relax}
    steady_settings = _make_settings("steady", SteadySettings, steady, fail)
    relax_settings = _make_settings(
        "relax", RelaxSettings, relax, fail, keep_trajectory=keep
    )
    _make_settings("relax", RelaxSettings, frames, fail)
    return Scene(
        path=path,
        **texts,
        base=base,
        sweep=sweep,
        cases=cases,
        solvers=solvers,
        steady=steady_settings,
        relax=relax_settings,
        points=int(points),
        outputs=outputs,
        warm_start=warm,
        grid=grid,
        watch_frames=frames,
    )


def packaged_scenes() -> dict[str, Path]:
    """The scenes shipped with granpde, by name (file stem), sorted."""
    return {p.stem: p for p in sorted(SCENES_DIR.glob("*.toml"))}


def resolve_scene(spec: str | Path) -> Path:
    """The file of a scene given as a path or as the bare name of a packaged one.

    A path that exists is that file. A bare name (no folder, no ``.toml``) that
    is not a file here is the packaged scene of that name
    (:func:`packaged_scenes`), so ``"fig5"`` works outside a clone of the
    repository.

    Raises:
        SceneError: neither a file nor a packaged scene; the message lists the
            packaged ones.
    """
    path = Path(spec)
    if path.is_file():
        return path
    bare = path.name == str(spec) and path.suffix != ".toml"
    shipped = packaged_scenes()
    if bare and str(spec) in shipped:
        return shipped[str(spec)]
    msg = (
        f"{path}: scene file not found (a bare name picks a packaged scene: "
        f"{', '.join(shipped)})"
    )
    raise SceneError(msg)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file, or a packaged scene by name.

    Args:
        path: a scene file, or the bare name of a packaged scene (``"fig5"``,
            ``"quickstart"``; see :func:`resolve_scene`).

    Raises:
        SceneError: the file is missing, not TOML, or invalid; the message names
            the file, the key and the problem.
    """
    path = resolve_scene(path)
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not TOML
        data = tomllib.loads(path.read_bytes().decode("utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        msg = f"{path}: not valid TOML: {err}"
        raise SceneError(msg) from err
    except RecursionError as err:
        # tomllib parses nested arrays and inline tables recursively
        msg = f"{path}: arrays or tables nested too deeply to read (recursion limit)"
        raise SceneError(msg) from err
    except OSError as err:
        msg = f"{path}: cannot read the scene file: {err.strerror or err}"
        raise SceneError(msg) from err
    return parse_scene(data, path)
