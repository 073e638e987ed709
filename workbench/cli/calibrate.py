"""``workbench calibrate``: the Table 2 inverse problem
(:func:`workbench.paper.gain_fit.fit_gains`) — the controller parameters closest to Table
3's controlled cells, the floor, the sensitivities — as Markdown or JSON, optionally
written with its provenance."""

from __future__ import annotations

import sys

from workbench.cli.deprecated_options import RenamedOption, deprecated_alias
from workbench.cli.option_types import MAX_SEED, integer, max_workers
from workbench.core.json_output import dumps
from workbench.core.numerals import parse_integer

__all__ = ["HELP", "configure", "run"]

HELP = ("the Table 2 inverse problem: the controller parameters closest to Table 3's "
        "controlled cells, the floor, the sensitivities (minutes)")


def configure(parser, plugins=()) -> None:
    """The options of ``calibrate``, with the former names of three (``plugins``: unused,
    it has no parameter flags)."""
    parser.add_argument("--budget", default=None,
                        help="points of the global stage, 4-131072 (6 runs each; default "
                        "8192: 2-4 min on a 2-core machine, 21 min when it is shared)")
    parser.add_argument("--sample-seed", type=integer("sample_seed", 0, MAX_SEED), default=0,
                        action=RenamedOption,
                        help="seed of the sampler (default 0; as sweep's --sample-seed)")
    deprecated_alias(parser, "--seed", "--sample-seed", "sample_seed",
                     integer("sample_seed", 0, MAX_SEED))
    parser.add_argument("--sampler", default="sobol", choices=["sobol", "lhs"],
                        help="scipy.stats.qmc sampler of the global stage (default sobol)")
    parser.add_argument("--starts", type=integer("starts", 0), default=2,
                        help="local refinements per reading of Eq. 6 (default 2)")
    parser.add_argument("--local-evaluations", type=integer("local_evaluations", 0),
                        default=None, help="objective evaluations per local refinement "
                        "(default min(200, max(20, budget/16)))")
    parser.add_argument("--threads", type=integer("threads", 1, max_workers),
                        action=RenamedOption,
                        help="threads of the simulations (default: cores)")
    deprecated_alias(parser, "--workers", "--threads", "threads",
                     integer("threads", 1, max_workers))
    parser.add_argument("--out", help="also write the result with its provenance (command, "
                        "version, git commit, source hash, date) as JSON; an existing file "
                        "is replaced only if it is a previous calibrate output")
    parser.add_argument("--samples-out", action=RenamedOption,
                        help="also write the global samples (.npz; as --out, "
                        "and not the same file); both files are written or neither")
    deprecated_alias(parser, "--samples", "--samples-out", "samples_out")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")


def run(args) -> int:
    """Run ``calibrate``; the exit status."""
    from workbench.core.extras import require
    from workbench.paper.gain_fit import (
        DEFAULT_BUDGET,
        MAX_BUDGET,
        check_targets,
        fit_gains,
        write_fit,
    )
    require("sweep", "calibrate")  # its global stage is a sweep: before any work
    budget = DEFAULT_BUDGET
    if args.budget is not None:  # one message for every bad budget: fit_gains's
        try:
            budget = parse_integer(args.budget, "budget")
        except ValueError:
            raise ValueError(f"budget must be an integer in [4, {MAX_BUDGET}] (got "
                             f"{args.budget!r})") from None
    # Before minutes of work, not after: one path for both, a file calibrate did not
    # write, an unwritable directory.
    check_targets(args.out, args.samples_out)
    from workbench.explore.exports import check_suffix
    for path, option, suffix, what in ((args.out, "out", ".json", "the result"),
                                       (args.samples_out, "samples_out", ".npz",
                                        "the samples")):
        if path is not None:
            check_suffix(path, option, (suffix,), what)
    # Progress goes to stderr, the JSON to stdout: it follows stderr's terminal only.
    progress = sys.stderr.isatty()
    fit = fit_gains(budget, args.sample_seed, sampler=args.sampler, starts=args.starts,
                    local_evaluations=args.local_evaluations, threads=args.threads,
                    progress=progress)
    if args.out is not None or args.samples_out is not None:
        write_fit(fit, args.out, args.samples_out,
                  command="workbench " + " ".join(args.argv))
    if args.json:
        print(dumps(fit.to_dict(), indent=2))
        return 0
    print(fit.to_markdown(), end="")
    return 0
