"""``torch-ising beyond``: agents beyond the paper's sizes (N_h = 1 .. 1024): plan, run, report.

Three steps ([`torch_ising.reproduction.beyond_run`][] says what is run and why it departs from
the paper; [`torch_ising.reproduction.beyond_report`][] what the report holds):

    torch-ising beyond plan                       # wall time per stage, from measured costs
    torch-ising beyond run OUT                    # train and sweep (resumable; hours)
    torch-ising beyond run OUT --spin-bath 1 2 .. # the spin-bath agents (a second process)
    torch-ising beyond run OUT --sweep-check      # two sizes again with 10x the sweeps
    torch-ising beyond report --run OUT --out DIR # compact arrays, then report and figures
    torch-ising beyond report --from-arrays DIR/arrays --out DIR   # rebuild, no sampling

``run`` trains the bodies' agents smallest sizes first and sweeps each size as soon as it is
trained, so a run cut short holds whole sizes; rerunning the same command resumes it.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from torch_ising._utils.validation import InputError
from torch_ising.reproduction import beyond
from torch_ising.reproduction.beyond_report import build, collect
from torch_ising.reproduction.beyond_run import (BODIES, NEW_SIZES, BeyondRun, run_beyond,
                                                 run_spin_bath, run_sweep_check)


def _plan(args: argparse.Namespace) -> int:
    path = Path(args.costs)
    if not path.is_file():
        raise InputError(f"--costs {path}: no such file (write one with "
                         f"benchmarks/bench_large_agents.py --json FILE)")
    train, sweep = beyond.load_costs(path)
    print("## The paper's protocol at N_h = 128..1024\n")
    print(beyond.format_plan(beyond.PAPER_PROTOCOL, train, sweep, args.cores))
    r = BeyondRun()
    ours = replace(beyond.PAPER_PROTOCOL, trials=r.trials_new, sweeps_per_beta=r.sweeps,
                   betas=r.log_betas + r.refined_betas, sizes=r.new_sizes, bodies=r.bodies)
    print("\n## What `torch-ising beyond run` runs at N_h = 128..1024 (defaults)\n")
    print(beyond.format_plan(ours, train, sweep, args.cores))
    fitted, why = beyond.fit_budget(train, sweep, args.budget_hours, args.cores)
    print(f"\n## The paper's protocol cut to {args.budget_hours:g} h on {args.cores} cores\n")
    print(beyond.format_plan(fitted, train, sweep, args.cores))
    print("\n" + why.replace("; ", ".\n") + ".")
    return 0


def _run(args: argparse.Namespace) -> int:
    run = BeyondRun(bodies=tuple(args.bodies), new_sizes=tuple(args.new_sizes),
                    trials_new=args.trials_new, sweeps=args.sweeps, seed=args.seed)
    say = None if args.quiet else print
    if args.sweep_check:
        run_sweep_check(run, args.out, progress=not args.quiet, log=say)
    elif args.spin_bath is not None:
        run_spin_bath(run, args.out, args.spin_bath or run.sizes, progress=not args.quiet,
                      log=say)
    else:
        run_beyond(run, args.out, progress=not args.quiet, log=say)
    return 0


def _report(args: argparse.Namespace) -> int:
    if (args.run is None) == (args.from_arrays is None):
        raise InputError("give --run RUN_FOLDER (collect its arrays, then build) or "
                         "--from-arrays ARRAYS (build only), not both")
    out = Path(args.out)
    if args.run is not None:
        if not (Path(args.run) / "run.json").is_file():
            raise InputError(f"--run {args.run}: not a folder of `torch-ising beyond run` "
                             f"(no run.json)")
        arrays = out / "arrays"
        collect(args.run, arrays)
    else:
        arrays = Path(args.from_arrays)
        if not (arrays / "run.json").is_file():
            raise InputError(f"--from-arrays {arrays}: no run.json (write the arrays with "
                             f"--run first)")
    report = build(arrays, out)
    if not args.quiet:
        print(f"wrote {report}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``beyond`` subcommand (plan, run, report) to ``subparsers``."""
    p = subparsers.add_parser("beyond", help="agents up to N_h = 1024: plan, run, report",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="step", required=True, metavar="{plan,run,report}")
    plan = sub.add_parser("plan", help="hours per stage from measured per-update costs")
    plan.add_argument("--costs", default="benchmarks/results/large_agents_costs.json",
                      help="bench_large_agents.py --json output (default: the committed one)")
    plan.add_argument("--budget-hours", type=float, default=3.0)
    plan.add_argument("--cores", type=int, default=2)
    plan.set_defaults(func=_plan)
    run = sub.add_parser("run", help="train and sweep every body and size (resumable)")
    run.add_argument("out", help="the run folder")
    run.add_argument("--bodies", nargs="+", default=list(BODIES))
    run.add_argument("--new-sizes", nargs="+", type=int, default=list(NEW_SIZES))
    run.add_argument("--trials-new", type=int, default=BeyondRun.trials_new,
                     help="trials at the new sizes (default %(default)s)")
    run.add_argument("--sweeps", type=int, default=BeyondRun.sweeps,
                     help="recorded sweeps per agent and beta (default %(default)s)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--spin-bath", nargs="*", type=int, default=None, metavar="N_H",
                     help="run the spin-bath agents of these N_h instead (none: all sizes)")
    run.add_argument("--sweep-check", action="store_true",
                     help="instead: Mountain Car N_h = 16, 128 again with 10x the sweeps")
    run.add_argument("--quiet", action="store_true")
    run.set_defaults(func=_run)
    rep = sub.add_parser("report", help="compact arrays, report and figures")
    rep.add_argument("--run", default=None, help="a run folder: collect its arrays first")
    rep.add_argument("--from-arrays", default=None, help="build from these arrays only")
    rep.add_argument("--out", required=True, help="the report folder")
    rep.add_argument("--quiet", action="store_true")
    rep.set_defaults(func=_report)
