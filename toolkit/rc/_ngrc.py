"""The next-generation reservoir computer (NG-RC) controller of Kent, Barbosa and Gauthier.

R. M. Kent, W. A. S. Barbosa, D. J. Gauthier, *Controlling chaotic maps using
next-generation reservoir computing* (arXiv 2307.03813) and *Controlling chaos using
edge computing hardware*, Nat. Commun. 15, 3886 (2024) (arXiv 2406.12876).

Sampled at its own control interval ``dt`` (a multiple of the plant step ``h``), the
controller keeps the last measurements ``y_n = y(t_n)``, ``t_n = t_0 + n dt``.

Features (one row per sample)::

    lin_n = sigma_y * [y_n, y_{n-s}, ..., y_{n-(k-1)s}]           (k m values)
    O_n   = [1, lin_n, monomials of lin_n of degree 2 .. order]

``monomials="all"`` keeps every unique monomial (``lin_i lin_j`` with ``i <= j`` and so
on, the NG-RC of Gauthier et al. 2021); ``"diagonal"`` only the powers ``lin_i^p``.

One-step model, the input entering linearly (the increment is learnt, as for a flow)::

    y_{n+1} - y_n = W O_n + W_u u_n

``[W | W_u]`` is fitted by ridge regression on ``[O_n, u_n / p]`` (the input scaled by
the exploration amplitude, so that the ridge penalty sees it at the scale of the other
features; ``W_u`` is rescaled after the solve) with the streamed
:class:`~toolkit.rc.RidgeAccumulator` and its time-averaged ``beta`` convention, from a
run of the free plant driven by the same band-limited
:class:`~toolkit.rc.ExplorationInput` as the dESN, sampled at ``t_n`` and held over
each interval (as the control input is).

Control law (feedback linearisation with a linear gain ``K``)::

    u_n = clip( pinv(W_u) [ r_{n+1} + K (y_n - r_n) - y_n - W O_n ],  -u_max, u_max )

so that, where the model is exact and the input is not clipped, the error
``e_n = y_n - r_n`` obeys ``e_{n+1} = K e_n``: stable for ``|K| < 1`` (``K = 0`` is
dead-beat). ``r_{n+1} = r(t_n + dt)``: the reference is read one step ahead. With fewer
inputs than outputs (the circuit: two measured, one actuated) ``pinv`` gives the
least-squares input.

Choices the papers leave open are parameters: the tap spacing ``s``, the monomial set,
the measurement scale ``sigma_y`` (it keeps the monomials of order one, which helps the
ridge solve and the fixed-point formats), the input bound ``u_max`` and the gain ``K``.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np

from .._errors import ExplorationDivergedError, check
from .._threads import single_blas_thread
from ..sim import LoopState, Trajectory, initial_state, simulate, steps_of
from ._base import BaseEstimator
from ._exploration import ExplorationInput
from ._ridge import RidgeAccumulator

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..plants import Plant
    from ..protocol import Controller
    from ..references import Reference

MONOMIALS = ("all", "diagonal")
#: ``|K| < 1``: the model's error dynamics ``e_{n+1} = K e_n`` contract; studies/ngrc
#: (stability vs K) measures the range that holds on each plant
GAIN_RANGE = (-1.0, 1.0)
_BLOCK = 4096  # feature rows per ridge update: memory flat in T_train


def monomial_exponents(d: int, order: int, monomials: str = "all") -> tuple[tuple[int, ...], ...]:
    """Index tuples of the nonlinear monomials of ``d`` linear features, degree 2..order.

    Parameters
    ----------
    d : int
        Number of linear features (``k m``).
    order : int
        Highest degree (``1``: none).
    monomials : {"all", "diagonal"}
        Every unique monomial, or the powers of single features only.

    Returns
    -------
    tuple of tuple of int
        Each tuple lists the (sorted) linear-feature indices multiplied together.
    """
    out = []
    for deg in range(2, order + 1):
        if monomials == "all":
            out += list(itertools.combinations_with_replacement(range(d), deg))
        else:
            out += [(i,) * deg for i in range(d)]
    return tuple(out)


@dataclass(frozen=True)
class NGRCFeatures:
    """The NG-RC feature map (see the module docstring).

    Parameters
    ----------
    n_outputs : int
        ``m``, measured outputs.
    k : int
        Delay taps (``>= 1``; 1 = the current sample only).
    s : int
        Tap spacing in control intervals (``>= 1``).
    order : int
        Highest monomial degree (``>= 1``).
    monomials : {"all", "diagonal"}
    constant : bool
        Whether ``O`` starts with a constant 1.
    input_scale : float
        ``sigma_y``, multiplies ``y`` before the monomials are formed.
    """

    n_outputs: int
    k: int
    s: int
    order: int
    monomials: str = "all"
    constant: bool = True
    input_scale: float = 1.0

    @property
    def n_linear(self) -> int:
        return self.k * self.n_outputs

    @property
    def exponents(self) -> tuple:
        return monomial_exponents(self.n_linear, self.order, self.monomials)

    @property
    def n_features(self) -> int:
        """Length of ``O`` (constant, linear and nonlinear parts)."""
        return int(self.constant) + self.n_linear + len(self.exponents)

    @property
    def history(self) -> int:
        """Samples kept besides the current one: ``(k - 1) s``."""
        return (self.k - 1) * self.s

    def linear(self, Y: np.ndarray) -> np.ndarray:
        """Linear features of every row ``n >= history`` of a sample series.

        Parameters
        ----------
        Y : ndarray, shape (n, m)
            Measurements at consecutive control instants, oldest first.

        Returns
        -------
        ndarray, shape (n - history, k m)
        """
        Y = np.asarray(Y, float) * self.input_scale
        H = self.history
        n = Y.shape[0] - H
        return np.hstack([Y[H - j * self.s: H - j * self.s + n] for j in range(self.k)])

    def transform(self, lin: np.ndarray) -> np.ndarray:
        """The feature vectors ``O`` from linear features.

        Parameters
        ----------
        lin : ndarray, shape (n, k m)
            From :meth:`linear`.

        Returns
        -------
        ndarray, shape (n, n_features)
        """
        lin = np.atleast_2d(lin)
        parts = [np.ones((lin.shape[0], 1))] if self.constant else []
        parts.append(lin)
        for idx in self.exponents:
            parts.append(np.prod(lin[:, list(idx)], axis=1, keepdims=True))
        return np.hstack(parts)


class _Explorer:
    """The exploration input as a sampled controller: ``v_train(t_n)`` held over each
    interval; it logs the measurements it is shown (the training data)."""

    needs = "nothing"

    def __init__(self, signal: ExplorationInput, dt: float, n_inputs: int, n_outputs: int, t0: float) -> None:
        self.signal, self.dt, self.t0 = signal, dt, t0
        self.n_inputs, self.n_outputs = n_inputs, n_outputs
        self.y: list[np.ndarray] = []
        self.v: list[np.ndarray] = []

    def reset(self, seed: int | None = None) -> None:
        return None

    def step(self, state: Any, t: float, y: ArrayLike, reference: Any) -> tuple[np.ndarray, Any]:
        v = self.signal(np.array([t - self.t0]))[0]
        self.y.append(np.array(y, float))
        self.v.append(v)
        return v, state


class NGRCController(BaseEstimator):
    """A next-generation reservoir computer with a feedback-linearising control law.

    Hyperparameters are stored as given; :meth:`fit` validates them and does the work
    (the estimator contract of :class:`~toolkit.rc.BaseEstimator`: ``get_params``,
    ``set_params``, :func:`~toolkit.rc.clone`; learned attributes end in ``_``).

    Parameters
    ----------
    dt : float
        Control interval: the controller samples ``y`` and sets a held input every
        ``dt`` (a multiple of the plant step).
    k : int, default 2
        Delay taps.
    s : int, default 1
        Tap spacing, in control intervals.
    order : int, default 2
        Highest monomial degree (1 = linear NG-RC).
    monomials : {"all", "diagonal"}, default "all"
        Unique monomials of the linear features, or the powers of single features.
    constant : bool, default True
        Include a constant feature.
    input_scale : float, default 1
        ``sigma_y``: the measurement is multiplied by it before the features are formed.
    K : float, default 0
        Feedback gain: the modelled error obeys ``e_{n+1} = K e_n``; ``-1 < K < 1``.
    u_max : float, optional
        Bound on each input component (``None``: unbounded).
    lam : float, default 0.05
        ``lambda`` of the exploration input (cut-off ``1 / lambda``).
    p : float, default 10
        Exploration amplitude (``> 0``; the input enters the regression as ``u / p``).
    T_init, T_train : float
        Training samples are taken from ``T_init`` to ``T_train`` of the exploration
        run (``(k - 1) s dt <= T_init < T_train``, both multiples of ``dt``).
    beta : float, default 1e-8
        Ridge parameter (time-averaged convention, :mod:`toolkit.rc._ridge`).
    cv_betas : sequence of float, optional
        Choose ``beta`` among these by 5-fold blocked cross-validation.
    seed : int or numpy.random.SeedSequence, optional
        Streams of the exploration input and of the training loop's noise.

    Attributes
    ----------
    W_ : ndarray, shape (m, n_features)
        Model weights on ``O``.
    W_u_ : ndarray, shape (m, l)
        Model weights on the input.
    W_out_ : ndarray, shape (m, n_features + l)
        ``[W_ | W_u_]``, the ridge solution.
    gain_matrix_ : ndarray, shape (l, n_features + 2 m)
        The control law folded into one matrix: ``u = G [O_n, r_{n+1}, r_n]`` before the
        bound.
    beta_, inversion_error_, train_seconds_, n_samples_, h_ : float, float, float, int, float
        Ridge parameter used, normalised one-step error on the training samples, wall
        time, number of training samples, plant step.
    training_ : Trajectory
        The recorded exploration run.

    Examples
    --------
    >>> from toolkit.plants import Lorenz63
    >>> ctrl = NGRCController(dt=0.01, k=1, order=2, input_scale=0.05, T_init=0.5,
    ...                       T_train=3.0, seed=0).fit(Lorenz63())
    >>> ctrl.n_samples_
    250
    """

    needs = "data only"

    def __init__(self, dt: float = 0.01, *, k: int = 2, s: int = 1, order: int = 2,
                 monomials: str = "all", constant: bool = True, input_scale: float = 1.0,
                 K: float = 0.0, u_max: float | None = None, lam: float = 0.05, p: float = 10.0,
                 T_init: float = 1.0, T_train: float = 25.0, beta: float = 1e-8,
                 cv_betas: Sequence[float] | None = None,
                 seed: int | np.random.SeedSequence | None = None) -> None:
        self.dt, self.k, self.s, self.order = dt, k, s, order
        self.monomials, self.constant, self.input_scale = monomials, constant, input_scale
        self.K, self.u_max = K, u_max
        self.lam, self.p, self.T_init, self.T_train = lam, p, T_init, T_train
        self.beta, self.cv_betas, self.seed = beta, cv_betas, seed

    def validate(self, plant: Plant | None = None) -> None:
        """Check the hyperparameters (and their fit to ``plant``); one-line ConfigError.

        Parameters
        ----------
        plant : Plant, optional
            When given, ``dt`` must be a multiple of ``plant.h`` and the training window
            a multiple of ``dt``.
        """
        def is_int(x: object) -> bool:
            return isinstance(x, (int, np.integer)) and not isinstance(x, bool)

        def is_real(x: Any) -> bool:
            return (isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
                    and math.isfinite(float(x)))

        check(is_real(self.dt) and self.dt > 0, f"dt = {self.dt!r}: the control interval must be a time > 0")
        check(is_int(self.k) and self.k >= 1, f"k = {self.k!r}: the number of delay taps must be an integer >= 1")
        check(is_int(self.s) and self.s >= 1, f"s = {self.s!r}: the tap spacing must be an integer >= 1")
        check(is_int(self.order) and self.order >= 1,
              f"order = {self.order!r}: the polynomial order must be an integer >= 1")
        check(self.monomials in MONOMIALS,
              f"monomials = {self.monomials!r}: choose one of {', '.join(MONOMIALS)}")
        check(isinstance(self.constant, (bool, np.bool_)), f"constant = {self.constant!r}: must be True or False")
        check(is_real(self.input_scale) and self.input_scale > 0,
              f"input_scale = {self.input_scale!r}: must be > 0")
        lo, hi = GAIN_RANGE
        check(is_real(self.K) and lo < self.K < hi,
              f"K = {self.K!r}: the feedback gain must satisfy {lo:g} < K < {hi:g} "
              f"(the modelled error e_n+1 = K e_n must contract)")
        check(self.u_max is None or (is_real(self.u_max) and self.u_max > 0),
              f"u_max = {self.u_max!r}: the input bound must be > 0 (or None)")
        check(is_real(self.lam) and self.lam > 0, f"lambda = {self.lam!r}: must be > 0")
        check(is_real(self.p) and self.p > 0,
              f"p = {self.p!r}: the exploration amplitude must be > 0 (it identifies W_u)")
        check(is_real(self.beta) and self.beta >= 0, f"beta = {self.beta!r}: must be >= 0")
        check(is_real(self.T_train) and self.T_train > 0, f"T_train = {self.T_train!r}: must be > 0")
        hist = (self.k - 1) * self.s * self.dt
        check(is_real(self.T_init) and hist - 1e-12 <= self.T_init < self.T_train,
              f"T_init = {self.T_init!r}: must satisfy (k - 1) s dt = {hist:g} <= T_init < T_train = {self.T_train}")
        if plant is not None:
            steps_of(self.dt, plant.h, "dt")
            for name in ("T_init", "T_train"):
                n = getattr(self, name) / self.dt
                check(abs(n - round(n)) <= 1e-6 * max(1.0, n),
                      f"{name} = {getattr(self, name)!r}: must be a multiple of the control interval dt = {self.dt:g}")

    def features_spec(self, n_outputs: int) -> NGRCFeatures:
        """The feature map of these hyperparameters for ``n_outputs`` measurements.

        Parameters
        ----------
        n_outputs : int

        Returns
        -------
        NGRCFeatures
        """
        return NGRCFeatures(n_outputs, int(self.k), int(self.s), int(self.order), self.monomials,
                            bool(self.constant), float(self.input_scale))

    # -- the controller protocol -----------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return self.W_u_.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.W_u_.shape[0]

    def reset(self, seed: int | None = None) -> None:
        """No history yet: the first step fills the taps with its measurement.

        Parameters
        ----------
        seed : int, optional
            Unused (the controller is deterministic).
        """
        return None

    def step(self, state: np.ndarray | None, t: float, y: ArrayLike,
             reference: Callable[[np.ndarray], ArrayLike]) -> tuple[np.ndarray, np.ndarray]:
        """One control interval: push ``y``, form ``O``, return the bounded input.

        Parameters
        ----------
        state : ndarray of shape (history + 1, m), or None
            Past measurements, oldest first (``None``: a fresh start).
        t : float
        y : array_like, shape (m,)
        reference : callable
            ``r(t)``; read at ``t`` and ``t + dt``.

        Returns
        -------
        v : ndarray, shape (l,)
        state : ndarray
        """
        y = np.asarray(y, float).reshape(self.n_outputs)
        H = self.features_.history
        if state is None:
            state = np.tile(y, (H + 1, 1))
        else:
            state = np.vstack([state[1:], y]) if H else y[None, :]
        lin = self.features_.linear(state)
        O = self.features_.transform(lin)[0]
        r = np.asarray(reference(np.array([t, t + self.dt])), float)
        return self._law(O, r[1], r[0]), state

    def _law(self, O: np.ndarray, r_next: np.ndarray, r_now: np.ndarray) -> np.ndarray:
        u = self.gain_matrix_ @ np.concatenate([O, r_next, r_now])
        if self.u_max is not None:
            u = np.clip(u, -self.u_max, self.u_max)
        return u

    def predict(self, Y: ArrayLike, U: ArrayLike) -> np.ndarray:
        """The model's next measurements ``y_{n+1}`` for a sample series.

        Parameters
        ----------
        Y : array_like, shape (n, m)
            Measurements at consecutive control instants.
        U : array_like, shape (n, l)
            Inputs held over each interval.

        Returns
        -------
        ndarray, shape (n - history, m)
            Predictions of ``Y[history + 1:]`` (the last one is beyond the series).
        """
        Y, U = np.asarray(Y, float), np.asarray(U, float)
        H = self.features_.history
        O = self.features_.transform(self.features_.linear(Y))
        return Y[H:] + O @ self.W_.T + U[H:] @ self.W_u_.T

    # -- training ------------------------------------------------------------------------
    def fit(self, plant: Plant, reference: Reference | None = None, *, state: LoopState | None = None,
            x0: ArrayLike | None = None, record_every: int = 1) -> NGRCController:
        """Train on ``plant`` driven by the exploration input (no controller in the loop).

        Parameters
        ----------
        plant : Plant
        reference : Reference, optional
            Unused (the NG-RC learns a model; any reference is chosen at control time).
        state : LoopState, optional
            Continue a running loop; else start at ``x0``.
        x0 : array_like, optional
            Initial plant state (default ``plant.x0``).
        record_every : int, default 1
            Decimation of the recorded training trajectory, in control intervals.

        Returns
        -------
        self
        """
        self.validate(plant)
        with single_blas_thread():  # results must not depend on the BLAS thread count
            return self._fit(plant, state, x0, record_every)

    def _fit(self, plant: Plant, state: LoopState | None, x0: ArrayLike | None,
             record_every: int) -> NGRCController:
        m, l = plant.n_outputs, plant.n_inputs
        feats = self.features_spec(m)
        ss = self.seed if isinstance(self.seed, np.random.SeedSequence) else np.random.SeedSequence(self.seed)
        s_exp, s_noise = ss.spawn(2)
        n_hold = steps_of(self.dt, plant.h, "dt")
        sig = ExplorationInput(self.T_train + self.dt, self.lam, self.p, l, np.random.default_rng(s_exp),
                               max_dt=self.dt)
        if state is None:
            state = initial_state(plant, x0=x0, seed=s_noise)
        explorer = _Explorer(sig, self.dt, l, m, state.t)
        tic = time.perf_counter()
        # one sample more than the window: the last target y_{n+1}
        traj = cast(Trajectory, simulate(plant, cast("Controller", explorer), np.zeros(m),
                                         duration=self.T_train + self.dt, state=state,
                                         record_every=n_hold * int(record_every), label="train"))
        if traj.diverged:
            raise ExplorationDivergedError(f"the exploration run diverged at t = {traj.t_diverged}: lower "
                                           f"p = {self.p!r}", cast(float, traj.t_diverged))
        Y, V = np.asarray(explorer.y), np.asarray(explorer.v)
        n0, n1 = int(round(self.T_init / self.dt)), int(round(self.T_train / self.dt))
        folds = 5 if self.cv_betas is not None else 1
        acc = RidgeAccumulator(feats.n_features + l, m, folds=folds)
        H = feats.history
        fold_len = max(1, -(-(n1 - n0) // folds))
        for a in range(n0, n1, _BLOCK):
            b = min(a + _BLOCK, n1)
            for f in range(folds):  # contiguous blocks for cross-validation
                fa, fb = max(a, n0 + f * fold_len), min(b, n0 + (f + 1) * fold_len)
                if f == folds - 1:
                    fb = b
                if fa >= fb:
                    continue
                O = feats.transform(feats.linear(Y[fa - H: fb]))
                acc.add(np.hstack([O, V[fa:fb] / self.p]), Y[fa + 1: fb + 1] - Y[fa:fb], f)
        if self.cv_betas is not None:
            self.beta_, self.cv_errors_ = acc.cross_validate(self.cv_betas)
        else:
            self.beta_ = float(self.beta)
        W_out = acc.solve(self.beta_)
        inversion_error = acc.nrmse(W_out)
        W_out[:, feats.n_features:] /= self.p  # back to the plant's input units
        self.train_seconds_ = time.perf_counter() - tic
        self._set_fitted(feats, W_out, h=plant.h, inversion_error=inversion_error,
                         n_samples=n1 - n0, train_seconds=self.train_seconds_, beta=self.beta_)
        self.training_ = traj
        return self

    def _set_fitted(self, feats: NGRCFeatures, W_out: np.ndarray, *, h: float, inversion_error: float,
                    n_samples: int, train_seconds: float, beta: float) -> None:
        nf = feats.n_features
        self.features_ = feats
        self.W_out_ = np.asarray(W_out, float)
        self.W_, self.W_u_ = self.W_out_[:, :nf], self.W_out_[:, nf:]
        self.h_, self.inversion_error_ = float(h), float(inversion_error)
        self.n_samples_, self.train_seconds_, self.beta_ = int(n_samples), float(train_seconds), float(beta)
        self.gain_matrix_ = _fold_law(feats, self.W_, self.W_u_, float(self.K))

    @classmethod
    def from_model(cls, fitted: NGRCController, **law: float | None) -> NGRCController:
        """The same learnt model under another control law (``K``, ``u_max``).

        Parameters
        ----------
        fitted : NGRCController
            A fitted controller; its model ``W_out_`` is reused (no new training).
        **law
            ``K`` and/or ``u_max``.

        Returns
        -------
        NGRCController
        """
        check(hasattr(fitted, "W_out_"), "from_model: the controller is not fitted")
        check(set(law) <= {"K", "u_max"}, f"from_model changes only K and u_max, not {sorted(set(law) - {'K', 'u_max'})}")
        obj = cls(**{**fitted.get_params(), **law})
        obj.validate()
        obj._set_fitted(fitted.features_, fitted.W_out_, h=fitted.h_, inversion_error=fitted.inversion_error_,
                        n_samples=fitted.n_samples_, train_seconds=fitted.train_seconds_, beta=fitted.beta_)
        obj.training_ = fitted.training_
        return obj

    # -- save / load (arrays + metadata; toolkit.rc._io writes them) -----------------
    def _to_arrays(self) -> tuple[dict, dict]:
        """``(arrays, metadata)`` of a fitted controller, for :mod:`toolkit.rc._io`."""
        check(hasattr(self, "W_out_"), "the controller is not fitted: call fit() before saving")
        params = {k: v for k, v in self.get_params().items() if k != "seed"}
        meta = {"params": params, "n_outputs": self.n_outputs, "n_inputs": self.n_inputs,
                "h": self.h_, "beta": self.beta_, "inversion_error": self.inversion_error_,
                "n_samples": self.n_samples_, "train_seconds": self.train_seconds_}
        return {"W_out": self.W_out_}, meta

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> "NGRCController":
        """A fitted controller from :meth:`_to_arrays`' output (validated).

        Parameters
        ----------
        arrays : dict
            ``{"W_out": (m, n_features + l)}``.
        meta : dict
            ``params`` (the hyperparameters), ``n_outputs``, ``n_inputs``, ``h``, ``beta``,
            ``inversion_error``, ``n_samples``, ``train_seconds``.

        Returns
        -------
        NGRCController
        """
        obj = cls(**meta["params"])
        obj.validate()
        m, l = int(meta["n_outputs"]), int(meta["n_inputs"])
        feats = obj.features_spec(m)
        W_out = np.asarray(arrays["W_out"], float)
        check(W_out.shape == (m, feats.n_features + l) and np.all(np.isfinite(W_out)),
              f"W_out has shape {W_out.shape}; the NG-RC needs finite ({m}, {feats.n_features + l})")
        obj._set_fitted(feats, W_out, h=meta["h"], inversion_error=meta["inversion_error"],
                        n_samples=meta["n_samples"], train_seconds=meta["train_seconds"],
                        beta=meta["beta"])
        return obj


def _fold_law(feats: NGRCFeatures, W: np.ndarray, W_u: np.ndarray, K: float) -> np.ndarray:
    """``G`` with ``u = G [O, r_{n+1}, r_n]`` (the law of the module docstring)."""
    m = W.shape[0]
    P = np.linalg.pinv(W_u)  # (l, m)
    # -(1 - K) y_n is read from the first linear block of O: y_n = lin[:m] / sigma_y
    Y_of_O = np.zeros((m, feats.n_features))
    c = int(feats.constant)
    Y_of_O[:, c:c + m] = np.eye(m) / feats.input_scale
    M = P @ (-W - (1.0 - K) * Y_of_O)
    return np.hstack([M, P, -K * P])


# ----------------------------------------------------------------------- designs
#: NG-RC design for ``lorenz-uss`` (Lorenz63, h = 1e-3, the positive USS)
LORENZ_NGRC: dict[str, Any] = dict(dt=0.01, k=1, s=1, order=3, monomials="all", input_scale=0.05, K=0.0,
                   u_max=200.0, lam=0.05, p=10.0, T_init=1.0, T_train=51.0, beta=1e-8,
                   control_time=50.0, window=25.0)
#: NG-RC design for ``mg-uss`` (Mackey-Glass, h = 0.1, tau = 17, x = 1): a second tap
#: at the delay (s dt = 17)
MG_NGRC: dict[str, Any] = dict(dt=0.5, k=2, s=34, order=2, monomials="all", input_scale=1.0, K=0.0,
               u_max=1.0, lam=1.0, p=0.1, T_init=17.0, T_train=717.0, beta=1e-8,
               control_time=1000.0, window=500.0)
#: NG-RC design for the double-scroll circuit (h = 0.1 us; V1, V2 measured, v1 actuated);
#: one control evaluation per microsecond, the board's ADC rate. The exploration is white
#: at that rate (lam = 2 dt): a smoother input is nearly collinear with the delayed taps,
#: and W_u is then not identified (measured: W_u 300x too small with lam = 24 us)
CIRCUIT_NGRC = dict(dt=1e-6, k=2, s=1, order=3, monomials="all", input_scale=1.0, K=0.5,
                    u_max=1e-3, lam=2e-6, p=22.5e-6, T_init=16e-6, T_train=8192e-6, beta=1e-8,
                    control_time=4096e-6, window=2048e-6)
#: keys of a design that belong to the protocol, not to :class:`NGRCController`
PROTOCOL_KEYS = ("control_time", "window")


def controller_params(design: dict) -> dict:
    """The :class:`NGRCController` keyword arguments of a design dictionary.

    Parameters
    ----------
    design : dict
        A design such as :data:`LORENZ_NGRC` (protocol keys are dropped; ``lambda``, the
        paper's symbol, is accepted for ``lam``).

    Returns
    -------
    dict
    """
    names = NGRCController._param_names()
    if "lambda" in design:  # the paper's symbol for the exploration time scale
        check("lam" not in design, "design: give lambda or lam, not both")
        design = {("lam" if k == "lambda" else k): v for k, v in design.items()}
    unknown = [k for k in design if k not in names and k not in PROTOCOL_KEYS]
    check(not unknown, f"design keys {unknown}: not NG-RC parameters; allowed: "
                       f"{', '.join([*names, *PROTOCOL_KEYS])}")
    return {k: v for k, v in design.items() if k in names}


def fit_ngrc(plant: Plant, reference: Reference | None, design: dict,
             seed: int | np.random.SeedSequence | None = None) -> NGRCController:
    """Fit the NG-RC of ``design`` on ``plant`` (the call an experiment table makes).

    Parameters
    ----------
    plant : Plant
    reference : Reference or None
        Unused by the training (kept for the shared ``build(plant, reference, ...)`` form).
    design : dict
        Hyperparameters (e.g. :data:`LORENZ_NGRC`); the protocol keys are ignored here.
    seed : int or numpy.random.SeedSequence, optional

    Returns
    -------
    NGRCController
        Fitted; its ``training_.final_state`` is where the control phase continues.
    """
    params = controller_params(design)
    params["seed"] = seed
    return NGRCController(**params).fit(plant, reference)


@dataclass(frozen=True)
class NGRCRun:
    """A fitted NG-RC and its control phase.

    Attributes
    ----------
    controller : NGRCController
    control : Trajectory
        The control phase (continuing the training run).
    control_error : float or None
        Mean ``|y - r|`` over the last ``window`` of the control phase.
    control_rmse : float or None
        RMS ``|y - r|`` over the same window.
    control_max : float or None
        ``max |v_j|`` over the window.
    n_samples : int
        Training samples.
    status : str
        ``"ok"`` or ``"diverged"``.
    """

    controller: NGRCController
    control: Trajectory
    control_error: float | None
    control_rmse: float | None
    control_max: float | None
    n_samples: int
    status: str


def run_ngrc(plant: Plant, reference: Reference, design: dict, seed: int | np.random.SeedSequence | None = None,
             *, record_every: int = 1) -> NGRCRun:
    """Fit on ``plant``, then control it towards ``reference`` for ``control_time``.

    Parameters
    ----------
    plant : Plant
    reference : Reference
    design : dict
        Hyperparameters plus ``control_time`` and ``window`` (e.g. :data:`LORENZ_NGRC`).
    seed : int or numpy.random.SeedSequence, optional
    record_every : int, default 1
        Decimation of the control record, in control intervals.

    Returns
    -------
    NGRCRun
    """
    from ..metrics import control_effort, control_error, control_rmse

    check("control_time" in design and "window" in design,
          "design: give control_time and window (the control protocol)")
    ctrl = fit_ngrc(plant, reference, design, seed)
    n_hold = steps_of(ctrl.dt, plant.h, "dt")
    traj = cast(Trajectory, simulate(plant, cast("Controller", ctrl), reference, duration=design["control_time"],
                                     state=ctrl.training_.final_state, record_every=n_hold * record_every,
                                     label="control"))
    if traj.diverged:
        return NGRCRun(ctrl, traj, None, None, None, ctrl.n_samples_, "diverged")
    assert traj.final_state is not None
    win = traj.window(traj.final_state.t - design["window"])
    return NGRCRun(ctrl, traj, control_error(win), control_rmse(win), control_effort(win)[1],
                   ctrl.n_samples_, "ok")
