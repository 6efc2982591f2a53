"""The band-limited random exploration input ``v_train`` (paper Sec. IV-A)."""

from __future__ import annotations

import numpy as np

from .._errors import check


def exploration_signal(n: int, dt: float, lam: float, p: float, n_inputs: int, rng) -> np.ndarray:
    """Uniform noise, low-passed in the Fourier domain and scaled to ``[-p, p]``.

    The cut-off frequency is ``1 / lambda`` in cycles per time unit: every Fourier
    component above it is dropped, and so is the mean (the DC bin), so the input is
    an unbiased perturbation. Each component is then scaled so that ``max |v| = p``.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample spacing.
    lam : float
        ``lambda``, the shortest time scale kept; must exceed ``2 dt`` (Nyquist).
    p : float
        Amplitude, ``>= 0``.
    n_inputs : int
        ``l``, one independent signal per input.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n, n_inputs)
    """
    check(lam > 0, f"lambda = {lam!r}: must be > 0")
    check(p >= 0, f"p = {p!r}: must be >= 0")
    check(lam >= 2 * dt, f"lambda = {lam!r}: must be at least twice the sample spacing {dt:g}")
    noise = rng.uniform(-1.0, 1.0, (n, n_inputs))
    spec = np.fft.rfft(noise, axis=0)
    freqs = np.fft.rfftfreq(n, d=dt)
    spec[freqs > 1.0 / lam] = 0.0
    spec[0] = 0.0
    sig = np.fft.irfft(spec, n=n, axis=0)
    peak = np.max(np.abs(sig), axis=0)
    peak[peak == 0] = 1.0
    return sig * (p / peak)
