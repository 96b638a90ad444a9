"""``occjax study --out DIR [--quick]``: uncertainty and error-propagation studies."""

from __future__ import annotations

import os


def register(subparsers):
    from occjax.study import STUDIES

    p = subparsers.add_parser(
        "study",
        help="run the uncertainty / error-propagation / paper-figure studies (PNG + CSV + summary.md)",
        description="Monte Carlo vs first-order vs CRLB error propagation, the paper's Figs. 29/32/33 "
        "re-made, the f-depth degeneracy, emcee vs Laplace, coverage, and the channel (eq. 26-37). "
        "Progress (which study, compiling) goes to stderr. "
        "Compiled XLA programs are cached in $OCCJAX_JAX_CACHE (default ~/.cache/occjax/jax; "
        "set it empty to disable).",
    )
    p.add_argument("--out", required=True, help="output directory (created)")
    p.add_argument("--quick", action="store_true", help="reduced trial counts (smoke run)")
    p.add_argument("--seed", type=int, default=0, help="random seed of every study (default 0)")
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        choices=list(STUDIES),
        metavar="STUDY",
        help="run only these studies: " + "; ".join(f"{k} ({v})" for k, v in STUDIES.items()),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=_run)


def _run(args):
    import jax

    from occjax.cli._progress import Progress

    cache = os.environ.get("OCCJAX_JAX_CACHE", os.path.expanduser("~/.cache/occjax/jax"))
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    from occjax.study import STUDIES
    from occjax.study.run import run_study

    prog = Progress(not args.no_progress)

    def stage(name, i, n):
        prog.stage(f"study {i}/{n}: {name}, {STUDIES[name]} (compiles on the first run)", f"study {name}")

    s = run_study(args.out, quick=args.quick, seed=args.seed, only=args.only, stage=stage)
    prog.done()
    times = ", ".join(f"{k} {v:.0f} s" for k, v in s["timings_s"].items())
    print(f"occjax study: wrote {args.out}/summary.md ({times})")
    return 0
