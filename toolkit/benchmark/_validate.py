"""The auto rule against the paper's hand values: the presets' protocol, both ways.

For each preset and seed the experiment runs as it is (``toolkit.experiments``), and
again with the data-derived ``c, delta, lambda, sigma, p`` and step ``h`` of
:func:`toolkit.rc.auto_hyperparameters` in place of the hand values; the architecture
(``N, rho, k, b_mean, b_max, beta, layers, c_growth``) and the protocol (free run,
``T_init``, ``T_train``, control phases, windows) stay the preset's, so the two runs
differ only in what the rule derives.

The criterion (issue 14: "within 3x of the presets' errors, seeds 0-7") is measured two
ways: **per seed**, ``auto_error <= WITHIN * preset_error`` (one-sided: the rule may do
better; a seed where the rule's loop diverges fails, one where only the preset's
diverges passes; :func:`within`), and **over the seeds**, the geometric means of the
eight errors (:func:`geometric_mean`). The two differ where a preset's error is a draw
spread over decades from seed to seed (Mackey-Glass's static offset: the table and the
reasons are in :mod:`toolkit.rc`'s rule, ``toolkit/rc/_auto.py``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable, Sequence

import numpy as np

if TYPE_CHECKING:
    from ..experiments import Experiment

#: what the rule derives and the validation swaps in
DERIVED = ("c", "delta", "lambda", "sigma", "p")
#: the presets of the paper's plants the rule is checked on
VALIDATION_PRESETS = ("lorenz-deep", "lorenz-uss", "mg-uss", "circuit-switch")
#: the rule's error may be at most this multiple of the preset's, per seed
WITHIN = 3.0


@dataclass(frozen=True)
class AutoValidationRow:
    """One (preset, seed): the final control error with the hand and the derived values.

    Attributes
    ----------
    preset : str
    seed : int
    preset_error, auto_error : float or None
        Last layer's control error (``None`` after a divergence).
    ratio : float or None
        ``auto_error / preset_error``.
    auto : dict
        The derived values used (``DERIVED`` and ``h``).
    preset_seconds, auto_seconds : float
    """

    preset: str
    seed: int
    preset_error: float | None
    auto_error: float | None
    ratio: float | None
    auto: dict
    preset_seconds: float
    auto_seconds: float


def auto_overrides(preset: str | Experiment, *, extra: dict | None = None) -> tuple[dict, float]:
    """``(overrides, h)``: the rule's values for the experiment's plant, as ``--set`` overrides.

    Parameters
    ----------
    preset : str or Experiment
        An experiment of :data:`toolkit.experiments.EXPERIMENTS` (or the experiment itself).
    extra : dict, optional
        Further overrides (studies of the rule's constants).
    """
    from ..experiments import get_experiment
    from ..rc import auto_hyperparameters

    exp = get_experiment(preset)
    plant = exp.build_plant()
    hp = auto_hyperparameters(plant, layers=int(exp.design["layers"]))
    over = {k: hp[k] for k in DERIVED}
    over.update(extra or {})
    return over, hp["h"]


def final_error(preset: str, *, seed: int, overrides: dict | None = None, h: float | None = None) -> float | None:
    """The experiment's protocol with ``overrides`` (and step ``h``); the last layer's control error.

    Parameters
    ----------
    preset : str
    seed : int
    overrides : dict, optional
    h : float, optional
        Integration step of the plant (default the experiment's).
    """
    from ..experiments import fit_controller, get_experiment

    exp = get_experiment(preset)
    plant = exp.build_plant()
    if h is not None and h != plant.h:
        plant = plant.replace(h=h)
    ctrl, _, _ = fit_controller(exp, seed=seed, overrides=overrides or {}, plant=plant)
    if ctrl.status_ != "ok" or not ctrl.report_:
        return None
    err = ctrl.report_[-1]["control_error"]
    return float(err) if err is not None and math.isfinite(err) else None


def validate_auto(presets: Sequence[str] = VALIDATION_PRESETS, seeds: Iterable[int] = range(8), *,
                  extra: dict | None = None,
                  on_row: Callable[[AutoValidationRow], None] | None = None) -> list[AutoValidationRow]:
    """Run every preset and seed with the hand values and with the rule's.

    Parameters
    ----------
    presets : sequence of str
    seeds : iterable of int
    extra : dict, optional
        Overrides added to the rule's (to study its constants).
    on_row : callable, optional
        ``on_row(row)`` after each (preset, seed).

    Returns
    -------
    list of AutoValidationRow
    """
    rows = []
    for preset in presets:
        over, h = auto_overrides(preset, extra=extra)
        for seed in seeds:
            tic = time.perf_counter()
            ref = final_error(preset, seed=seed)
            mid = time.perf_counter()
            auto = final_error(preset, seed=seed, overrides=over, h=h)
            toc = time.perf_counter()
            ratio = auto / ref if (auto is not None and ref) else None
            row = AutoValidationRow(preset=preset, seed=int(seed), preset_error=ref, auto_error=auto,
                                    ratio=ratio, auto={**over, "h": h}, preset_seconds=mid - tic,
                                    auto_seconds=toc - mid)
            rows.append(row)
            if on_row is not None:
                on_row(row)
    return rows


def geometric_mean(values: Iterable[float | None]) -> float | None:
    """Geometric mean of the positive finite values (``None`` if there are none).

    Parameters
    ----------
    values : iterable of float or None
    """
    vals = [v for v in values if v is not None and v > 0 and math.isfinite(v)]
    return float(np.exp(np.mean(np.log(vals)))) if vals else None


def within(row: AutoValidationRow, factor: float = WITHIN) -> bool:
    """The per-seed criterion: the rule's error at most ``factor`` times the preset's.

    Parameters
    ----------
    row : AutoValidationRow
    factor : float

    Returns
    -------
    bool
        ``False`` when the rule's loop diverged; ``True`` when only the preset's did.
    """
    if row.auto_error is None:
        return False
    if row.preset_error is None:
        return True
    return row.auto_error <= factor * row.preset_error
