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
    ss.add_argument("--guess", metavar="RESULT_DIR", help="initial guess from a result folder")
    ss.add_argument("--max-iter", type=int, help="IPOPT max_iter override")
    ss.add_argument("--overwrite", action="store_true", help="replace an existing result in the output folder")
    ss.add_argument("--quiet", action="store_true", help="no live progress")
    ss.set_defaults(func=cmd_solve)

    st = sub.add_parser("tasks", help="list built-in tasks or print one as a template",
                        description="List built-in tasks; with NAME print its TOML (copy it as a template).")
    st.add_argument("name", nargs="?", metavar="NAME")
    st.set_defaults(func=cmd_tasks)

    try:
        from . import cli_extra  # noqa: F401  (commands added by later modules)
        cli_extra.add_commands(sub)
    except ImportError:
        pass
    return p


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
    from .solver import Progress, solve
    from .task import load_task
    task = load_task(args.task)
    out = Path(args.out) if args.out else task.output
    if (out / RESULT_JSON).exists() and not args.overwrite:
        raise OcpkitError(f"output folder {out} already holds {RESULT_JSON}; use --overwrite or another --out")
    ensure_writable_dir(out)
    opts = dict(task.solver_options)
    if args.max_iter is not None:
        opts["max_iter"] = args.max_iter
    guess = None
    g = task.guess
    if args.guess:
        guess = Result.load(args.guess)
    elif g.get("type") == "result":
        if "path" not in g:
            raise OcpkitError(f"{task.source}: field initial_guess.path missing")
        guess = Result.load(g["path"])
    random = g.get("type") == "random"
    progress = None if args.quiet else Progress(label=f"[{task.name}] ")
    if random:
        import numpy as np
        from .solver import initial_guess
        nlp = task.transcription.assemble(task.problem)
        guess = initial_guess(nlp, random=True, rng=np.random.default_rng(int(g.get("seed", 0))))
    res = solve(task.problem, task.transcription, opts, guess=guess, progress=progress, task=task.name)
    res.save(out)
    print(f"{task.name}: {res.message} (status {res.status}, {res.iterations} iterations, "
          f"objective {res.objective:.6g}, {res.wall_time:.2f} s) -> {out}")
    if res.status == -100:
        return 130
    return 0 if res.success else 1


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OcpkitError as e:
        print(f"ocpkit: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ocpkit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
