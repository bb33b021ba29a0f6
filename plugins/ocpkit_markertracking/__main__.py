"""``python -m ocpkit_markertracking --out DIR``: the eight simulations, metrics and report."""

from __future__ import annotations

import argparse
import sys

from ocpkit.errors import OcpkitError


def main(argv=None) -> int:
    from .pipeline import GUESSES, SIMULATIONS, run

    p = argparse.ArgumentParser(
        prog="python -m ocpkit_markertracking",
        description="Marker and GRF tracking of Participant_02 (Nitschke et al. 2023): "
        "two standing problems, then three motions by marker and by angle "
        "tracking, metrics, OpenSim files, figures and OUT/report.md.",
    )
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--tasks", nargs="*", metavar="NAME", help=f"only these ({', '.join(SIMULATIONS)})")
    p.add_argument("--starts", type=int, default=10, help="random starts of each standing problem (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--guess",
        choices=GUESSES,
        default="data",
        help="motion initial guess: data (default) or standing (the reference's)",
    )
    p.add_argument("--report-only", action="store_true", help="only write metrics, files and report.md")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    try:
        if a.report_only:
            from .report import write_report

            print(write_report(a.out))
            return 0
        return run(a.out, tasks=a.tasks, starts=a.starts, seed=a.seed, guess=a.guess, quiet=a.quiet)
    except OcpkitError as e:
        print(f"ocpkit: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ocpkit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
