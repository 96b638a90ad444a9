"""``occjax fit REC... --out DIR``: decode and solve many recordings, resumably."""

from __future__ import annotations

import json
import sys


def register(sub):
    from occjax.locate_settings import add_arguments

    p = sub.add_parser("fit", help="batch-fit recordings (resumable; parallel; Dask)", description=__doc__)
    p.add_argument("recordings", nargs="+", help="recording folders or globs (a folder of recordings is expanded)")
    p.add_argument("--out", required=True, help="output folder (re-run the same command to resume)")
    p.add_argument("--jobs", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument(
        "--executor",
        choices=("process", "dask"),
        default="process",
        help="process: --jobs local worker processes; dask: a Dask cluster (--scheduler, or a local one "
        "of --jobs workers; needs pip install 'occjax[dask]')",
    )
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: a LocalCluster)")
    add_arguments(p)  # the LocateSettings fields, as for occjax locate (checked on entry)
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bar on stderr (frames decoded, current stage)"
    )
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="draw no PNG figures (skips matplotlib: ~0.4 s per recording; the tables are the same)",
    )
    p.add_argument("--json", action="store_true", help="print the run summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from occjax.fit import fit
    from occjax.locate_settings import LocateSettings

    try:
        summary = fit(
            args.recordings,
            args.out,
            jobs=args.jobs,
            executor=args.executor,
            scheduler=args.scheduler,
            progress=not args.no_progress,
            figures=not args.no_figures,
            **LocateSettings.from_args(args).as_dict(),
        )
    except ModuleNotFoundError as exc:  # --executor dask without dask: the message says how to install it
        print(f"occjax fit: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        _print_summary(summary, args.out)
    return 0 if summary["n_failed_recordings"] == 0 else 3  # 3: some recording failed (with --json too)


def _print_summary(summary, out):
    print(
        f"{summary['n_recordings']} recording(s), {summary['n_failed_recordings']} failed; "
        f"{summary['n_frames_ok']}/{summary['n_frames']} frames located; results in {out}"
    )
    for r in summary["recordings"]:
        if r["status"] == "failed":
            print(f"  FAILED {r['recording']}: {r['reason']}")
        else:
            e = r.get("error_m") or {}
            err = f", error median {e['median'] * 100:.1f} cm, p95 {e['p95'] * 100:.1f} cm" if e else ""
            print(f"  {r['recording']}: {r.get('n_ok', '?')}/{r.get('n_frames', '?')} frames{err}")
    e = summary["error_m"]
    if e:
        print(
            f"position error: median {e['median'] * 100:.2f} cm, mean {e['mean'] * 100:.2f} cm, 95th {e['p95'] * 100:.2f} cm"
        )
