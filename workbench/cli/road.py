"""``workbench road``: a road profile (t, q, qdot) as CSV
(:func:`workbench.explore.exports.write_road_csv`)."""

from __future__ import annotations

import sys

from workbench.cli.option_types import MAX_SEED, integer, real
from workbench.core.params import SETTINGS_RANGES
from workbench.roads.catalog import DEFAULT_ISO_DURATION, ROAD_NAMES, default_duration

__all__ = ["HELP", "configure", "run"]

HELP = "write a road profile (t, q, qdot) as CSV"


def configure(parser, plugins=()) -> None:
    """The options of ``road`` (``plugins``: unused, it has no parameter flags)."""
    parser.add_argument("--road", default="bump", choices=ROAD_NAMES)
    parser.add_argument("--speed", type=real("speed"),
                        help="vehicle speed on iso-* roads [m/s]")
    parser.add_argument("--seed", type=integer("seed", 0, MAX_SEED),
                        help="seed of an iso-* road (default 1)")
    parser.add_argument("--duration", type=real("duration"), help="length [s] (default 5 "
                        f"bump, {DEFAULT_ISO_DURATION:g} iso)")
    parser.add_argument("--step", type=real("step"), default=1e-3,
                        help="sample step [s] (default 1e-3)")
    parser.add_argument("--out", required=True, metavar="FILE.csv", help="CSV file to write")


def run(args) -> int:
    """Run ``road``; the exit status."""
    from workbench.core.memory import BYTES_PER_ROAD_SAMPLE, require_fits
    from workbench.explore.exports import check_output_file, write_road_csv
    # The suffix, the target and its directory before any work (as every single file).
    check_output_file(args.out, "out", (".csv",), "the road profile")
    if not 1e-9 <= args.step <= 1:
        raise ValueError(f"step must be in [1e-09, 1] s (got {args.step!r})")
    if args.duration is not None:
        SETTINGS_RANGES["duration"].check("duration", args.duration)
    duration = args.duration or default_duration(args.road)
    count = round(duration / args.step) + 1
    require_fits(BYTES_PER_ROAD_SAMPLE * count, "duration/step",
                 f"a profile of {count} samples")
    from workbench.roads.profiles import make_road
    road = make_road(args.road, args.speed, args.seed, duration=duration)
    write_road_csv(args.out, road, args.step, count, name="out")
    print(f"wrote {count} samples of {args.road} to {args.out}", file=sys.stderr)
    return 0
