"""``facedrive bench NAME``: the paper's experiments, written as CSV, PNG and Markdown.

Kept free of heavy imports: :func:`register` runs whenever the ``facedrive`` parser is built.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import FaceDriveError

__all__ = ["register", "cmd_bench"]

_NAMES = ("beta", "selection", "extra-labels", "compare", "all")


def register(subparsers) -> None:
    """Add the ``bench`` command to the ``facedrive`` subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    Examples
    --------
    >>> import argparse
    >>> parser = argparse.ArgumentParser(prog="facedrive")
    >>> register(parser.add_subparsers(dest="command"))
    >>> parser.parse_args(["bench", "beta", "--quick"]).quick
    True
    """
    p = subparsers.add_parser(
        "bench", help="reproduce the paper's experiments (section 4) against the baselines",
        description="Run the paper's experiments on the ICT head and write CSV tables, PNG plots, rendered "
                    "pictures and Markdown into DIR: beta (fig. 7), selection (fig. 9-11), extra-labels "
                    "(fig. 14-15), compare (fig. 20-22), or all of them plus results.md with the paper's claims "
                    "checked against the measurements. RMS errors are in cm.",
        epilog="The default sizes are the paper's (50 dense pairs in compare and fig. 15) and take long on a "
               "small machine; --quick runs everything in a few minutes.")
    p.add_argument("name", choices=_NAMES, metavar="NAME", help=f"experiment: {' | '.join(_NAMES)}")
    p.add_argument("-o", "--output", default="bench-out", metavar="DIR",
                   help="output folder, created if missing (default: bench-out)")
    p.add_argument("--quick", action="store_true", help="small sizes (2-3 pairs, fewer betas / extras / draws)")
    p.add_argument("--pairs", type=int, default=None, metavar="N",
                   help="face pairs for every experiment, instead of the size level's counts")
    p.add_argument("--seed", type=int, default=0,
                   help="base seed of the pairs and random feature vertices (default: 0)")
    p.add_argument("--docs", action="store_true",
                   help="with 'all': also write docs/results.md, images copied to docs/img/results/")
    p.add_argument("--docs-dir", default="docs", metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--data", default=None, metavar="DIR",
                   help="folder with ict-facekit/ (80 identities) and makehuman/ for the planned-layout comparison "
                        "in selection (default: the bundled ICT subset only)")
    p.add_argument("--no-pictures", action="store_true", help="skip the rendered mesh pictures")
    p.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # seconds-long sizes, for the tests
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    """Run the experiments named by ``args.name``; print the files written to stdout."""
    from . import EXPERIMENTS, BenchConfig, run_experiments
    from .report import write_results

    if args.docs and args.name != "all":
        raise FaceDriveError("--docs: only with 'all' (results.md covers every experiment)")
    config = BenchConfig(out=Path(args.output), seed=args.seed, quick=args.quick, tiny=args.tiny, pairs=args.pairs,
                         progress=not args.no_progress, pictures=not args.no_pictures,
                         data=args.data)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    results = run_experiments(names, config)
    for result in results:
        print(f"{result.name}: {result.seconds:.1f} s")
        for verdict in result.verdicts:
            print(f"  {verdict.status:13s} {verdict.claim}")
        for name in list(result.tables) + [f"{result.name.replace('-', '_')}.md"] + list(result.figures):
            print(f"  {config.out / name}")
    if args.name == "all":
        command = "facedrive bench all" + (" --quick" if args.quick else "") + (
            f" --pairs {args.pairs}" if args.pairs is not None else "") + (
            f" --seed {args.seed}" if args.seed else "") + (" --tiny" if args.tiny else "")
        for path in write_results(results, config, command, Path(args.docs_dir) if args.docs else None):
            print(f"wrote {path}")
    sys.stdout.flush()
    return 0
