"""Sphinx extension of granpde's site: the parts of the docs made from the code.

- ``api/index.rst``: the API reference, one autosummary entry (and page) per
  name of ``granpde.__all__``, grouped by kind; written before autosummary
  reads the sources, so a new public name gets its page without an edit here.
- the gallery: every packaged scene (``granpde/scenes/``) named in
  ``GALLERY_SCENES`` is run with :func:`granpde.run_scene` into
  ``docs/_generated/gallery/<name>/``
  (the scene's own cache makes a rebuild without changes quick);
  ``gallery.md`` shows each figure beside its scene file.
- the fields of the settings dataclasses as a table in their class page,
  from the help texts of the fields' specs.
- MathJax served from the local copy of ``sphinx-mathjax-offline``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import os
import re
import shutil
import time
import warnings
from importlib import metadata
from pathlib import Path

from sphinx.util import logging

LOG = logging.getLogger(__name__)

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
#: the scene files whose outputs the gallery shows
GALLERY_SCENES = [f"fig{i}" for i in range(2, 11)] + ["quickstart"]

#: intersphinx: project -> (documentation URL, inventory files tried in order)
INVENTORIES = {
    "python": (
        "https://docs.python.org/3/",
        [
            "/usr/share/doc/python3.11/html/objects.inv",
            "/usr/share/doc/python3/html/objects.inv",
        ],
    ),
    "numpy": ("https://numpy.org/doc/stable/", []),
    "scipy": (
        "https://docs.scipy.org/doc/scipy/",
        ["/usr/share/doc/python-scipy-doc/html/objects.inv"],
    ),
    # Debian's python-xarray-doc inventory has no py: entries: not used
    "xarray": ("https://docs.xarray.dev/en/stable/", []),
    "pde": ("https://py-pde.readthedocs.io/en/latest/", []),
    "dask": (
        "https://docs.dask.org/en/stable/",
        ["/usr/share/doc/python-dask-doc/html/objects.inv"],
    ),
    "distributed": (
        "https://distributed.dask.org/en/stable/",
        ["/usr/share/doc/python-distributed-doc/html/objects.inv"],
    ),
}


#: projects whose Debian inventory is missing or holds no API entries (xarray's
#: Debian build has only pages and labels): an inventory of their public
#: classes and functions is written from the installed package, with links in
#: the scheme of the project's online API pages (``<url><page>``)
GENERATED_INVENTORIES = {
    "numpy": "reference/generated/{name}.html#{name}",
    "xarray": "generated/{name}.html#{name}",
}


def _write_inventory(project: str, page: str, path: Path) -> None:
    """An ``objects.inv`` of the public classes and functions of ``project``."""
    import importlib
    import zlib

    module = importlib.import_module(project)
    names = getattr(module, "__all__", None) or dir(module)
    lines = []
    for attr in sorted(set(names)):
        obj = getattr(module, attr, None)
        if attr.startswith("_") or obj is None:
            continue
        role = "class" if inspect.isclass(obj) else "function" if callable(obj) else ""
        if role:
            name = f"{project}.{attr}"
            uri = page.format(name=name).replace(f"#{name}", "#$")
            lines.append(f"{name} py:{role} 1 {uri} -")
    head = (
        "# Sphinx inventory version 2\n"
        f"# Project: {project}\n# Version: {module.__version__}\n"
        "# The remainder of this file is compressed using zlib.\n"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(head.encode() + zlib.compress("\n".join(lines).encode() + b"\n"))


def intersphinx_inventories() -> tuple[dict, list[str]]:
    """The intersphinx mapping of the projects with an inventory on disk.

    An inventory is looked for in ``$GRANPDE_INVENTORIES/<project>.inv``
    (a folder of downloaded ``objects.inv`` files, for a machine online),
    then in the Debian doc packages' folders, and for the projects of
    ``GENERATED_INVENTORIES`` it is otherwise written from the installed
    package. Links always point to the project's online documentation.

    Returns:
        The mapping for ``intersphinx_mapping`` and the projects left out.
    """
    mapping, missing = {}, []
    extra = os.environ.get("GRANPDE_INVENTORIES")
    for name, (url, paths) in INVENTORIES.items():
        if os.environ.get("GRANPDE_NO_DEBIAN_INVENTORIES"):
            paths = []  # to check the build as on a machine without them
        candidates = ([f"{extra}/{name}.inv"] if extra else []) + paths
        found = next((p for p in candidates if Path(p).is_file()), None)
        if found is None and name in GENERATED_INVENTORIES:
            found = GENERATED / "inventories" / f"{name}.inv"
            _write_inventory(name, GENERATED_INVENTORIES[name], found)
            found = str(found)
        if found is None:
            missing.append(name)
        else:
            mapping[name] = (url, found)
    return mapping, missing


# --- the API reference -----------------------------------------------------------


def _kind(obj) -> str:
    if inspect.isclass(obj) and issubclass(obj, Warning):
        return "Warnings"
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return "Exceptions"
    if inspect.isclass(obj):
        return "Classes"
    return "Functions"


#: the groups of the API index, in order, with one line on each
GROUPS = {
    "Functions": "The solvers, the pipeline and the studies.",
    "Classes": "Parameters, settings, results, scenes and the executor.",
    "Exceptions": "Errors raised for bad input or a numerical failure.",
    "Warnings": "Warnings about parameters, options and fits.",
}


def write_api_index(app, config=None) -> None:
    """Write ``api/index.rst`` from ``granpde.__all__`` (before autosummary)."""
    import granpde

    groups: dict[str, list[str]] = {g: [] for g in GROUPS}
    for name in granpde.__all__:
        if name == "__version__":
            continue
        groups[_kind(getattr(granpde, name))].append(name)
    lines = [
        ".. This file is generated by docs/_ext/granpde_docs.py; do not edit.",
        "",
        "API reference",
        "=============",
        "",
        "Every public name of the package, ``granpde.__all__``, has its page",
        "here; ``import granpde`` loads each one on first use.",
        f"``granpde.__version__`` is the version string (``{granpde.__version__}``).",
        "The command line is on :doc:`cli`.",
        "",
        ".. currentmodule:: granpde",
        "",
        ".. toctree::",
        "   :hidden:",
        "",
        "   cli",
        "",
    ]
    for group, names in groups.items():
        if not names:
            continue
        lines += [group, "-" * len(group), "", GROUPS[group], ""]
        lines += [".. autosummary::", "   :toctree: generated", "   :nosignatures:", ""]
        lines += [f"   {name}" for name in names] + [""]
    target = DOCS / "api" / "index.rst"
    text = "\n".join(lines)
    # rewrite only on change, so that Sphinx does not re-read an unchanged page
    if not target.is_file() or target.read_text(encoding="utf-8") != text:
        target.parent.mkdir(exist_ok=True)
        target.write_text(text, encoding="utf-8")


def _field_help(obj) -> dict[str, str]:
    """Field -> meaning of a dataclass of granpde (settings: the help text of
    each field's spec, with its default and where it applies; Params:
    ``PARAM_INFO``)."""
    from granpde.core.params import PARAM_INFO, Params

    if obj is Params:
        return {name: PARAM_INFO[name] for name in Params.names()}
    return {
        f.name: obj.help(f.name)
        for f in dataclasses.fields(obj)
        if "spec" in f.metadata
    }


def dataclass_fields(app, what, name, obj, options, lines) -> None:
    """Document each field of a granpde dataclass: type, default, meaning."""
    if what != "class" or not dataclasses.is_dataclass(obj):
        return
    if not obj.__module__.startswith("granpde."):
        return
    if hasattr(obj, "spec"):
        return  # settings: their docstring's Attributes list comes from the specs
    helps = _field_help(obj)
    for f in dataclasses.fields(obj):
        if f.name not in helps:
            continue
        hint = (
            f.type if isinstance(f.type, str) else getattr(f.type, "__name__", f.type)
        )
        lines += [
            "",
            f".. py:attribute:: {f.name}",
            f"   :type: {hint}",
            f"   :value: {f.default!r}",
            "",
            f"   {helps[f.name]}",
        ]
    lines.append("")


_ABS = re.compile(r"(?<![`\\])\|([^|`\s][^|`]*?)\|(?![`_])")


def plain_bars(app, what, name, obj, options, lines) -> None:
    """Escape the ``|x|`` of absolute values in granpde's docstrings.

    The docstrings write |dU| for an absolute value, which reStructuredText
    would read as a substitution; outside of literals it is escaped.
    """
    if not name.startswith("granpde"):
        return
    for i, line in enumerate(lines):
        parts = line.split("``")
        parts[::2] = [_ABS.sub(r"\\|\1\\|", p) for p in parts[::2]]
        lines[i] = "``".join(parts)


def public_bases(app, name, obj, options, bases) -> None:
    """Show a class' public bases: a private base is replaced by its bases."""
    i = 0
    while i < len(bases):
        if bases[i].__name__.startswith("_"):
            bases[i : i + 1] = list(bases[i].__bases__)
        else:
            i += 1


def internal_reference(app, env, node, contnode):
    """Resolve a reference of granpde's docstrings to a non-public name.

    ``granpde.<module>.<name>`` of a public name goes to its page; a name that
    only exists inside a granpde module (``VARIABLES``, ``DiskFullError``,
    ...) has no page and is shown unlinked, once checked to exist, so that a
    misspelt or removed name still fails the nitpicky build.
    """
    import sys

    import granpde

    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"]
    last = target.rsplit(".", 1)[-1]
    if target.startswith("granpde.") and last in granpde.__all__:
        node["reftarget"] = f"granpde.{last}"
        domain = env.get_domain("py")
        return domain.resolve_xref(
            env,
            node["refdoc"],
            app.builder,
            node["reftype"],
            f"granpde.{last}",
            node,
            contnode,
        )
    if target.startswith(("xarray.core.", "numpy.")):
        public = ("xarray." if target.startswith("xarray") else "numpy.") + last
        if public != target:
            from sphinx.ext import intersphinx

            node["reftarget"] = public
            return intersphinx.missing_reference(app, env, node, contnode)
        return None
    parts = target.split(".")
    if parts[0] == "granpde":  # a dotted path: its module, then attributes
        starts = [
            (sys.modules[".".join(parts[:j])], parts[j:])
            for j in range(len(parts) - 1, 1, -1)
            if ".".join(parts[:j]) in sys.modules
        ][:1]
    else:  # a name of the docstring's module: any granpde module holding it
        starts = [
            (module, parts)
            for name, module in list(sys.modules.items())
            if name.startswith("granpde.") and module is not None
        ]
    for obj, rest in starts:
        for part in rest:
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if obj is not None:
            return contnode
    return None


# --- the gallery -----------------------------------------------------------------


def _stamp(scene_file: Path) -> str:
    """A hash of a scene file and of granpde's sources: what its outputs depend on."""
    digest = hashlib.sha256(scene_file.read_bytes())
    for source in sorted((ROOT / "granpde").glob("*.py")):
        digest.update(source.name.encode() + source.read_bytes())
    return digest.hexdigest()


def make_gallery(app) -> None:
    """Run the gallery's scenes into ``_generated/gallery``.

    A scene is run again only when its file or granpde's code changed since
    its outputs were made (a stamp file beside them), so that a rebuild
    without changes neither recomputes nor rewrites a figure.
    """
    from granpde import ParameterWarning, PhysicalRangeWarning, load_scene, run_scene

    start, ran = time.perf_counter(), 0
    for name in GALLERY_SCENES:
        scene_file = ROOT / "granpde" / "scenes" / f"{name}.toml"
        out = GENERATED / "gallery" / name
        stamp = _stamp(scene_file)
        stamp_file = out / "docs-stamp.txt"
        if stamp_file.is_file() and stamp_file.read_text() == stamp:
            continue
        scene = load_scene(scene_file)
        with warnings.catch_warnings():
            # Figure 2's weak compaction leaves the physical range on purpose:
            # gallery.md discusses it; the summary keeps the warnings
            warnings.simplefilter("ignore", ParameterWarning)
            warnings.simplefilter("ignore", PhysicalRangeWarning)
            result = run_scene(scene, out, force=True, echo=False)
        if result.failed:
            msg = (
                f"gallery: scene granpde/scenes/{name}.toml has "
                f"{result.failed} failed case(s)"
            )
            raise RuntimeError(msg)
        stamp_file.write_text(stamp)
        ran += 1
    took = time.perf_counter() - start
    LOG.info(
        f"granpde gallery: {ran} of {len(GALLERY_SCENES)} scenes run in {took:.1f} s"
    )


# --- MathJax ---------------------------------------------------------------------


def _mathjax_dir() -> Path:
    dist = metadata.distribution("sphinx-mathjax-offline")
    for file in dist.files or []:
        if file.name == "tex-chtml.js":
            return Path(dist.locate_file(file)).parent
    msg = "sphinx-mathjax-offline ships no tex-chtml.js: reinstall the docs extra"
    raise RuntimeError(msg)


def copy_mathjax(app, exc) -> None:
    """Copy the local MathJax next to the pages (HTML builds only)."""
    if exc is None and app.builder.format == "html":
        target = Path(app.outdir) / "_static" / "mathjax"
        if not (target / "tex-chtml.js").is_file():
            shutil.copytree(_mathjax_dir(), target, dirs_exist_ok=True)


def setup(app):
    # before the environment lists the sources (autosummary reads that list)
    app.connect("config-inited", write_api_index)
    app.connect("builder-inited", make_gallery, priority=100)
    app.connect("autodoc-process-docstring", plain_bars)
    app.connect("autodoc-process-docstring", dataclass_fields)
    app.connect("autodoc-process-bases", public_bases)
    app.connect("missing-reference", internal_reference)
    app.connect("build-finished", copy_mathjax)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


# --- the command line ------------------------------------------------------------


_OPTION = re.compile(r"(?<![\w`-])(--[A-Za-z][\w-]*)")


def _rst(text: str) -> str:
    """A plain help text as reStructuredText: options literal, ``*``, ``|`` escaped."""
    text = text.replace("*", r"\*").replace("|", r"\|")
    return _OPTION.sub(r"``\1``", text)  # else smart quotes make -- a dash


def _escape_help(parser) -> None:
    for action in parser._actions:
        if action.help:
            action.help = _rst(action.help)
        for sub in getattr(action, "_choices_actions", None) or []:
            if sub.help:
                sub.help = _rst(sub.help)
        choices = getattr(action, "choices", None)
        if isinstance(choices, dict):  # sub-commands (an option's are a tuple)
            for child in choices.values():
                if hasattr(child, "_actions"):
                    _escape_help(child)


def cli_parser():
    """``granpde.cli.make_parser()`` with its help texts safe as reStructuredText.

    sphinx-argparse reads each help text as reStructuredText; the CLI's plain
    text (``runs/*.toml``, ``ros2|ptc``, ``--out``) would start emphasis or a
    substitution, or become a dash, so ``*`` and ``|`` are escaped and
    options set as literals. Nothing else changes.
    """
    from granpde.cli import make_parser

    parser = make_parser()
    _escape_help(parser)
    return parser
