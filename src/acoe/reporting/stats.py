"""Robust statistics as pure functions over arrays (rliable's definitions).

* `iqm(x)`: interquartile mean — the mean of `x` with ⌊n/4⌋ values cut from each end
  (scipy's ``trim_mean(x, 0.25)``).
* `stratified_bootstrap_ci(strata)`: percentile CI of a statistic when each stratum (a
  training seed's episodes) is resampled with replacement on its own, keeping its size.
* `probability_of_improvement(x, y)`: P(X > Y) + ½·P(X = Y) over all pairs (the
  Mann–Whitney U statistic divided by |x|·|y|).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def iqm(x: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of a 1-D sample ``[n]``."""
    a = np.sort(np.asarray(x, dtype=np.float64).ravel())
    if a.size == 0:
        raise ValueError("iqm of an empty sample")
    cut = int(0.25 * a.size)
    return float(a[cut:a.size - cut].mean())


def stratified_bootstrap_ci(strata: Sequence[Sequence[float]], stat: Callable[[np.ndarray], float] = iqm,
                            reps: int = 2000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """(low, high) percentile interval of `stat` over `reps` stratified resamples.

    `strata` is a list of 1-D samples (e.g. ``[seeds][episodes]`` returns); every resample
    draws len(s) values with replacement from each stratum s and applies `stat` to their union.
    All resamples are drawn at once: ``[reps, n]`` index arrays, no loop over strata members.
    """
    rng = np.random.default_rng(seed)
    parts = [np.asarray(s, dtype=np.float64).ravel() for s in strata if len(s)]
    if not parts:
        raise ValueError("bootstrap of an empty sample")
    draws = np.concatenate([p[rng.integers(0, p.size, size=(reps, p.size))] for p in parts], axis=1)
    if stat is iqm:
        draws.sort(axis=1)
        cut = int(0.25 * draws.shape[1])
        values = draws[:, cut:draws.shape[1] - cut].mean(axis=1)
    else:
        values = np.array([stat(row) for row in draws])
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """P(X > Y) + ½·P(X = Y) for independent draws X from `x` and Y from `y`."""
    a = np.asarray(x, dtype=np.float64).ravel()[:, None]
    b = np.asarray(y, dtype=np.float64).ravel()[None, :]
    if a.size == 0 or b.size == 0:
        raise ValueError("probability of improvement needs two non-empty samples")
    return float(((a > b).sum() + 0.5 * (a == b).sum()) / (a.size * b.size))
