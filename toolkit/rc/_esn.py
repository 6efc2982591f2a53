"""Single-layer (direct inverse) and deep ESN controllers.

Training (paper Fig. 1a): the plant is driven by the exploration input ``v_train``
(added to whatever the earlier layers apply); the new reservoir sees ``y(t - delta)``
through ``W_in^y`` and ``y(t)`` through ``W_in^r`` and its readout learns
``v_train(t - delta)``. Control (Fig. 1b): the reservoir sees ``y(t)`` and
``r(t + delta)`` and its output is applied. A deep controller sums the outputs of
layers trained one after another, each on the plant as controlled by the earlier
ones (Sec. V).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np
from numpy.typing import ArrayLike

from .._errors import check
from .._threads import single_blas_thread
from ..sim import Engagement, GatedState, LoopState, Tap, Trajectory, reservoir_step, simulate, steps_of
from ._base import BaseEstimator
from ._exploration import ExplorationInput
from ._reservoir import Reservoir, ReservoirSpec
from ._ridge import RidgeAccumulator

if TYPE_CHECKING:
    from ..plants import Plant
    from ..references import Reference


@dataclass(frozen=True)
class FittedLayer:
    """A trained layer as the simulator and the hardware model read it.

    Attributes
    ----------
    W, W_in, b, c : see :class:`Reservoir`
    W_out_ : ndarray, shape (l, N)
    """

    W: np.ndarray
    W_in: np.ndarray
    b: np.ndarray
    c: float
    W_out_: np.ndarray

    @property
    def W_out(self) -> np.ndarray:
        return self.W_out_


class ExplorationTap(Tap):
    """Feeds ``v_train`` to the loop and accumulates the ridge sums of the training layer.

    Sample ``k`` (time ``t_k = k h`` from the start of the phase) pairs the layer state
    ``u(t_k)`` with the target ``v_train(t_k - delta)``, for ``T_init <= t_k < T_train``.

    Parameters
    ----------
    layer : Reservoir
    signal : callable or ndarray
        ``v_train(t)`` with ``t`` measured from the start of the phase (e.g. an
        :class:`~toolkit.rc.ExplorationInput`), or its samples at the half steps
        ``t = j h / 2`` as an array of shape ``(2 n + 1, l)``.
    delta, h, T_init, T_train : float
        Look-ahead, integration step and the training window.
    accumulator : RidgeAccumulator
        Receives the samples of the window.
    keep_every : int, default 0
        Also keep the states of every ``keep_every``-th step (0: none).
    """

    def __init__(self, layer: Reservoir, signal: Callable[[np.ndarray], np.ndarray] | ArrayLike, *, delta: float,
                 h: float, T_init: float, T_train: float, accumulator: RidgeAccumulator,
                 keep_every: int = 0) -> None:
        if not callable(signal):
            samples = np.asarray(signal, float)
            signal = lambda t: samples[np.rint(np.asarray(t) * 2 / h).astype(int)]  # noqa: E731
        self.layer, self._sig, self.delta, self._h = layer, signal, delta, h
        self.kept: list[tuple[np.ndarray, np.ndarray]] = []
        self.keep_every = keep_every
        self._d = steps_of(delta, h, "delta")
        self._k0, self._k1 = steps_of(T_init, h, "T_init"), steps_of(T_train, h, "T_train")
        self.acc = accumulator
        self._fold_len = max(1, -(-(self._k1 - self._k0) // accumulator.folds))

    def signal_half(self, k0: int, n: int) -> np.ndarray:
        return self._sig((k0 + np.arange(2 * n + 1) / 2.0) * self._h)

    def target(self, ks: np.ndarray) -> np.ndarray:
        """``v_train(t_k - delta)`` for steps ``ks``."""
        return self._sig((ks - self._d) * self._h)

    def consume(self, k0: int, features: np.ndarray) -> None:
        ks = k0 + np.arange(features.shape[0])
        if self.keep_every:
            keep = ks % self.keep_every == 0
            self.kept.append((ks[keep], features[keep].astype(np.float32)))
        sel = (ks >= self._k0) & (ks < self._k1)
        if not np.any(sel):
            return
        if sel.all():
            U = features  # a view: no copy of the chunk
        else:
            ks, U = ks[sel], features[sel]
        V = self.target(ks)
        folds = np.minimum((ks - self._k0) // self._fold_len, self.acc.folds - 1)
        edges = np.flatnonzero(np.diff(folds)) + 1  # folds are contiguous: slice, don't copy
        for a, b in zip(np.r_[0, edges], np.r_[edges, len(folds)]):
            self.acc.add(U[a:b], V[a:b], int(folds[a]))


class ESNController(BaseEstimator):
    """A single-layer reservoir controller trained by direct inverse learning.

    Hyperparameters are stored as given; :meth:`fit` does the work (scikit-learn
    conventions: learned attributes end in ``_``).

    Parameters
    ----------
    reservoir : ReservoirSpec
    delta : float
        Look-ahead ``delta`` (a multiple of the plant step).
    lam : float
        ``lambda``: exploration cut-off ``1 / lambda``.
    p : float
        Exploration amplitude.
    T_init, T_train : float
        Training samples are taken from ``T_init`` to ``T_train`` of the exploration
        phase (``delta <= T_init < T_train``).
    beta : float
        Ridge parameter (time-averaged convention, see :mod:`toolkit.rc._ridge`).
    cv_betas : sequence of float, optional
        If given, ``beta`` is chosen among these by 5-fold blocked cross-validation.
    seed : int or numpy.random.SeedSequence, optional
        Streams for the reservoir and the exploration input.

    Attributes
    ----------
    layer_ : FittedLayer
    W_out_ : ndarray, shape (l, N)
    inversion_error_ : float
        Normalised RMS error of the readout on its training samples.
    beta_ : float
    train_seconds_ : float
    training_ : Trajectory
        The recorded exploration phase.
    """

    needs = "data only"
    dt = None
    #: what a fitted or loaded layer has (``training_`` and ``inversion_trace_`` only
    #: after a ``fit`` in this process: the training run is not saved)
    FITTED = ("layer_", "W_out_", "h_", "beta_", "inversion_error_", "train_seconds_")

    def __init__(self, reservoir: ReservoirSpec | None = None, *, delta: float = 0.05,
                 lam: float = 0.05, p: float = 10.0, T_init: float = 25.0, T_train: float = 250.0,
                 beta: float = 1e-8, cv_betas: Sequence[float] | None = None,
                 seed: int | np.random.SeedSequence | None = None) -> None:
        self.reservoir = reservoir if reservoir is not None else ReservoirSpec()
        self.delta, self.lam, self.p = delta, lam, p
        self.T_init, self.T_train, self.beta = T_init, T_train, beta
        self.cv_betas, self.seed = cv_betas, seed

    def validate(self) -> None:
        """Check the hyperparameters; raise :class:`ConfigError` naming the first bad one."""
        check(isinstance(self.reservoir, ReservoirSpec),
              f"reservoir = {self.reservoir!r}: must be a ReservoirSpec")
        from ._hyper import check_value

        for name, value in (("delta", self.delta), ("lambda", self.lam), ("p", self.p),
                            ("beta", self.beta), ("T_init", self.T_init), ("T_train", self.T_train)):
            check_value(name, value)  # ranges: the one table (toolkit.rc.DESN_PARAMETERS)
        check(self.delta <= self.T_init < self.T_train,
              f"T_init = {self.T_init!r}: must satisfy delta = {self.delta} <= T_init < T_train = {self.T_train}")

    # -- the controller protocol -----------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return self.W_out_.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.layer_.W_in.shape[1] // 2

    def compiled_layers(self) -> tuple[FittedLayer, ...]:
        """Layers for the compiled closed loop (plant and reservoirs integrated together)."""
        return (self.layer_,)

    def reset(self, seed: object = None) -> tuple[np.ndarray, ...]:
        """Reservoir states at rest (the reservoir is deterministic: ``seed`` is unused)."""
        return tuple(np.zeros(lay.W.shape[0]) for lay in self.compiled_layers())

    def step(self, state: Any, t: float, y: np.ndarray, reference: Reference) -> tuple[np.ndarray, Any]:
        """One RK4 step of length ``h_`` with ``y`` and ``r(t + delta)`` held; returns ``(v, state)``."""
        return reservoir_step(self.compiled_layers(), state, t, y, reference, delta=self.delta, h=self.h_)

    # -- training ------------------------------------------------------------------------
    def fit(self, plant: Plant, reference: Reference | ArrayLike | None = None, *, previous: Any = None,
            state: LoopState | None = None, x0: ArrayLike | None = None, record_every: int = 10,
            progress: bool = False, keep_states: bool = False) -> "ESNController":
        """Train on ``plant`` (optionally as already controlled by ``previous``).

        Parameters
        ----------
        plant : Plant
        reference : Reference, optional
            What ``previous`` tracks while this layer explores (needed with ``previous``).
        previous : controller with ``compiled_layers()``, optional
            Earlier layers; they stay in control during this layer's training.
        state : LoopState, optional
            Continue a running loop (the deep protocol); else start at ``x0``.
        record_every : int
            Decimation of the recorded training trajectory.
        keep_states : bool
            Keep the reservoir states at the recorded times (memory grows with
            ``T_train``) to give :attr:`inversion_trace_`, the readout replayed over
            the training data (paper Fig. 5a).

        Returns
        -------
        self
        """
        with single_blas_thread():  # results must not depend on the BLAS thread count
            return self._fit(plant, reference, previous, state, x0, record_every, progress, keep_states)

    def _fit(self, plant: Plant, reference: Reference | ArrayLike | None, previous: Any, state: LoopState | None,
             x0: ArrayLike | None, record_every: int, progress: bool, keep_states: bool) -> "ESNController":
        self.validate()
        h = plant.h
        steps_of(self.delta, h, "delta")
        steps_of(self.T_train, h, "T_train")
        steps_of(self.T_init, h, "T_init")
        ss = self.seed if isinstance(self.seed, np.random.SeedSequence) else np.random.SeedSequence(self.seed)
        s_res, s_exp, s_noise = ss.spawn(3)
        res = Reservoir.generate(self.reservoir, plant.n_outputs, s_res)
        sig = ExplorationInput(self.T_train, self.lam, self.p, plant.n_inputs,
                               np.random.default_rng(s_exp))
        folds = 5 if self.cv_betas is not None else 1
        acc = RidgeAccumulator(res.N, plant.n_inputs, folds=folds)
        tap = ExplorationTap(res, sig, delta=self.delta, h=h, T_init=self.T_init,
                             T_train=self.T_train, accumulator=acc,
                             keep_every=record_every if keep_states else 0)
        tic = time.perf_counter()
        traj = cast(Trajectory, simulate(plant, previous, reference if previous is not None else None,
                                         duration=self.T_train, state=state, x0=x0, tap=tap,
                                         record_every=record_every, seed=s_noise, progress=progress,
                                         label="train"))
        if traj.diverged:
            raise _TrainingDiverged(traj)
        if self.cv_betas is not None:
            self.beta_, self.cv_errors_ = acc.cross_validate(self.cv_betas)
        else:
            self.beta_ = float(self.beta)
        W_out = acc.solve(self.beta_)
        self.train_seconds_ = time.perf_counter() - tic
        self.layer_ = FittedLayer(W=res.W, W_in=res.W_in, b=res.b, c=res.c, W_out_=W_out)
        self.W_out_ = W_out
        self.inversion_error_ = acc.nrmse(W_out)
        self.h_ = h
        self.training_ = traj
        if keep_states and tap.kept:
            ks = np.concatenate([k for k, _ in tap.kept])
            U = np.concatenate([f for _, f in tap.kept]).astype(float)
            d = steps_of(self.delta, h, "delta")
            ok = ks >= d
            #: (t, v_train(t - delta), W_out u(t)) over the training phase
            self.inversion_trace_ = (traj.t[0] + ks[ok] * h - self.delta,
                                     tap.target(ks[ok]), U[ok] @ W_out.T)
        return self

    @classmethod
    def from_fitted_layer(cls, layer: FittedLayer, *, h: float, beta_: float, inversion_error: float,
                          train_seconds: float = 0.0, **hyper: Any) -> "ESNController":
        """A fitted controller from its arrays (a loaded file, a fixed-point design's words).

        Parameters
        ----------
        layer : FittedLayer
            ``W, W_in, b, c, W_out_``.
        h : float
            The step it was trained and runs at.
        beta_ : float
            The ridge parameter its readout was solved with.
        inversion_error, train_seconds : float
            Its training figures.
        **hyper
            The hyperparameters of :class:`ESNController` (``reservoir``, ``delta``, ...).
        """
        obj = cls(**hyper)
        obj.layer_, obj.W_out_ = layer, layer.W_out_
        obj.h_, obj.beta_ = float(h), float(beta_)
        obj.inversion_error_, obj.train_seconds_ = float(inversion_error), float(train_seconds)
        return obj


class _TrainingDiverged(Exception):
    def __init__(self, trajectory: Trajectory) -> None:
        super().__init__(f"training diverged at t = {trajectory.t_diverged:.6g}")
        self.trajectory = trajectory


class DeepESNController(BaseEstimator):
    """A deep ESN controller: layers trained one after another, outputs summed.

    Parameters
    ----------
    layers : sequence of ESNController
        Unfitted layer specifications, in training order (hyperparameters may differ
        per layer, except ``delta``, which all layers share).
    control_time : float, default 10
        Length of the control phase that follows each layer's training.
    free_time : float, default 20
        Free run of the plant before the first layer trains.
    window : float, default 5
        Each layer's control error is averaged over the last ``window`` of its
        control phase.
    engage : Engagement, "auto" or None, default "auto"
        How the fitted controller switches itself on from an arbitrary state (the
        training protocol is not affected: there every layer acts from its own control
        phase on). Layer 1 acts at once; layers 2.. once ``|y - r| < radius`` has held
        for ``dwell`` (:class:`toolkit.sim.Engagement`). ``"auto"`` takes the rule from
        the training: ``radius`` = :data:`AUTO_RADIUS_FACTOR` times layer 1's control
        error at the end of its control phase, ``dwell`` = ``window``. ``None``: every
        layer from the start.

    Attributes
    ----------
    layers_ : tuple of ESNController
        The fitted layers.
    engagement : Engagement or None
        The rule the fitted controller applies (``None`` with one layer).
    report_ : list of dict
        Per layer: ``layer, nodes, c, inversion_error, control_error, control_rms,
        control_max, train_seconds``.
    history_ : Trajectory
        The whole protocol: free run, then training and control phases.
    status_ : {"ok", "diverged"}
    t_diverged_ : float or None
    """

    needs = "data only"
    dt = None
    #: what a fitted or loaded deep controller has (``history_`` only after a ``fit`` in
    #: this process: the protocol's trajectory is not saved)
    FITTED = ("layers_", "engagement_", "report_", "status_", "t_diverged_")

    def __init__(self, layers: Sequence[ESNController], *, control_time: float = 10.0, free_time: float = 20.0,
                 window: float = 5.0, engage: Engagement | str | None = "auto") -> None:
        self.layers = tuple(layers)
        self.control_time, self.free_time, self.window = control_time, free_time, window
        self.engage = engage

    def validate(self) -> None:
        """Check the hyperparameters; raise :class:`ConfigError` naming the first bad one."""
        check(len(self.layers) >= 1, "layers: give at least one ESNController")
        for lay in self.layers:
            check(isinstance(lay, ESNController), f"layers: {lay!r} is not an ESNController")
            lay.validate()
        deltas = {lay.delta for lay in self.layers}
        check(len(deltas) == 1, f"delta = {sorted(deltas)}: all layers must share one delta")
        check(self.control_time > 0, f"control_time = {self.control_time!r}: must be > 0")
        check(0 < self.window <= self.control_time,
              f"window = {self.window!r}: must satisfy 0 < window <= control_time = {self.control_time}")
        check(self.free_time >= 0, f"free_time = {self.free_time!r}: must be >= 0")
        check(self.engage is None or self.engage == "auto" or isinstance(self.engage, Engagement),
              f"engage = {self.engage!r}: must be an Engagement, 'auto' or None")

    @classmethod
    def from_fitted(cls, fitted: Sequence[ESNController], *, engagement: Engagement | None = None,
                    report: Sequence[dict[str, Any]] | None = None, **kw: Any) -> "DeepESNController":
        """Wrap already fitted layers (e.g. loaded from disk).

        Parameters
        ----------
        fitted : sequence of ESNController
            Fitted layers.
        engagement : Engagement, optional
            The engagement rule of the fitted controller.
        report : list of dict, optional
            Their rows (``report_``); default: each layer's training figures.
        **kw
            ``control_time``, ``free_time``, ``window`` (the protocol they were fitted with).
        """
        obj = cls(list(fitted), engage=engagement, **kw)
        obj.layers_ = tuple(fitted)
        obj.engagement_ = engagement if len(obj.layers_) > 1 else None
        obj.report_ = list(report) if report is not None else [
            {"layer": i + 1, "nodes": lay.reservoir.N, "c": float(lay.reservoir.c),
             "inversion_error": float(lay.inversion_error_), "control_error": None,
             "control_rms": None, "control_max": None, "train_seconds": float(lay.train_seconds_)}
            for i, lay in enumerate(obj.layers_)]
        obj.status_, obj.t_diverged_ = "ok", None
        return obj

    @classmethod
    def auto(cls, plant_or_trajectory: Plant | Trajectory | tuple[ArrayLike, ArrayLike], *, layers: int = 4,
             seed: int | np.random.SeedSequence | None = None, **protocol: Any) -> "DeepESNController":
        """An unfitted deep controller whose hyperparameters come from a free run
        (:func:`toolkit.rc.auto_hyperparameters`: ONE rule, the same for every plant;
        from a plant, ``sigma`` is refined by :func:`toolkit.rc.refine_sigma`).

        Parameters
        ----------
        plant_or_trajectory : Plant, Trajectory or (t, y)
            The free plant (run from its ``x0``) or a recording of it.
        layers : int, default 4
        seed : int or numpy.random.SeedSequence, optional
            Seeds of the layers (children, as the experiments seed them).
        **protocol
            ``control_time``, ``free_time``, ``window``, ``engage`` (defaults: the rule's
            time scale ``T``: 20 T free, 10 T control, 5 T window, in its units).

        Notes
        -----
        The rule also gives an integration step ``h`` (``hp["h"]`` of
        :func:`~toolkit.rc.auto_hyperparameters`); fit on ``plant.replace(h=...)`` with it.
        """
        from ._auto import C_PER_PERIOD, auto_hyperparameters, layers_from_hyperparameters

        hp = auto_hyperparameters(plant_or_trajectory, layers=layers)
        T = hp["c"] * C_PER_PERIOD  # the rule's dominant time scale
        kw = dict(control_time=10 * T, free_time=20 * T, window=5 * T)
        kw.update(protocol)
        return cls(layers_from_hyperparameters(hp, seed), **kw)

    @property
    def delta(self) -> float:
        return self.layers[0].delta

    @property
    def n_inputs(self) -> int:
        return self.layers_[0].n_inputs

    @property
    def n_outputs(self) -> int:
        return self.layers_[0].n_outputs

    @property
    def h_(self) -> float:
        return self.layers_[0].h_

    @property
    def engagement(self) -> Engagement | None:
        """The engagement rule the simulator applies (``None``: all layers at once)."""
        return getattr(self, "engagement_", None)

    def compiled_layers(self) -> tuple[FittedLayer, ...]:
        return tuple(lay.layer_ for lay in self.layers_)

    def truncated(self, n: int) -> "DeepESNController":
        """The controller made of the first ``n`` fitted layers (same engagement rule)."""
        return DeepESNController.from_fitted(self.layers_[:n], control_time=self.control_time,
                                             free_time=self.free_time, window=self.window,
                                             engagement=self.engagement, report=self.report_[:n])

    def reset(self, seed: object = None) -> GatedState | tuple[np.ndarray, ...]:
        """Reservoir states at rest (a :class:`~toolkit.sim.GatedState`, latch open, when the
        controller engages itself; ``seed`` is unused: the reservoir is deterministic)."""
        u = tuple(np.zeros(lay.W.shape[0]) for lay in self.compiled_layers())
        return GatedState(u) if self.engagement is not None else u

    def step(self, state: Any, t: float, y: np.ndarray, reference: Reference) -> tuple[np.ndarray, Any]:
        """One RK4 step of every layer, the engagement rule applied; returns ``(v, state)``."""
        return reservoir_step(self.compiled_layers(), state, t, y, reference, delta=self.delta,
                              h=self.h_, engagement=self.engagement)

    def fit(self, plant: Plant, reference: Reference | ArrayLike, *, x0: ArrayLike | None = None,
            seed: int | np.random.SeedSequence | None = None, record_every: int = 10,
            progress: bool = False, on_layer: Callable[[int, dict[str, Any]], Any] | None = None,
            keep_states: bool = False,
            final_control_time: float | None = None) -> "DeepESNController":
        """Run the layered protocol (paper Fig. 6) on ``plant`` towards ``reference``.

        Free run for ``free_time``; then for each layer: its exploration phase with
        the earlier layers in control (``T_train`` of that layer), then a control
        phase of ``control_time`` with all layers so far
        (:func:`toolkit.rc.layered_fit` in a :class:`toolkit.rc.FloatLoop`).

        Parameters
        ----------
        plant : Plant
        reference : Reference or array_like
        x0 : array_like, optional
        seed : int or SeedSequence, optional
            Measurement/process noise stream of the loop.
        record_every : int
            Decimation of the recorded trajectory.
        progress : bool
            Progress bars for long phases.
        on_layer : callable, optional
            Called as ``on_layer(i, row)`` after each layer's control phase.
        keep_states : bool
            Keep reservoir states for each layer's ``inversion_trace_``.
        final_control_time : float, optional
            Length of the last control phase (default ``control_time``); the last
            layer's error is averaged over its final ``window``.

        Returns
        -------
        self
            If the loop diverges, ``status_`` is ``"diverged"`` and ``t_diverged_`` set;
            the layers fitted so far are kept.
        """
        from ._layered import FloatLoop, layered_fit

        self.validate()
        with single_blas_thread():  # results must not depend on the BLAS thread count
            loop = FloatLoop(plant, keep_states=keep_states)
            session = loop.start(self.layers, reference, x0=x0, seed=seed, wrap=self._protocol_controller)
            L = len(self.layers)
            ctimes = [self.control_time] * L
            if final_control_time:
                ctimes[-1] = final_control_time
            out = layered_fit(L, session, free_time=self.free_time, control_time=ctimes,
                              window=self.window, record_every=record_every, progress=progress,
                              on_layer=on_layer)
        self.layers_ = tuple(out.layers)
        self.report_ = out.rows
        self.history_ = out.history
        self.status_, self.t_diverged_ = out.status, out.t_diverged
        self.engagement_ = self._resolve_engagement(self.report_) if len(self.layers_) > 1 else None
        if self.engagement_ is not None and out.status == "ok":
            # the protocol ends with every layer acting: continuing its final state goes on
            # with all of them (the latch engaged when the last layer's control began)
            fs = self.history_.final_state
            assert fs is not None  # a run that did not diverge ends in a state
            fs.engaged = True
            if fs.t_engaged is None:
                fs.t_engaged = float(out.control_phases[-1].t[0]) if out.control_phases else fs.t
        return self

    def _protocol_controller(self, fitted: Sequence[ESNController]) -> "DeepESNController":
        """The controller of the training protocol: every fitted layer acts."""
        return DeepESNController.from_fitted(fitted, control_time=self.control_time,
                                             free_time=self.free_time, window=self.window)

    def _resolve_engagement(self, rows: Sequence[dict[str, Any]]) -> Engagement | None:
        if self.engage is None or isinstance(self.engage, Engagement):
            return self.engage
        err = rows[0]["control_error"] if rows else None
        if err is None or not np.isfinite(err) or err <= 0:
            return None
        return Engagement(radius=AUTO_RADIUS_FACTOR * float(err), dwell=float(self.window))


#: ``engage="auto"``: the radius is this multiple of layer 1's final control error
AUTO_RADIUS_FACTOR = 5.0
