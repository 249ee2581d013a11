"""``granpde bench``, ``granpde stress`` and ``granpde warmup``: the
measurements of the solvers, and their kernels compiled into numba's cache;
the compiling notice every command gives before its imports
(:func:`announce_compiling`)."""

from __future__ import annotations

import sys
import time

from ..core.kernel_cache import PARTS, announce
from .exits import EXIT_OK
from .options import finish_command, integer

__all__ = ["add_study_parsers", "add_warmup_parser", "announce_compiling"]


def _cmd_bench(args) -> int:
    from ..studies.bench import run_bench

    start = time.perf_counter()
    result = run_bench(
        args.out, quick=args.quick, echo=not args.quiet, overwrite=args.overwrite
    )
    print(
        f"wrote {args.out}: workprecision.csv, cost.csv, "
        f"{len(result['figures'])} PNG, summary.md "
        f"({time.perf_counter() - start:.0f} s)"
    )
    return EXIT_OK


def _cmd_stress(args) -> int:
    from ..studies.executor import Executor
    from ..studies.stress import run_stress

    executor = Executor(workers=args.workers, progress=False)
    run_stress(
        args.out,
        quick=args.quick,
        executor=executor,
        echo=not args.quiet,
        overwrite=args.overwrite,
    )
    print(f"wrote {args.out}: stress.csv, stress-map.png, stress.md")
    return EXIT_OK


#: the solver parts whose kernels a command compiles before its work
_PARTS = {"steady": ["steady"], "run": PARTS, "sweep": PARTS, "warmup": PARTS}


def announce_compiling(args) -> None:
    """The compiling notice at once (milliseconds, before the imports) when
    the command's kernels are not in numba's cache yet."""
    parts = _PARTS.get(args.command, [])
    if args.command == "relax":
        parts = ["relax", "steady"] if args.compare else ["relax"]
    if parts:
        announce(parts, sys.stderr)


def _cmd_warmup(args) -> int:
    from ..studies.warmup import compile_kernels

    result = compile_kernels(PARTS, stream=sys.stderr)
    what = ", ".join(result["compiled"]) or "nothing (all cached)"
    print(f"compiled {what} in {result['seconds']:.1f} s")
    return EXIT_OK


def add_study_parsers(sub) -> None:
    """``granpde bench`` and ``granpde stress``."""
    bn = sub.add_parser("bench", help="work-precision and cost of every solver path")
    bn.add_argument("--quick", action="store_true", help="fewer repetitions, smaller n")
    bn.add_argument("--quiet", action="store_true", help="print only the summary")
    finish_command(bn, "runs/out/bench", _cmd_bench)

    ss = sub.add_parser("stress", help="both solvers over parameter-space corners")
    ss.add_argument("--quick", action="store_true", help="78 cases, not 213")
    ss.add_argument("--workers", type=integer, default=2, help="processes (2)")
    ss.add_argument("--quiet", action="store_true", help="print only the report")
    finish_command(ss, "runs/out/stress", _cmd_stress)


def add_warmup_parser(sub) -> None:
    """``granpde warmup``."""
    wu = sub.add_parser(
        "warmup",
        help="compile the solvers' kernels into numba's cache (once per install; "
        "every command does it when needed)",
    )
    wu.set_defaults(func=_cmd_warmup)
