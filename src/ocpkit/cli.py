"""The ``ocpkit`` command line.

Exit status: 0 success; 1 the solver did not converge (results are still written); 2 bad input
or another user-facing error (one line on stderr, nothing written); 130 interrupted.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import OcpkitError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ocpkit", description="Musculoskeletal optimal control with IPOPT.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    sp = sub.add_parser("plugins", help="list registered plugins and what they provide",
                        description="List every registered model, component, objective, constraint, "
                                    "transcription and task, with the plugin and distribution providing it.")
    sp.set_defaults(func=cmd_plugins)

    sc = sub.add_parser("check", help="finite-difference checks of registered components",
                        description="Check every Jacobian and gradient of the named registered items "
                                    "(all when none is given) against finite differences, and that the "
                                    "declared sparsity patterns are complete. Exit 1 on any mismatch.")
    sc.add_argument("names", nargs="*", metavar="NAME", help="registered model/objective/constraint names")
    sc.add_argument("--samples", type=int, default=20, help="random points per item (default 20)")
    sc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sc.set_defaults(func=cmd_check)

    ss = sub.add_parser("solve", help="solve a task file or a built-in task",
                        description="Solve TASK (a TOML task file or the name of a built-in task) and write "
                                    "result.json and trajectories.npz into the output folder.")
    ss.add_argument("task", metavar="TASK")
    ss.add_argument("--out", metavar="DIR", help="output folder (overrides the task's output.folder)")
    ss.add_argument("--guess", metavar="RESULT_DIR", help="initial guess from a result folder (the task's "
                    "initial_guess offset/advance/time_scale still apply)")
    ss.add_argument("--guess-as-is", action="store_true",
                    help="with --guess: use the result unchanged (no offset/advance/time_scale)")
    ss.add_argument("--max-iter", type=int, help="IPOPT max_iter override")
    ss.add_argument("--overwrite", action="store_true", help="replace an existing result in the output folder")
    ss.add_argument("--quiet", action="store_true", help="no live progress")
    ss.add_argument("--no-continuation", action="store_true",
                    help="ignore the task's [continuation] (solve on the task's mesh directly)")
    ss.set_defaults(func=cmd_solve)

    st = sub.add_parser("tasks", help="list built-in tasks or print one as a template",
                        description="List built-in tasks; with NAME print its TOML (copy it as a template).")
    st.add_argument("name", nargs="?", metavar="NAME")
    st.set_defaults(func=cmd_tasks)

    sp2 = sub.add_parser("paper", help="the paper's three tasks in one run",
                         description="Standing from N random guesses, straight running from the best "
                                     "standing, curved running from straight running (with and without "
                                     "leg clearance), each in OUT/<task>/, then OUT/report.md.")
    sp2.add_argument("--out", default="paper-results", metavar="DIR", help="output folder (default paper-results)")
    sp2.add_argument("--starts", type=int, default=50, help="random standing starts (default 50)")
    sp2.add_argument("--seed", type=int, default=0, help="seed of the first start (default 0)")
    sp2.add_argument("--resume", action="store_true", help="continue an existing output folder")
    sp2.add_argument("--tasks", nargs="*", metavar="TASK", help="run only these pipeline tasks")
    sp2.add_argument("--quiet", action="store_true", help="no live progress")
    sp2.add_argument("--no-continuation", action="store_true",
                     help="paper-faithful: solve running tasks on 50 intervals directly")
    sp2.add_argument("--no-early-start", action="store_true",
                     help="start curved running from the converged straight-running solution, not from "
                          "its settled iterate while straight running is still being solved")
    sp2.set_defaults(func=cmd_paper)

    sr = sub.add_parser("report", help="OpenSim files, figures and OUT/report.md of a results folder",
                        description="Write OpenSim files (.sto/.mot), figures and OUT/report.md for the "
                                    "task results in OUT/<task>/.")
    sr.add_argument("out", metavar="OUT", help="folder holding <task>/result.json")
    sr.set_defaults(func=cmd_report)

    from ocpkit_osim.fitpaths_cli import add_parser as add_fit_paths_parser
    add_fit_paths_parser(sub)
    from .study_cli import add_parsers as add_study_parsers
    add_study_parsers(sub)
    return p


def cmd_report(args) -> int:
    from .report import write_report
    print(write_report(Path(args.out)))
    return 0


def cmd_paper(args) -> int:
    from .paper import run_paper
    if args.starts < 1:
        raise OcpkitError(f"--starts must be ≥ 1; got {args.starts}")
    failures = run_paper(Path(args.out), starts=args.starts, seed=args.seed, resume=args.resume,
                         quiet=args.quiet, tasks=args.tasks, continuation=not args.no_continuation,
                         early_start=not args.no_early_start)
    return 1 if failures else 0


def cmd_plugins(args) -> int:
    from .plugins import KINDS, registry
    reg = registry()
    for kind in KINDS:
        entries = reg.entries[kind]
        print(f"{kind}:")
        if not entries:
            print("  (none)")
        for name in sorted(entries):
            e = entries[name]
            ver = f" {e.version}" if e.version else ""
            print(f"  {name:28s} plugin {e.plugin} ({e.distribution}{ver})")
    if reg.broken:   # disabled plugins (ocpkit.plugins): listed, not fatal
        print("broken:")
        for name in sorted(reg.broken):
            print(f"  {name:28s} {reg.broken[name]}")
    return 0


def cmd_check(args) -> int:
    from .testing import run_checks
    failures = run_checks(args.names or None, samples=args.samples, seed=args.seed, stream=sys.stdout)
    return 1 if failures else 0


def cmd_tasks(args) -> int:
    from .plugins import registry
    tasks = registry().entries["tasks"]
    if args.name:
        from .task import find_task
        print(find_task(args.name).read_text(), end="")
        return 0
    for n in sorted(tasks):
        print(f"{n:28s} {tasks[n].factory}")
    return 0


def cmd_solve(args) -> int:
    from .results import RESULT_JSON, Result, ensure_writable_dir
    from .run import run_task
    from .task import load_task
    task = load_task(args.task)
    out = Path(args.out) if args.out else task.output
    if (out / RESULT_JSON).exists() and not args.overwrite:
        raise OcpkitError(f"output folder {out} already holds {RESULT_JSON}; use --overwrite or another --out")
    ensure_writable_dir(out)
    opts = {"max_iter": args.max_iter} if args.max_iter is not None else {}
    guess = Result.load(args.guess) if args.guess else None
    if args.guess_as_is:
        if guess is None:
            raise OcpkitError("--guess-as-is needs --guess RESULT_DIR")
        task.guess = {"type": "result"}

    def solve_missing(name: str, folder: Path) -> Result:
        print(f"{task.name}: initial guess from task {name!r}: solving it into {folder}", file=sys.stderr)
        r = run_task(load_task(name), folder, quiet=args.quiet, continuation=not args.no_continuation)
        if not r.success:
            raise OcpkitError(f"initial-guess task {name!r} did not converge (see {folder})")
        return r

    res = run_task(task, out, guess=guess, options=opts, quiet=args.quiet, solve_missing=solve_missing,
                   continuation=not args.no_continuation)
    print(f"{task.name}: {res.message} (status {res.status}, {res.iterations} iterations, "
          f"objective {res.objective:.6g}, {res.wall_time:.2f} s) -> {out}")
    if res.status == -100:
        return 130
    return 0 if res.success else 1


def main(argv: list[str] | None = None) -> int:
    """Run one ``ocpkit`` command; returns the exit status (see :mod:`ocpkit.exits`)."""
    from .exits import run_command

    def dispatch(args_list: list[str]) -> int:
        args = _parser().parse_args(args_list)
        return int(args.func(args) or 0)
    return run_command(dispatch, list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
