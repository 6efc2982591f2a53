"""The ONE table of controllers: each a small spec with a build function.

A new controller family is one :class:`ControllerSpec` entry in :data:`CONTROLLERS`;
``desn compare`` rows, the hardware study and the sweeps read them from here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping, cast

from .._errors import ConfigError, ExplorationDivergedError
from .._params import suggest
from ..baselines import (DelayedFeedbackController, LinearMPCController, NMPCController, Saturated,
                         lqr_controller)
from ..analysis import build_ekf_linear_mpc, build_ekf_nmpc, build_lqg, build_oracle_lqr, build_oracle_nmpc
from ..rc import DeepESNController
from ..references import Constant

if TYPE_CHECKING:
    from ..plants import Plant
    from ..references import Reference
    from ._experiment import Experiment


class Skip(Exception):
    """A controller that cannot run here (e.g. the dESN whose training diverged)."""


@dataclass(frozen=True)
class BuildContext:
    """What a build function gets.

    Attributes
    ----------
    experiment : Experiment or None
        The experiment compared (its ``compare`` settings hold the designs); None for
        the cross-system benchmark's ``auto`` designs (no experiment: a traced flow).
    nominal : Plant
        The plant model-based designs use.
    plant : Plant
        The plant as it is (a model-free controller trains on it).
    reference : Reference
    design : mapping
        The task's design parameters with the user's options applied.
    seed : int or numpy.random.SeedSequence
    v_max : float or None
        The input bound of this run (bound study), else None.
    plant_key : str
        Names ``plant`` among the study's plants (a learned controller's cache key).
    cache : dict
        Owned by the comparison: learned controllers shared between rows.
    """

    experiment: Experiment | None
    nominal: Plant
    plant: Plant
    reference: Reference
    design: Mapping[str, Any]
    seed: Any
    v_max: float | None = None
    plant_key: str = "nominal"
    cache: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)


def _applies_everywhere(experiment: Any, plant: Plant, reference: Reference) -> str | None:
    """The default of :attr:`ControllerSpec.applies`: every task."""
    return None


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller of the comparison.

    Attributes
    ----------
    name, label : str
    build : callable
        ``build(ctx: BuildContext) -> controller``.
    applies : callable
        ``applies(experiment, plant, reference) -> None`` or the reason it does not apply.
    learned : bool
        Built once per seed, and again on every perturbed plant (a model-free
        controller trains on the plant as it is); a model-based one is designed once on
        the nominal plant.
    robust : bool
        Included in the robustness studies by default.
    auto : callable, optional
        ``auto(ctx, x0) -> (controller, state)``: the family designed from data alone,
        for a plant no one has tuned (the cross-system benchmark). ``ctx.design`` is
        :func:`toolkit.rc.auto_designs` of the plant's free run, ``ctx.seed`` a
        ``numpy.random.SeedSequence`` (its streams); a learned family trains
        from ``x0`` (constant history) and ``state`` is the loop state its control
        continues from (``None``: a fresh loop at ``x0``). Raises :class:`Skip` when the
        training's exploration drove the plant out of bounds and
        :class:`~toolkit.ConfigError` when the design is refused or the loop diverged
        under the controller while it was built. ``None``: the family has no such design.
    """

    name: str
    label: str
    build: Callable[..., Any]
    applies: Callable[..., str | None] = _applies_everywhere
    learned: bool = False
    robust: bool = True
    auto: Callable[..., Any] | None = None


def _target(ctx: BuildContext) -> Any:
    """The reference itself: a Constant is the design point, an Ellipse's centre is
    (and the designs check their bounds against the feed-forward along it)."""
    return ctx.reference


def _lqr(ctx: BuildContext, *, dt_key: str = "lqr_dt", keep_delay: bool = True,
         continuous: bool = False) -> Any:
    d = ctx.design
    return lqr_controller(ctx.nominal, _target(ctx), Q=d["Q"], R=d["R"],
                          dt=None if continuous else d[dt_key], keep_delay=keep_delay,
                          v_max=ctx.v_max)


def _nmpc(ctx: BuildContext, solver: str = "sqp") -> Any:
    d = ctx.design
    return NMPCController(ctx.nominal, horizon=d["horizon"], dt=d["mpc_dt"], substeps=d["substeps"],
                          v_max=ctx.v_max if ctx.v_max is not None else d["v_max"], Q=d["Q"], R=d["R"],
                          target=_target(ctx), solver=solver)


def _lmpc(ctx: BuildContext, solver: str = "OSQP") -> Any:
    d = ctx.design
    return LinearMPCController(ctx.nominal, _target(ctx), horizon=d.get("lmpc_horizon", d["horizon"]),
                               dt=d.get("lmpc_dt", d["mpc_dt"]),
                               v_max=ctx.v_max if ctx.v_max is not None else d["v_max"],
                               Q=d["Q"], R=d["R"], solver=solver)


def _delayed(ctx: BuildContext, key: str) -> Any:
    cfg = dict(ctx.design[key])
    return DelayedFeedbackController(n_outputs=ctx.nominal.n_outputs, v_max=ctx.v_max, **cfg)


def _fit_desn(ctx: BuildContext) -> Any:
    """The experiment's dESN (:func:`toolkit.experiments.fit_controller`), trained on
    ``ctx.plant``; memoised in ``ctx.cache`` per (plant key, seed). Returns
    ``(controller, training seconds)``."""
    from ._run import fit_controller
    from ._table import get_experiment

    key = ("desn", ctx.plant_key, ctx.seed)
    if key not in ctx.cache:
        exp = ctx.experiment
        assert exp is not None  # the comparison's rows always have their experiment
        learned_from = getattr(exp.compare, "learned_from", None)
        if learned_from:
            exp = get_experiment(learned_from)
        tic = time.perf_counter()
        ctrl, _, _ = fit_controller(exp, seed=ctx.seed, plant=ctx.plant)
        ctx.cache[key] = (ctrl, time.perf_counter() - tic)
    ctrl, secs = ctx.cache[key]
    if not getattr(ctrl, "layers_", True):
        raise Skip("the dESN diverged in its first training phase")
    return ctrl, secs


def _bounded(ctrl: Any, ctx: BuildContext) -> Any:
    return Saturated(ctrl, cast(Any, ctx.v_max)) if ctx.v_max is not None else ctrl


def _desn(ctx: BuildContext) -> Any:
    ctrl, secs = _fit_desn(ctx)
    return _bounded(ctrl, ctx), secs


def _desn_all(ctx: BuildContext) -> Any:
    ctrl, secs = _fit_desn(ctx)
    if len(getattr(ctrl, "layers_", ())) < 2:
        raise Skip("the experiment's dESN has a single layer: the same as the desn row")
    return _bounded(DeepESNController.from_fitted(ctrl.layers_, engagement=None), ctx), secs


def _desn_layer1(ctx: BuildContext) -> Any:
    ctrl, secs = _fit_desn(ctx)
    if len(getattr(ctrl, "layers_", ())) < 2:
        raise Skip("the experiment's dESN has a single layer: the same as the desn row")
    return _bounded(ctrl.truncated(1), ctx), secs


def _ngrc(ctx: BuildContext) -> Any:
    """The NG-RC of the comparison's ``ngrc`` design, trained on ``ctx.plant`` per seed."""
    from ..rc import fit_ngrc

    key = ("ngrc", ctx.plant_key, ctx.seed)
    if key not in ctx.cache:
        tic = time.perf_counter()
        ctrl = fit_ngrc(ctx.plant, ctx.reference, dict(ctx.design["ngrc"]), ctx.seed)
        ctx.cache[key] = (ctrl, time.perf_counter() - tic)
    ctrl, secs = ctx.cache[key]
    return _bounded(ctrl, ctx), secs


#: an auto design whose exploration leaves the plant's bounds is trained again with its
#: exploration amplitude ``p`` halved, at most this many times
EXPLORATION_RETRIES = 3


class _ExplorationDiverged(Exception):
    """An auto design's exploration left the plant's bounds (``where``: phase and time)."""


def _halving_p(fit: Callable[[float], Any], p: float) -> Any:
    """``fit(p)``, retried at ``p / 2, p / 4, ...`` (:data:`EXPLORATION_RETRIES` times) while
    its exploration diverges: on a plant no one has tuned, the rule's amplitude may kick it
    out of its basin (a real rig would be stopped and restarted gentler). :class:`Skip`
    names the last amplitude when every try diverged."""
    tried = []
    for _ in range(EXPLORATION_RETRIES + 1):
        try:
            return fit(p)
        except _ExplorationDiverged as exc:
            tried.append(f"p = {p:.3g}: {exc}")
            p /= 2
    raise Skip("the exploration diverged at every amplitude tried (" + "; ".join(tried) + ")")


def _fresh(seed: Any) -> Any:
    """A copy of a SeedSequence with no children spawned yet: every try draws the same streams."""
    import numpy as np

    return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size)


def _auto_desn(ctx: BuildContext, x0: Any) -> tuple[Any, Any]:
    """The rule's deep ESN (``ctx.design``), trained by the layered protocol from ``x0``;
    all layers act from the start (as in its training). Its exploration amplitude is
    halved while the exploration diverges (:func:`_halving_p`)."""
    from ..rc import layers_from_hyperparameters

    d = ctx.design

    def fit(p: float) -> Any:
        seed = _fresh(ctx.seed)
        desn = DeepESNController(layers_from_hyperparameters({**d, "p": p}, seed), control_time=d["control_time"],
                                 free_time=0.0, window=d["window"], engage=None)
        desn.fit(ctx.plant, ctx.reference, x0=x0, seed=seed.spawn(1)[0], record_every=10)
        if desn.status_ != "ok":
            phase = desn.history_.phases[-1][0] if desn.history_.phases else ""
            where = f"in phase {phase!r} at t = {desn.t_diverged_:.4g}"
            if phase.startswith("train"):
                raise _ExplorationDiverged(where)
            raise ConfigError(f"the loop diverged {where}")
        return desn

    desn = _halving_p(fit, d["p"])
    return desn, desn.history_.final_state


def _auto_ngrc(ctx: BuildContext, x0: Any) -> tuple[Any, Any]:
    """The rule's NG-RC (``ctx.design["ngrc"]``), trained on its exploration run from ``x0``;
    its exploration amplitude is halved while the exploration diverges (:func:`_halving_p`)."""
    from ..rc import NGRCController

    def fit(p: float) -> Any:
        ctrl = NGRCController(**{**ctx.design["ngrc"], "p": p}, seed=_fresh(ctx.seed))
        try:
            ctrl.fit(ctx.plant, ctx.reference, x0=x0, record_every=10)
        except ExplorationDivergedError as exc:
            raise _ExplorationDiverged(str(exc)) from None
        return ctrl

    ctrl = _halving_p(fit, ctx.design["ngrc"]["p"])
    return ctrl, ctrl.training_.final_state


def _auto_lqr(ctx: BuildContext, x0: Any) -> tuple[Any, Any]:
    """The rule's LQR weights and period (``ctx.design``) on the nominal model; switched on at ``x0``."""
    return _lqr(ctx), None


def _has_ngrc_design(experiment: Experiment, plant: Plant, reference: Reference) -> str | None:
    compare = getattr(experiment, "compare", None)
    return None if compare is not None and "ngrc" in compare.design else "no NG-RC design in the compare settings"


def _observed(build: Callable[..., Any]) -> Callable[[BuildContext], Any]:
    """A row of an observer-fed design (:mod:`toolkit.analysis`): the nominal model, the
    measured outputs only (a moving reference through the design's ``state_path``)."""
    def row(ctx: BuildContext) -> Any:
        from ._circuit_tasks import state_path_of

        return build(ctx.nominal, ctx.reference, ctx.design, v_max=ctx.v_max,
                     **state_path_of(ctx.nominal, ctx.reference, ctx.design))
    return row


def _oracle(build: Callable[..., Any]) -> Callable[[BuildContext], Any]:
    """An oracle row: the full-state design on the plant's full-state twin
    (:class:`toolkit.experiments.Oracle`)."""
    def row(ctx: BuildContext) -> Any:
        from ._circuit_tasks import oracle_of

        return oracle_of(build, ctx.nominal, ctx.reference, ctx.design, v_max=ctx.v_max)
    return row


def _full_state(experiment: Experiment, plant: Plant, reference: Reference) -> str | None:
    """Full-state designs apply only where every state is measured (else: the observer rows)."""
    if plant.n_outputs == plant.n_states and tuple(plant.outputs) == tuple(plant.states):
        return None
    return (f"it needs every state measured; {plant.name} measures {', '.join(plant.outputs)} of "
            f"{', '.join(plant.states)} (see the lqg / ekf-nmpc rows)")


def _partly_measured(experiment: Experiment, plant: Plant, reference: Reference) -> str | None:
    """The oracle rows apply where the plant is only partly measured (elsewhere the
    full-state rows are the same) and has no delay; a moving target takes its state path
    from the design (:func:`toolkit.experiments.oracle_of`)."""
    if plant.has_delay:
        return "the full-state twin holds ODE plants only"
    if _full_state(experiment, plant, reference) is None:
        return "every state is measured: the full-state rows are the oracle"
    return None


def _both(*checks: Callable[[Any, Plant, Reference], str | None]) -> Callable[[Any, Plant, Reference], str | None]:
    def applies(experiment: Any, plant: Plant, reference: Reference) -> str | None:
        return next((r for r in (c(experiment, plant, reference) for c in checks) if r), None)
    return applies


def _needs_delay(task: Experiment, plant: Plant, reference: Reference) -> str | None:
    return None if plant.has_delay else "the plant has no delay"


def _needs_periodic_target(task: Experiment, plant: Plant, reference: Reference) -> str | None:
    if isinstance(reference, Constant):
        return None
    return ("delayed feedback vanishes only on the free plant's own steady states and "
            "period-T orbits; the reference is not one")


CONTROLLERS: dict[str, ControllerSpec] = {
    "lqr": ControllerSpec("lqr", "LQR (dlqr, ZOH), full state", _lqr, applies=_full_state, auto=_auto_lqr),
    "lqr-continuous": ControllerSpec("lqr-continuous", "LQR (continuous lqr)",
                                     lambda ctx: _lqr(ctx, continuous=True), robust=False,
                                     applies=_both(_full_state, lambda t, p, r: "a delay plant needs the "
                                                   "sampled design" if p.has_delay else None)),
    "lqr-delay-free": ControllerSpec("lqr-delay-free", "LQR, delay dropped (dlqr on A + A_d)",
                                     lambda ctx: _lqr(ctx, keep_delay=False),
                                     applies=_both(_full_state, _needs_delay)),
    "nmpc": ControllerSpec("nmpc", "NMPC (CasADi SQP + qrqp), full state", _nmpc, applies=_full_state),
    "nmpc-ipopt": ControllerSpec("nmpc-ipopt", "NMPC (CasADi IPOPT)", lambda ctx: _nmpc(ctx, "ipopt"),
                                 applies=_full_state, robust=False),
    "linear-mpc": ControllerSpec("linear-mpc", "linear MPC (cvxpy, OSQP)", _lmpc, applies=_full_state),
    "linear-mpc-clarabel": ControllerSpec("linear-mpc-clarabel", "linear MPC (cvxpy, Clarabel)",
                                          lambda ctx: _lmpc(ctx, "CLARABEL"), applies=_full_state,
                                          robust=False),
    "etdas": ControllerSpec("etdas", "ETDAS delayed feedback", lambda ctx: _delayed(ctx, "etdas"),
                            applies=_needs_periodic_target),
    "pyragas": ControllerSpec("pyragas", "Pyragas delayed feedback, switched on at once",
                              lambda ctx: _delayed(ctx, "pyragas"), applies=_needs_periodic_target,
                              robust=False),
    "desn": ControllerSpec("desn", "deep ESN, engaging itself (layer 1, the rest once |y - r| < radius "
                                   "for a dwell time)", _desn, learned=True, auto=_auto_desn),
    "desn-all": ControllerSpec("desn-all", "deep ESN, all layers from the start", _desn_all,
                               learned=True, robust=False),
    "desn-layer1": ControllerSpec("desn-layer1", "its first layer alone", _desn_layer1, learned=True),
    "lqg": ControllerSpec("lqg", "LQG: dlqr on a steady-state Kalman filter (dlqe), outputs only",
                          _observed(build_lqg)),
    "ekf-nmpc": ControllerSpec("ekf-nmpc", "NMPC fed by an extended Kalman filter, outputs only",
                               _observed(build_ekf_nmpc)),
    "ekf-linear-mpc": ControllerSpec("ekf-linear-mpc", "linear MPC fed by an extended Kalman filter",
                                     _observed(build_ekf_linear_mpc), robust=False),
    "lqr-oracle": ControllerSpec("lqr-oracle", "oracle (full state): LQR (dlqr) on the full-state twin",
                                 _oracle(build_oracle_lqr), applies=_partly_measured),
    "nmpc-oracle": ControllerSpec("nmpc-oracle", "oracle (full state): NMPC (SQP) on the full-state twin",
                                  _oracle(build_oracle_nmpc), applies=_partly_measured),
    "ngrc": ControllerSpec("ngrc", "NG-RC, feedback-linearising (Kent et al. 2024)", _ngrc,
                           applies=_has_ngrc_design, learned=True, auto=_auto_ngrc),
}


def get_controller(name: str) -> ControllerSpec:
    """The entry ``name`` of :data:`CONTROLLERS` (one-line error with a suggestion).

    Parameters
    ----------
    name : str
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}{suggest(name, CONTROLLERS)}; choose from "
                          f"{', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]


def build_timed(spec: ControllerSpec, ctx: BuildContext) -> tuple[Any, float]:
    """``(controller, design_seconds)``.

    A learned spec's build returns ``(controller, training seconds)`` itself (the whole
    training protocol, shared by the rows built from one fit); for a model-based one
    the controller's own ``design_seconds`` is used where it keeps one, else the wall
    time of the build.

    Parameters
    ----------
    spec : ControllerSpec
    ctx : BuildContext
    """
    tic = time.perf_counter()
    out = spec.build(ctx)
    wall = time.perf_counter() - tic
    if spec.learned:
        return out
    inner = getattr(out, "controller", out)
    return out, float(getattr(inner, "design_seconds", wall))
