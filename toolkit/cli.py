"""The ``desn`` command line: a thin shell over :mod:`toolkit.experiments` and the command rooms.

Exit codes (stated once, :data:`EXIT_CODES`): 0 the command ran and, for ``desn run``, the
plant was controlled; 2 bad input (one line on stderr, before any work); 3 the run
finished and was written but diverged or did not control the plant (a warning line says
why); 130 interrupted. Every error a user can cause ends as one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence, TextIO

from . import benchmark as _benchmark_room
from . import compare as _compare_room
from . import hardware as _hardware_room
from . import reproduce as _reproduce_room
from . import sweep as _sweep_room
from ._errors import ConfigError
from ._io import write_metadata

if TYPE_CHECKING:
    from .experiments import Experiment, Limits, RunResult

#: exit status -> meaning
EXIT_CODES = {0: "ok", 2: "bad input (one line on stderr, before any work)",
              3: "the run finished but diverged or did not control the plant (result written)",
              130: "interrupted"}


def _fmt(value: Any, spec: str = ".3g") -> str:
    return "-" if value is None else format(value, spec)


def _print_table(result: RunResult, file: TextIO = sys.stdout) -> None:
    print(f"{'layer':>5} {'nodes':>5} {'c':>7} {'inversion':>10} {'control err':>12} {'rms |v|':>9} "
          f"{'max |v|':>9} {'train s':>8}", file=file)
    for row in result.layers:
        print(f"{row.layer:>5} {row.nodes:>5} {_fmt(row.c):>7} {_fmt(row.inversion_error):>10} "
              f"{_fmt(row.control_error):>12} {_fmt(row.control_rms):>9} "
              f"{_fmt(row.control_max):>9} {_fmt(row.train_seconds, '.2f'):>8}", file=file)


def _ours(result: RunResult, key: str) -> Any:
    """Our value of a paper figure's key (``layer4_over_layer1``, ``control_error``, ...)."""
    data = result.to_json()
    if key in data and not isinstance(data[key], (dict, list)):
        return data[key]
    layers = data.get("layers") or []
    if key.startswith("layer") and "_over_layer" in key and layers:
        a, b = key[len("layer"):].split("_over_layer")
        field = "control_rmse_mean" if "control_rmse_mean" in layers[0] else "control_error"
        try:
            num, den = layers[int(a) - 1][field], layers[int(b) - 1][field]
        except (ValueError, IndexError, KeyError):
            return None
        return num / den if num is not None and den else None
    if key.startswith("layer") and "_" in key and layers:
        idx, _, field = key[len("layer"):].partition("_")
        if idx.isdigit() and int(idx) <= len(layers):
            name = {"rmse": "control_rmse_mean", "rmse_std": "control_rmse_std"}.get(field, field)
            return layers[int(idx) - 1].get(name)
    if layers and key in layers[-1]:
        return layers[-1][key]
    return None


def _limits(args: argparse.Namespace) -> Limits:
    from .experiments import Limits, memory_limit_from

    steps = getattr(args, "max_steps", None)
    return Limits(memory=memory_limit_from(getattr(args, "max_memory", None)),
                  **({"steps": int(steps)} if steps is not None else {}))


def cmd_run(args: argparse.Namespace) -> int:
    from .experiments import check_out, check_seed, get_experiment, run

    exp = get_experiment(args.preset)
    overrides = exp.parse(args.set)
    if args.auto:
        exp, overrides = _auto(exp, overrides, quiet=args.quiet)
    check_seed(args.seed)
    limits = _limits(args)
    out = check_out(Path(args.out) if args.out else Path("results") / "run" / exp.name / f"seed{args.seed}")
    exp.with_overrides(overrides).validate(limits=limits)
    progress = not args.quiet

    def on_layer(i: int, row: dict[str, Any]) -> None:
        if progress:
            print(f"  layer {row['layer']}: control error {_fmt(row['control_error'])}", file=sys.stderr)

    result = run(exp, seed=args.seed, overrides=overrides, out=out, progress=progress,
                 figures=not args.no_figures, on_layer=on_layer, limits=limits)
    write_metadata(out, wall_seconds=result.wall_seconds, experiment=exp.name, source=exp.source)
    print(f"{result.preset} (seed {args.seed}): status {result.status}"
          + (f" at t = {result.t_diverged:.6g}" if result.t_diverged is not None else ""))
    _print_table(result)
    print(f"uncontrolled error {_fmt(result.uncontrolled_error)}; "
          f"{_fmt(result.sim_steps_per_second, '.3g')} RK4 steps/s; wall {result.wall_seconds:.1f} s")
    for key, value in result.paper.items():
        print(f"paper: {key} {value:g}; ours {_fmt(_ours(result, key))}")
    files = ["result.json", "metadata.json", *result.figures]
    if result.controller:
        files += ["controller.json", "controller.npz"]
    print(f"wrote {out}/: {', '.join(files)}")
    for w in result.warnings:
        print(f"desn: warning: {w}", file=sys.stderr)
    return 0 if result.controlled else 3


def _auto(exp: Experiment, overrides: dict[str, Any], *, quiet: bool) -> tuple[Experiment, dict[str, Any]]:
    """``--auto``: c, delta, lambda, sigma, p and the step h from the free run (one rule,
    :func:`toolkit.rc.auto_hyperparameters`); explicit ``--set`` values win."""
    from .benchmark import auto_overrides
    from ._errors import check

    auto, h = auto_overrides(exp)
    if h != exp.build_plant().h:
        check(exp.runner is None, f"--auto: experiment {exp.name!r} has its own runner, which keeps its "
                                  f"plant's step h = {exp.build_plant().h:g}, and the rule chose h = {h:g}; "
                                  "give --set values by hand")
        factory = exp.plant
        exp = exp.replace(plant=lambda: factory().replace(h=h))
    if not quiet:
        print("--auto: " + ", ".join(f"{k} = {v:.3g}" for k, v in auto.items()) + f", h = {h:g}",
              file=sys.stderr)
    return exp, {**auto, **overrides}


def cmd_list(args: argparse.Namespace) -> int:
    from .experiments import DESN_PARAMETERS, EXPERIMENTS, get_experiment

    if args.experiment:
        exp = get_experiment(args.experiment)
        print(f"{exp.name}: {exp.description}")
        print(f"{'name':14s} {'type':5s} {'value':>12s}  meaning")
        for name, p in exp.params.items():
            value = exp.design.get(name, p.default)
            value = "-" if value is None else ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
            rng = f" ({p.constraint.describe()})" if p.constraint is not None else ""
            print(f"{name:14s} {p.type.__name__:5s} {value:>12s}  {p.help}{rng}")
        return 0
    width = max(len(n) for n in EXPERIMENTS)
    print(f"{'experiment':{width}s}  {'layers':>6s}  {'compare':7s}  description")
    for name, exp in EXPERIMENTS.items():
        layers = exp.design.get("layers", 1)
        print(f"{name:{width}s}  {layers:>6}  {'yes' if exp.compare else '-':7s}  {exp.description}")
    print("\n--set names of every experiment (desn list EXPERIMENT shows values and its own names):")
    for p in DESN_PARAMETERS:
        rng = f" ({p.constraint.describe()})" if p.constraint is not None else ""
        print(f"  {p.name:9s} {p.help}{rng}")
    return 0


def cmd_circuit_params(args: argparse.Namespace) -> int:
    from .experiments import CIRCUIT_PARAMETERS

    for p in CIRCUIT_PARAMETERS:
        print(f"{p.name:12s} {p.type.__name__:5s} {p.help} [default {p.default!r}]")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``desn`` argument parser with every sub-command."""
    from importlib import metadata

    try:
        version = metadata.version("desn-toolkit")
    except metadata.PackageNotFoundError:  # pragma: no cover - not installed
        from . import __version__ as version
    parser = argparse.ArgumentParser(
        prog="desn", description="Model-free control with deep reservoir computing.",
        epilog="exit codes: " + "; ".join(f"{k} {v}" for k, v in EXIT_CODES.items()))
    parser.add_argument("--version", action="version", version=f"desn {version}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run an experiment and write result.json, figures and the controller")
    run.add_argument("preset", metavar="EXPERIMENT",
                     help="a name of `desn list`, or FILE.py:NAME / module:NAME (your own Experiment)")
    run.add_argument("--seed", type=int, default=0, help="seed of reservoirs, exploration and noise (>= 0)")
    run.add_argument("--out", help="output directory (default results/run/EXPERIMENT/seedS)")
    run.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="override a hyperparameter in the paper's symbols; VALUE may be a "
                          "comma-separated per-layer list")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress output")
    run.add_argument("--auto", action="store_true",
                     help="derive c, delta, lambda, sigma, p and the step h from the free run "
                          "(toolkit.rc.auto_hyperparameters); --set values still win")
    run.add_argument("--max-memory", default=None, metavar="BYTES",
                     help="refuse a configuration estimated to need more (default: the available memory)")
    run.add_argument("--max-steps", type=float, default=None, metavar="N",
                     help="refuse a configuration of more integration steps (default 2e9)")
    run.set_defaults(func=cmd_run)
    lst = sub.add_parser("list", help="list experiments, or one experiment's --set names and values")
    lst.add_argument("experiment", nargs="?", help="show this experiment's parameters")
    lst.set_defaults(func=cmd_list)
    par = sub.add_parser("circuit-params", help="list the --set names of circuit-switch and circuit-fpga")
    par.set_defaults(func=cmd_circuit_params)
    _sweep_room.add_parser(sub)
    _compare_room.add_parser(sub)
    _hardware_room.add_parser(sub)
    _reproduce_room.add_parser(sub)
    _benchmark_room.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``desn`` command; returns its exit status (:data:`EXIT_CODES`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"desn: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("desn: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
