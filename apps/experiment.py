"""Reproduces the paper's results (Hutter et al., RSS 2012) and writes results.json, plots (PNG) and a report.

Experiments: speed (hosc-bench's stages and FlatWalk's realtime factor), fig4 (swing-leg compensation,
Sec. VII-C), fig5 (required friction per force method on the stem, and support changes with Eq. 33,
Sec. VIII-A), fig6 (the SEA's LQG position controller, Sec. VIII-B), fig7 (the same controller in an idealized
and in a realistic simulation), fig9 (walking on the tree stem with and without the surface normals),
robustness (Monte-Carlo success rates with 95 % intervals), terrain (the force methods walking a slope, steps and
a rough field, beyond the paper; not part of all), solvers (the cascade against the contact-constrained hierarchy
hqp on every walking scenario, the robustness draws and less friction, beyond the paper; not part of all), trot (a
speed sweep of the trot in hybrid and all-torque mode, pushes growing until it falls and a Monte-Carlo campaign,
beyond the paper; not part of all), scaling
(the same sweep with one and two workers) and all (every one of them and an index of the paper's claims).

Trials run in local worker processes (--workers), on a Dask LocalCluster of that many processes (--dask), or
on the Dask scheduler at --scheduler. An interrupted experiment resumes: run the same command again.
Exit status: 0 when every claim holds, 1 when one does not, 2 for bad input.
"""

import argparse
import os
import sys

from hosc import LimitBlasThreads

EXIT_OK, EXIT_CLAIM_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    from hosc.experiments.common import EXPERIMENTS, MIN_TRIALS_OVER_SEEDS

    parser = argparse.ArgumentParser(
        prog="hosc-experiment", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("name", help=f"experiment: {', '.join(EXPERIMENTS)}")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--workers", type=int, default=1, help="worker processes for the trials (default 1)")
    parser.add_argument("--dask", action="store_true", help="run the trials on a Dask LocalCluster of --workers")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run the trials on this Dask scheduler")
    parser.add_argument(
        "--seeds",
        type=int,
        default=MIN_TRIALS_OVER_SEEDS,
        help=f"Monte-Carlo trials per scenario for robustness, per terrain kind and force method for terrain, "
        f"per robustness scenario and formulation for solvers (default {MIN_TRIALS_OVER_SEEDS})",
    )
    parser.add_argument(
        "--campaigns",
        metavar="NAME[,NAME]",
        help="with solvers: run the robustness campaign's draws of these scenarios only (default: every one; "
        "RoughWalk's draw 44 is run whatever they are)",
    )
    parser.add_argument(
        "--docs",
        metavar="DIR",
        help="with all: also write DIR/results.md with the plots beside it (with the experiments not part of all "
        "that were run into OUT/NAME), and the results table of the README.md next to DIR (between its results "
        "markers); with an experiment not part of all (terrain, solvers, trot): replace its section of "
        "DIR/results.md, the page's totals and both tables, and leave the rest of the page as it is",
    )
    return parser


def _error(message: str) -> int:
    print(f"hosc-experiment: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def main(argv=None) -> int:
    from hosc.experiments.common import EXPERIMENTS, Sweep
    from hosc.experiments.report import FormatMeasured
    from hosc.experiments.runner import RunAll, RunExperiment
    from hosc.experiments.sweep import DaskClient, DaskMissingError, Strict

    args = _parser().parse_args(argv)
    if args.name not in EXPERIMENTS:
        return _error(f"unknown experiment {args.name!r}; available: {', '.join(EXPERIMENTS)}")
    if args.workers < 1:
        return _error(f"--workers={args.workers} is not allowed; allowed: an integer >= 1")
    if args.seeds < 1:
        return _error(f"--seeds={args.seeds} is not allowed; allowed: an integer >= 1")
    campaigns = None
    if args.campaigns is not None:
        from hosc.experiments.robustness import ROBUSTNESS_SCENARIOS

        if args.name != "solvers":
            return _error("--campaigns needs the experiment 'solvers'")
        campaigns = tuple(name.strip() for name in args.campaigns.split(","))
        unknown = [name for name in campaigns if name not in ROBUSTNESS_SCENARIOS]
        if unknown or not campaigns or len(set(campaigns)) != len(campaigns):
            return _error(
                f"--campaigns={args.campaigns} is not allowed; allowed: distinct names among "
                f"{', '.join(ROBUSTNESS_SCENARIOS)}, separated by commas"
            )
    if args.docs:
        from hosc.experiments.common import ALL_EXPERIMENTS

        page = os.path.join(args.docs, "results.md")
        if args.name in ALL_EXPERIMENTS:
            return _error(
                f"--docs with {args.name}: an experiment part of all has its section written by "
                "hosc-experiment all --docs; allowed: all, or one not part of all ("
                + ", ".join(n for n in EXPERIMENTS if n not in (*ALL_EXPERIMENTS, "all"))
                + ")"
            )
        if args.name != "all" and not os.path.exists(page):
            return _error(f"--docs={args.docs}: {page} does not exist; write it first with hosc-experiment all --docs")
    LimitBlasThreads()
    client = None
    if args.dask or args.scheduler:
        try:
            client = DaskClient(workers=args.workers, scheduler=args.scheduler)
        except DaskMissingError as error:
            return _error(str(error))
        except OSError as error:
            return _error(f"--scheduler={args.scheduler}: cannot connect ({error})")
    sweep = Sweep(workers=args.workers, client=client, seeds=args.seeds, campaigns=campaigns)
    try:
        if args.name == "all":
            results = RunAll(args.out, sweep)
        else:
            results = RunExperiment(args.name, args.out, sweep)
    finally:
        if client is not None:
            client.close()
    results = Strict(results)
    if args.docs:
        from hosc.experiments.report import WriteResultsDoc, WriteResultsSection

        readme = os.path.join(os.path.dirname(os.path.abspath(args.docs)), "README.md")
        readme = readme if os.path.exists(readme) else None
        if args.name == "all":
            WriteResultsDoc(args.out, args.docs, readme)
            print(f"hosc-experiment: wrote {os.path.join(args.docs, 'results.md')}")
        else:
            WriteResultsSection(args.name, args.out, args.docs, readme)
            print(f"hosc-experiment: wrote the {args.name} section of {os.path.join(args.docs, 'results.md')}")
    for claim in results["claims"]:
        reasons = "".join(f"; {reason}" for reason in claim["reasons"])
        print(
            f"{'holds' if claim['holds'] else 'FAILS'}  {claim['id']} ({claim['label']}): {claim['statement']} "
            f"(measured {FormatMeasured(claim['measured'])}, target {claim['target']}{reasons})"
        )
    report = "index.md and index.html" if args.name == "all" else "report.md and report.html"
    print(f"hosc-experiment: wrote {os.path.join(args.out, 'results.json')}, {report} and plots")
    return EXIT_OK if all(c["holds"] for c in results["claims"]) else EXIT_CLAIM_FAILED


if __name__ == "__main__":
    sys.exit(main())
