"""The ``desn compare`` command.

``toolkit/cli.py`` wires it in with ``add_parser(subparsers)``, which sets
``func=main_compare``; ``python -m toolkit.compare TASK ...`` runs the same alone.
A :class:`~toolkit._errors.ConfigError` ends as one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .._errors import ConfigError
from .._io import write_metadata
from .._params import suggest
from ..experiments import CONTROLLERS, EXPERIMENTS, check_out, get_experiment
from ._runner import HARDWARE, MAX_STARTS, STUDIES, Batching, CompareOptions, compare

PROG = "desn compare"
DESCRIPTION = (
    "Compare the dESN with LQR, NMPC, linear MPC and delayed feedback on a task: every "
    "controller from the same starts on the attractor, with the same simulator. Writes "
    "DIR/compare.json, DIR/compare.md, DIR/compare.html and figures; the robustness "
    "studies (measurement noise, model mismatch, input bounds) go into the same report.")


def _matrix(text: str, what: str) -> float | np.ndarray:
    """``"0.1"`` -> 0.1; ``"1,2,3"`` -> a diagonal; ``"1,0;0,1"`` -> a matrix."""
    try:
        if ";" in text:
            return np.array([[float(v) for v in row.split(",")] for row in text.split(";")])
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--{what} {text!r}: give a number, a comma list (diagonal) or rows "
                          "'a,b;c,d'") from None
    return vals[0] if len(vals) == 1 else np.array(vals)


def _names(values: Iterable[str] | None, allowed: Sequence[str], what: str) -> list[str]:
    out: list[str] = []
    for v in values or ():
        out += [s.strip() for s in v.split(",") if s.strip()]
    for name in out:
        if name not in allowed:
            raise ConfigError(f"--{what} {name!r}{suggest(name, allowed)}; choose from {', '.join(allowed)}")
    return out


def configure_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``desn compare`` to ``parser``."""
    parser.add_argument("task", metavar="EXPERIMENT",
                        help=f"one of {', '.join(n for n, e in EXPERIMENTS.items() if e.compare)}, or "
                             "FILE.py:NAME / module:NAME (an Experiment with compare settings)")
    parser.add_argument("--controllers", nargs="+", metavar="NAME",
                        help=f"controllers (default: the task's list); from {', '.join(CONTROLLERS)}")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], metavar="S",
                        help="seeds: each draws its starts on the attractor and trains its own dESN "
                             "(default: 0)")
    parser.add_argument("--starts", type=int, default=5, metavar="N",
                        help="initial conditions on the attractor per seed (default 5)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default results/compare/EXPERIMENT)")
    parser.add_argument("--studies", nargs="*", default=None, metavar="STUDY",
                        help=f"robustness studies among {', '.join(STUDIES)} (default: all; "
                             "give none for the nominal comparison only)")
    parser.add_argument("--robust-starts", type=int, default=None, metavar="N",
                        help="starts per seed in the robustness studies (default: --starts)")
    parser.add_argument("--batch", type=int, default=None, metavar="B",
                        help="a reservoir row's starts of one seed per kernel call (default "
                             f"{Batching().size}, from {Batching().min_size} starts on; 1: one by one)")
    parser.add_argument("--Q", default=None, metavar="Q",
                        help="state weight of every model-based design: number, diagonal 'a,b,c' or rows")
    parser.add_argument("--R", default=None, metavar="R", help="input weight, same forms as --Q")
    parser.add_argument("--horizon", type=int, default=None, metavar="N", help="MPC horizon in samples")
    parser.add_argument("--v-max", type=float, default=None, metavar="V",
                        help="input bound of the MPCs in the nominal comparison")
    parser.add_argument("--hardware", default="none", metavar="BOARD",
                        help="none (floating point, default) or paper: every row on the emulated "
                             "board (toolkit.hardware.PAPER_BOARD: ADCs, one tick of computation, "
                             "latency, DAC); nominal comparison only")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.set_defaults(func=main_compare)
    return parser


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Register ``compare`` on the ``desn`` sub-parsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``parser.add_subparsers()`` returned.
    """
    parser = subparsers.add_parser("compare", help="compare the dESN with model-based controllers",
                                   description=DESCRIPTION)
    return configure_parser(parser)


def main_compare(args: argparse.Namespace) -> int:
    """Run ``desn compare`` for parsed ``args``; 0 on success, 2 on a configuration error."""
    from ._report import write_report

    try:
        experiment = get_experiment(args.task)
        out = check_out(args.out or Path("results") / "compare" / experiment.name)
        controllers = _names(args.controllers, list(CONTROLLERS), "controllers") or None
        if args.hardware not in HARDWARE:
            raise ConfigError(f"--hardware {args.hardware!r}{suggest(args.hardware, HARDWARE)}; choose from "
                              f"{', '.join(HARDWARE)}")
        studies = ((list(STUDIES) if args.hardware == "none" else []) if args.studies is None
                   else _names(args.studies, STUDIES, "studies"))
        options = CompareOptions(
            Q=_matrix(args.Q, "Q") if args.Q is not None else None,
            R=_matrix(args.R, "R") if args.R is not None else None,
            horizon=args.horizon, v_max=args.v_max)
        if args.robust_starts is not None and args.robust_starts < 1:
            raise ConfigError(f"--robust-starts {args.robust_starts}: must be a positive integer")
        if args.batch is not None and not 1 <= args.batch <= MAX_STARTS:
            raise ConfigError(f"--batch {args.batch}: must be an integer in [1, {MAX_STARTS}] (1: one by one)")
        batching = Batching() if args.batch is None else Batching(size=args.batch)
        log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        result = compare(experiment, controllers=controllers, seeds=args.seeds, n_starts=args.starts,
                         options=options, studies=studies, robust_starts=args.robust_starts, log=log,
                         progress=not args.quiet, hardware=args.hardware, batching=batching)
        paths = write_report(result, out, figures=not args.no_figures)
        write_metadata(out, wall_seconds=result.seconds, experiment=experiment.name,
                       source=experiment.source)
    except ConfigError as exc:
        print(f"desn compare: error: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"wrote {paths['json']}, {paths['markdown']}, {paths['html']}", file=sys.stderr)
    for row in result.rows:
        succ = "-" if row["successes"] is None else f"{row['successes']}/{row['starts']}"
        print(f"{row['controller']:20s} {succ:>6s}  final {_g(row['final_error'])}  "
              f"mean {_g(row['mean_error'])}  step {_g(row['step_seconds_median'])} s")
    return 0


def _g(x: Any) -> str:
    return "-" if x is None else f"{x:.3g}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m toolkit.compare``."""
    parser = configure_parser(argparse.ArgumentParser(prog=PROG, description=DESCRIPTION))
    return main_compare(parser.parse_args(argv))
