"""The controllers ``desn compare`` knows, each a small spec with a build function."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from .._errors import ConfigError
from ..baselines import (DelayedFeedbackController, LinearMPCController, NMPCController, Saturated,
                         lqr_controller)
from ..references import Constant


class Skip(Exception):
    """A controller that cannot run here (e.g. the dESN while ``toolkit.presets`` is missing)."""


@dataclass(frozen=True)
class BuildContext:
    """What a build function gets.

    Attributes
    ----------
    task : CompareTask
    nominal : Plant
        The plant model-based designs use.
    plant : Plant
        The plant as it is (a model-free controller trains on it).
    reference : Reference
    design : mapping
        The task's design parameters with the user's options applied.
    seed : int
    v_max : float or None
        The input bound of this run (bound study), else None.
    plant_key : str
        Names ``plant`` among the study's plants (a learned controller's cache key).
    cache : dict
        Owned by the comparison: learned controllers shared between rows.
    """

    task: object
    nominal: object
    plant: object
    reference: object
    design: Mapping
    seed: int
    v_max: float | None = None
    plant_key: str = "nominal"
    cache: dict = field(default_factory=dict, repr=False, compare=False)


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller of the comparison.

    Attributes
    ----------
    name, label : str
    build : callable
        ``build(ctx: BuildContext) -> controller``.
    applies : callable
        ``applies(task, plant, reference) -> None`` or the reason it does not apply.
    learned : bool
        Built once per seed, and again on every perturbed plant (a model-free
        controller trains on the plant as it is); a model-based one is designed once on
        the nominal plant.
    robust : bool
        Included in the robustness studies by default.
    """

    name: str
    label: str
    build: Callable
    applies: Callable = lambda task, plant, reference: None
    learned: bool = False
    robust: bool = True


def _target(ctx):
    """The reference itself: a Constant is the design point, an Ellipse's centre is
    (and the designs check their bounds against the feed-forward along it)."""
    return ctx.reference


def _lqr(ctx, *, dt_key="lqr_dt", keep_delay=True, continuous=False):
    d = ctx.design
    return lqr_controller(ctx.nominal, _target(ctx), Q=d["Q"], R=d["R"],
                          dt=None if continuous else d[dt_key], keep_delay=keep_delay,
                          v_max=ctx.v_max)


def _nmpc(ctx, solver="sqp"):
    d = ctx.design
    return NMPCController(ctx.nominal, horizon=d["horizon"], dt=d["mpc_dt"], substeps=d["substeps"],
                          v_max=ctx.v_max if ctx.v_max is not None else d["v_max"], Q=d["Q"], R=d["R"],
                          target=_target(ctx), solver=solver)


def _lmpc(ctx, solver="OSQP"):
    d = ctx.design
    return LinearMPCController(ctx.nominal, _target(ctx), horizon=d.get("lmpc_horizon", d["horizon"]),
                               dt=d.get("lmpc_dt", d["mpc_dt"]),
                               v_max=ctx.v_max if ctx.v_max is not None else d["v_max"],
                               Q=d["Q"], R=d["R"], solver=solver)


def _delayed(ctx, key):
    cfg = dict(ctx.design[key])
    return DelayedFeedbackController(n_outputs=ctx.nominal.n_outputs, v_max=ctx.v_max, **cfg)


def _fit_desn(ctx):
    """The task's dESN from :func:`toolkit.presets.fit_controller`, trained on
    ``ctx.plant``; memoised in ``ctx.cache`` per (plant key, seed). Returns
    ``(controller, training seconds)``."""
    key = ("desn", ctx.plant_key, ctx.seed)
    if key not in ctx.cache:
        try:
            from .. import presets
        except ImportError as exc:
            raise Skip(f"toolkit.presets is not importable ({exc}); the dESN rows are skipped") from None
        tic = time.perf_counter()
        ctrl, _, _ = presets.fit_controller(ctx.task.name, seed=ctx.seed, plant=ctx.plant)
        ctx.cache[key] = (ctrl, time.perf_counter() - tic)
    ctrl, secs = ctx.cache[key]
    if not getattr(ctrl, "layers_", True):
        raise Skip("the dESN diverged in its first training phase")
    return ctrl, secs


def _bounded(ctrl, ctx):
    return Saturated(ctrl, ctx.v_max) if ctx.v_max is not None else ctrl


def _desn(ctx):
    ctrl, secs = _fit_desn(ctx)
    return _bounded(ctrl, ctx), secs


def _desn_layer1(ctx):
    ctrl, secs = _fit_desn(ctx)
    if len(getattr(ctrl, "layers_", ())) < 2:
        raise Skip("the task's dESN has a single layer: the same as the desn row")
    return _bounded(ctrl.truncated(1), ctx), secs


def _desn_staged(ctx):
    ctrl, secs = _fit_desn(ctx)
    if len(getattr(ctrl, "layers_", ())) < 2:
        raise Skip("the task's dESN has a single layer: the same as the desn row")
    d = ctx.design
    staged = StagedDeepESN(ctrl, radius=float(d["staged_radius"]), dwell=float(d.get("staged_dwell", 0.0)))
    return _bounded(staged, ctx), secs


@dataclass(frozen=True, eq=False)
class StagedDeepESN:
    """A fitted deep ESN whose first layer alone acts until the plant has settled near the target.

    All reservoirs run from the start; the outputs of layers 2.. are added once
    ``|y - r| < radius`` has held for ``dwell`` time units without a break (latched).
    This is the situation the paper's protocol trains the later layers in: each is
    trained and switched on while the earlier ones already hold the plant near the
    target. The dwell lets slow later layers (time constants growing with depth)
    settle on the near-target inputs before they act; switched on during the fast
    approach they still carry the far-away past and kick the plant off. Stepped
    through the Python path, sampled at the controller's ``h_``.

    Parameters
    ----------
    controller : DeepESNController
        Fitted, with at least two layers.
    radius : float
        Switch-on distance ``|y - r(t)|``.
    dwell : float, default 0
        How long the plant must stay within ``radius`` first.
    """

    controller: object
    radius: float
    dwell: float = 0.0

    @property
    def n_inputs(self) -> int:
        return self.controller.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.controller.n_outputs

    @property
    def dt(self) -> float:
        return self.controller.h_

    needs = "data only"

    def reset(self, seed=None):
        return (self.controller.reset(seed=seed), False, 0.0)

    def step(self, state, t, y, reference):
        inner, active, inside = state
        if not active:
            near = float(np.linalg.norm(np.asarray(y, float) - reference(t))) < self.radius
            inside = inside + self.dt if near else 0.0
            active = near and inside >= self.dwell
        v, inner_new = self.controller.step(inner, t, y, reference)
        if not active:
            v = self.controller.compiled_layers()[0].W_out_ @ inner[0]
        return np.atleast_1d(v), (inner_new, active, inside)


def _needs_delay(task, plant, reference):
    return None if plant.has_delay else "the plant has no delay"


def _needs_periodic_target(task, plant, reference):
    if isinstance(reference, Constant):
        return None
    return ("delayed feedback vanishes only on the free plant's own steady states and "
            "period-T orbits; the reference is not one")


CONTROLLERS: dict[str, ControllerSpec] = {
    "lqr": ControllerSpec("lqr", "LQR (dlqr, ZOH)", _lqr),
    "lqr-continuous": ControllerSpec("lqr-continuous", "LQR (continuous lqr)",
                                     lambda ctx: _lqr(ctx, continuous=True), robust=False,
                                     applies=lambda t, p, r: "a delay plant needs the sampled design"
                                     if p.has_delay else None),
    "lqr-delay-free": ControllerSpec("lqr-delay-free", "LQR, delay dropped (dlqr on A + A_d)",
                                     lambda ctx: _lqr(ctx, keep_delay=False), applies=_needs_delay),
    "nmpc": ControllerSpec("nmpc", "NMPC (CasADi SQP + qrqp)", _nmpc),
    "nmpc-ipopt": ControllerSpec("nmpc-ipopt", "NMPC (CasADi IPOPT)", lambda ctx: _nmpc(ctx, "ipopt"),
                                 robust=False),
    "linear-mpc": ControllerSpec("linear-mpc", "linear MPC (cvxpy, OSQP)", _lmpc),
    "linear-mpc-clarabel": ControllerSpec("linear-mpc-clarabel", "linear MPC (cvxpy, Clarabel)",
                                          lambda ctx: _lmpc(ctx, "CLARABEL"), robust=False),
    "etdas": ControllerSpec("etdas", "ETDAS delayed feedback", lambda ctx: _delayed(ctx, "etdas"),
                            applies=_needs_periodic_target),
    "pyragas": ControllerSpec("pyragas", "Pyragas delayed feedback, switched on at once",
                              lambda ctx: _delayed(ctx, "pyragas"), applies=_needs_periodic_target,
                              robust=False),
    "desn": ControllerSpec("desn", "deep ESN of toolkit.presets, all layers from the start",
                           _desn, learned=True, robust=False),
    "desn-layer1": ControllerSpec("desn-layer1", "its first layer alone", _desn_layer1, learned=True),
    "desn-staged": ControllerSpec("desn-staged", "layer 1, all layers once |y - r| < radius for a dwell time",
                                  _desn_staged, learned=True),
}


def get_controller(name: str) -> ControllerSpec:
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]


def register_controller(spec: ControllerSpec) -> None:
    """Add a controller to the comparison (e.g. a hardware-in-the-loop dESN)."""
    CONTROLLERS[spec.name] = spec


def build_timed(spec: ControllerSpec, ctx: BuildContext):
    """``(controller, design_seconds)``.

    A learned spec's build returns ``(controller, training seconds)`` itself (the whole
    training protocol, shared by the rows built from one fit); for a model-based one
    the controller's own ``design_seconds`` is used where it keeps one, else the wall
    time of the build.
    """
    tic = time.perf_counter()
    out = spec.build(ctx)
    wall = time.perf_counter() - tic
    if spec.learned:
        return out
    inner = getattr(out, "controller", out)
    return out, float(getattr(inner, "design_seconds", wall))
