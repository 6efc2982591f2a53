"""The NG-RC controller as an FPGA evaluates it: integer features and one MAC array.

One control evaluation (every ``dt``, a whole number of clock ticks)::

    z      = round(sigma * [y_n, r_{n+1}, r_n] >> fw)         3m products, state_fmt
    lin    = [z_y(n), z_y(n - s), ..., z_y(n - (k-1) s)]       from the tap ring
    mono   = round(mono' * lin_j >> fs)                        one product per monomial
    O      = [1, lin, mono]                                    state_fmt words
    acc    = G [O, z_r(n+1), z_r(n)]                           exact, fw + fs fraction bits
    u      = clip(fit_out(round(acc >> (fw + fs - fo))), -u_max, u_max)

``G`` is the control law of :class:`toolkit.rc.NGRCController` folded into one matrix
(``gain_matrix_``, its reference columns divided by ``sigma``), quantised to ``weight_fmt``;
a monomial of degree ``d`` is the product of its degree ``d - 1`` prefix and one linear
word, so each costs one multiplier. The formats default to those of the dESN's design
(:class:`FixedPointESN`: states ``Q7.24``, 32-bit weights and output fitted to their
range); :class:`HardwareModel` supplies the same ADC, DAC, V-to-I and latency. Pass
``solve_time=`` one clock period to the :class:`HardwareModel` for the one tick the dESN's
readout takes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from toolkit._errors import ConfigError, check
from toolkit.hardware._fixed import OverflowCounter, QFormat, _fit, _round_shift, _wide_rescale, _wide_sum
from toolkit.hardware._fpga_esn import DEFAULT_STATE_FMT

if TYPE_CHECKING:
    from toolkit.rc import NGRCController
    from toolkit.references import Reference


@dataclass(frozen=True)
class FixedPointNGRCState:
    """Registers of a :class:`FixedPointNGRC` between evaluations.

    Parameters
    ----------
    taps : ndarray of int64, shape (history + 1, m), or None
        Scaled measurement words, oldest first (``None`` before the first sample).
    overflows : int, default 0
        Overflow events since :meth:`FixedPointNGRC.reset`.
    """

    taps: np.ndarray | None
    overflows: int = 0


@dataclass(frozen=True, eq=False)
class FixedPointNGRC:
    """An NG-RC controller in fixed point (see the module docstring).

    Build it with :meth:`from_controller`; the constructor takes words.

    Parameters
    ----------
    G : ndarray of int64, shape (l, n_features + 2 m)
        The folded control law, ``weight_fmt`` words.
    scale : int
        ``sigma`` as a ``weight_fmt`` word.
    u_max : int or None
        The input bound as an ``out_fmt`` word.
    exponents : tuple of tuple of int
        Linear-feature indices of each nonlinear monomial (degree order).
    n_outputs, k, s : int
        Measurements, delay taps, tap spacing.
    constant : bool
        Whether ``O`` starts with 1.
    state_fmt, weight_fmt, out_fmt : QFormat
    dt : float
        Control interval in seconds.

    Attributes
    ----------
    n_inputs, n_outputs : int
    needs : str
        ``"data only"``.
    """

    G: np.ndarray
    scale: int
    u_max: int | None
    exponents: tuple
    n_outputs: int
    k: int
    s: int
    constant: bool
    state_fmt: QFormat
    weight_fmt: QFormat
    out_fmt: QFormat
    dt: float
    _prefix: tuple = field(init=False, repr=False)
    _blocks: tuple = field(init=False, repr=False)
    needs = "data only"

    def __post_init__(self) -> None:
        for name in ("state_fmt", "weight_fmt", "out_fmt"):
            check(isinstance(getattr(self, name), QFormat),
                  f"FixedPointNGRC {name} = {getattr(self, name)!r} must be a QFormat")
        check(self.weight_fmt.word_bits + self.state_fmt.word_bits <= 64,
              f"FixedPointNGRC: weight_fmt {self.weight_fmt} x state_fmt {self.state_fmt} products "
              f"need at most 64 bits")
        shift = self.weight_fmt.frac_bits + self.state_fmt.frac_bits - self.out_fmt.frac_bits
        check(shift >= 0, f"FixedPointNGRC out_fmt {self.out_fmt} has more fraction bits than the "
                          f"products ({self.weight_fmt.frac_bits} + {self.state_fmt.frac_bits})")
        G = np.array(self.G, dtype=np.int64, copy=True)
        G.flags.writeable = False
        object.__setattr__(self, "G", G)
        m, d = self.n_outputs, self.k * self.n_outputs
        n_feat = int(self.constant) + d + len(self.exponents)
        check(G.ndim == 2 and G.shape[1] == n_feat + 2 * m,
              f"FixedPointNGRC G has shape {G.shape}; expected (l, {n_feat + 2 * m})")
        # each monomial = (index of its prefix monomial or -1 - linear index) x linear word
        pos = {(i,): -1 - i for i in range(d)}
        prefix = []
        for j, idx in enumerate(self.exponents):
            check(idx[:-1] in pos, f"FixedPointNGRC exponents: {idx} lacks its prefix {idx[:-1]}")
            prefix.append((pos[idx[:-1]], idx[-1]))
            pos[idx] = j
        object.__setattr__(self, "_prefix", tuple(prefix))
        blocks, start = [], 0
        degrees = [len(e) for e in self.exponents]
        for deg in sorted(set(degrees)):
            n = degrees.count(deg)
            pre = np.array([p for p, _ in prefix[start:start + n]], dtype=np.int64)
            last = np.array([i for _, i in prefix[start:start + n]], dtype=np.int64)
            blocks.append((slice(start, start + n), pre, last))
            start += n
        object.__setattr__(self, "_blocks", tuple(blocks))

    @classmethod
    def from_controller(cls, controller: NGRCController, *, state_fmt: QFormat = DEFAULT_STATE_FMT,
                        weight_fmt: QFormat | None = None, out_fmt: QFormat | None = None) -> "FixedPointNGRC":
        """Quantise a fitted :class:`toolkit.rc.NGRCController`.

        Parameters
        ----------
        controller : NGRCController
            Fitted.
        state_fmt : QFormat, default QFormat(32, 24)
            Format of measurements, features and references (the dESN's state format).
        weight_fmt : QFormat, optional
            Default: ``QFormat.fitting`` of ``max |G|`` and ``sigma`` in
            ``min(32, 64 - state_fmt.word_bits)`` bits.
        out_fmt : QFormat, optional
            Default: ``QFormat.fitting`` of ``u_max`` (or, unbounded, of the largest
            ``|G x|`` for features in the state range) in 32 bits.

        Returns
        -------
        FixedPointNGRC
        """
        check(hasattr(controller, "gain_matrix_"), "FixedPointNGRC.from_controller: fit the NGRCController first")
        feats = controller.features_
        m = feats.n_outputs
        G = np.array(controller.gain_matrix_, float)
        G[:, -2 * m:] /= feats.input_scale  # the references enter scaled, as y does
        wb = min(32, 64 - state_fmt.word_bits)
        if weight_fmt is None:
            top = max(float(np.max(np.abs(G))), feats.input_scale)
            weight_fmt = QFormat.fitting(top, wb, rounding=state_fmt.rounding, overflow=state_fmt.overflow)
        if out_fmt is None:
            bound = (controller.u_max if controller.u_max is not None
                     else float(np.max(np.sum(np.abs(G), axis=1))) * state_fmt.max_value)
            out_fmt = QFormat.fitting(bound, 32, max_frac_bits=min(32, weight_fmt.frac_bits + state_fmt.frac_bits),
                                      rounding=state_fmt.rounding, overflow="saturate")
        counter = OverflowCounter()
        scale = int(weight_fmt.to_words(np.array(feats.input_scale), counter))
        check(scale >= 1, f"input_scale = {feats.input_scale:g} rounds to zero in {weight_fmt}")
        # the features are built with the quantised sigma: a column of degree d is corrected
        # by (sigma / sigma_q)**d, so that the law is unchanged up to the rounding of G
        ratio = feats.input_scale / (scale * weight_fmt.resolution)
        degree = np.array(([0] if feats.constant else []) + [1] * feats.n_linear
                          + [len(e) for e in feats.exponents] + [1] * (2 * m))
        Gw = weight_fmt.to_words(G * ratio ** degree, counter)
        if counter.count:
            raise ConfigError(f"the NG-RC law does not fit weight_fmt {weight_fmt}; choose a wider format")
        u_max = None if controller.u_max is None else int(out_fmt.to_words(np.array(controller.u_max)))
        return cls(G=Gw, scale=scale, u_max=u_max, exponents=feats.exponents, n_outputs=m,
                   k=feats.k, s=feats.s, constant=feats.constant, state_fmt=state_fmt,
                   weight_fmt=weight_fmt, out_fmt=out_fmt, dt=float(controller.dt))

    @property
    def n_inputs(self) -> int:
        return self.G.shape[0]

    @property
    def prefixes(self) -> tuple:
        """How each monomial is formed: ``(prefix, j)`` per monomial (degree order), the
        product of its prefix (``prefix >= 0``: that monomial; ``< 0``: the linear
        feature ``-1 - prefix``) and the linear feature ``j``."""
        return self._prefix

    @property
    def history(self) -> int:
        return (self.k - 1) * self.s

    @property
    def n_features(self) -> int:
        return int(self.constant) + self.k * self.n_outputs + len(self.exponents)

    def reset(self, seed: int | None = None) -> FixedPointNGRCState:
        """Empty tap ring (the first sample fills it).

        Parameters
        ----------
        seed : int, optional
            Unused.

        Returns
        -------
        FixedPointNGRCState
        """
        return FixedPointNGRCState(None, 0)

    def step_words(self, state: FixedPointNGRCState, y: ArrayLike, r_next: ArrayLike,
                   r_now: ArrayLike) -> tuple[np.ndarray, FixedPointNGRCState]:
        """One evaluation in words: returns ``(u words of out_fmt, new state)``.

        Parameters
        ----------
        state : FixedPointNGRCState
        y, r_next, r_now : array_like of float, shape (m,)
            Measurement and references (quantised to ``state_fmt``).

        Returns
        -------
        u : ndarray of int64, shape (l,)
        state : FixedPointNGRCState
        """
        sf, fw, fs = self.state_fmt, self.weight_fmt.frac_bits, self.state_fmt.frac_bits
        counter = OverflowCounter()
        raw = sf.to_words(np.concatenate([np.asarray(v, float).reshape(self.n_outputs)
                                          for v in (y, r_next, r_now)]), counter)
        z = _fit(_round_shift(raw * self.scale, fw, sf.rounding), sf, counter)
        m = self.n_outputs
        zy = z[:m]
        if state.taps is None:
            taps = np.tile(zy, (self.history + 1, 1))
        else:
            taps = np.vstack([state.taps[1:], zy[None, :]])
        H = self.history
        lin = np.concatenate([taps[H - j * self.s] for j in range(self.k)])
        mono = np.zeros(len(self.exponents), dtype=np.int64)
        for sl, pre, last in self._blocks:  # one degree at a time: its prefixes are done
            a = np.where(pre < 0, lin[np.maximum(-1 - pre, 0)], mono[np.maximum(pre, 0)])
            mono[sl] = sf.mul(a, lin[last], counter)
        parts = ([np.array([1 << fs], dtype=np.int64)] if self.constant else []) + [lin, mono, z[m:]]
        x = np.concatenate(parts)
        hi, lo = _wide_sum(self.G * x[None, :], axis=1)
        u = _wide_rescale(hi, lo, fw + fs - self.out_fmt.frac_bits, self.out_fmt, counter)
        if self.u_max is not None:
            u = np.clip(u, -self.u_max, self.u_max)
        return u, FixedPointNGRCState(taps, state.overflows + counter.count)

    def step(self, state: FixedPointNGRCState, t: float, y: ArrayLike,
             reference: Reference) -> tuple[np.ndarray, FixedPointNGRCState]:
        """One control evaluation at ``t``: the protocol step (``r`` read at ``t`` and ``t + dt``).

        Parameters
        ----------
        state : FixedPointNGRCState
        t : float
        y : array_like, shape (m,)
        reference : callable
            ``r(t)``.

        Returns
        -------
        v : ndarray, shape (l,)
        state : FixedPointNGRCState
        """
        r = np.asarray(reference(np.array([t, t + self.dt])), float)
        u, new = self.step_words(state, y, r[1], r[0])
        return self.out_fmt.to_float(u), new

    def products(self) -> dict:
        """Multiplications per evaluation: ``scale`` (3m), ``monomials``, ``law`` (dense l x n)."""
        return {"scale": 3 * self.n_outputs, "monomials": len(self.exponents),
                "law": int(self.G.size), "law_nonzero": int(np.count_nonzero(self.G))}

    def accumulator_bits(self) -> int:
        """Width with sign of the exact law accumulator for inputs in the state range."""
        x_max = 1 << (self.state_fmt.word_bits - 1)
        bound = max(int(sum(abs(int(g)) for g in row)) for row in self.G) * x_max
        return int(bound).bit_length() + 1

