"""Robust statistics as pure functions over arrays, with the training run as the unit
(rliable's definitions).

A *run score* is the mean return of one training run's evaluation episodes. A *task* is an env
(or any group whose runs are resampled together). Scores are laid out as rliable lays them out:
``[runs, tasks]``, or one 1-D ``[runs]`` sample for a single task.

* `iqm(x)`: interquartile mean — the mean of the flattened `x` with ⌊n/4⌋ values cut from each
  end (scipy's ``trim_mean(x, 0.25)``); over a ``[runs, tasks]`` matrix that is rliable's
  aggregate IQM over all runs × tasks.
* `stratified_bootstrap_ci(strata)`: percentile CI of a statistic when each stratum (a task's
  run scores) is resampled with replacement on its own, keeping its size, and the statistic is
  applied to the union of the resampled strata.
* `probability_of_improvement(x, y)`: per task P(X > Y) + ½·P(X = Y) over all pairs of run
  scores (the Mann–Whitney U statistic divided by |x|·|y|), averaged over tasks.
* `eval_noise_ci(episodes)`: the interval of the IQM of run scores when only each run's
  *episodes* are resampled — evaluation noise, not the variation between training runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

MIN_RUNS = 3  # fewer runs per method than this: an IQM only, no CI and no P(improvement)


def iqm(x: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of a sample (``[n]``, or ``[runs, tasks]`` flattened; NaN dropped)."""
    a = np.asarray(x, dtype=np.float64).ravel()
    a = np.sort(a[~np.isnan(a)])
    if a.size == 0:
        raise ValueError("iqm of an empty sample")
    cut = int(0.25 * a.size)
    return float(a[cut : a.size - cut].mean())


def _iqm_rows(draws: np.ndarray) -> np.ndarray:
    """IQM of every row of ``[reps, n]`` → ``[reps]`` (sorts `draws` in place)."""
    draws.sort(axis=1)
    cut = int(0.25 * draws.shape[1])
    return draws[:, cut : draws.shape[1] - cut].mean(axis=1)


def _interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def _strata(scores) -> list[np.ndarray]:
    """A ``[runs, tasks]`` matrix → one 1-D stratum per task (column); a list of samples → as is.
    NaN (a run without results) and empty strata are dropped."""
    if isinstance(scores, np.ndarray) and scores.ndim == 2:
        cols = [scores[:, j] for j in range(scores.shape[1])]
    else:
        cols = [np.asarray(s, dtype=np.float64).ravel() for s in scores]
    cols = [np.asarray(c, dtype=np.float64) for c in cols]
    return [c[~np.isnan(c)] for c in cols if np.count_nonzero(~np.isnan(c))]


def stratified_bootstrap_ci(
    strata, stat: Callable[[np.ndarray], float] = iqm, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """(low, high) percentile interval of `stat` over `reps` stratified resamples.

    `strata`: a ``[runs, tasks]`` array of run scores (each column a stratum), or a list of 1-D
    samples, one per task. Every resample draws len(s) values with replacement from each stratum
    s, independently (strata in order, each an ``rng.integers(0, len(s), (reps, len(s)))`` draw
    from ``default_rng(seed)``), and applies `stat` to their union. No loop over members.
    """
    rng = np.random.default_rng(seed)
    parts = _strata(strata)
    if not parts:
        raise ValueError("bootstrap of an empty sample")
    draws = np.concatenate([p[rng.integers(0, p.size, size=(reps, p.size))] for p in parts], axis=1)
    values = _iqm_rows(draws) if stat is iqm else np.array([stat(row) for row in draws])
    return _interval(values, confidence)


def probability_of_improvement(x, y) -> float:
    """P(X > Y) + ½·P(X = Y) for a run X of one method and a run Y of another, averaged over tasks.

    `x`: run scores ``[runs_x]`` (one task) or ``[runs_x, tasks]``; `y` likewise with the same
    tasks. Per task: the Mann–Whitney U statistic of the two samples over runs_x·runs_y (NaN
    dropped); the result is the mean over tasks.
    """
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    a = a[:, None] if a.ndim == 1 else a
    b = b[:, None] if b.ndim == 1 else b
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(
            f"probability of improvement needs [runs, tasks] samples over the same tasks, "
            f"got shapes {np.shape(x)} and {np.shape(y)}"
        )
    per_task = []
    for j in range(a.shape[1]):
        xa, yb = a[:, j][~np.isnan(a[:, j])], b[:, j][~np.isnan(b[:, j])]
        if xa.size == 0 or yb.size == 0:
            raise ValueError("probability of improvement needs two non-empty samples per task")
        gt = (xa[:, None] > yb[None, :]).sum()
        eq = (xa[:, None] == yb[None, :]).sum()
        per_task.append((gt + 0.5 * eq) / (xa.size * yb.size))
    return float(np.mean(per_task))


def eval_noise_ci(
    episodes: Sequence[Sequence[float] | np.ndarray], reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """(low, high) percentile interval of the IQM of run scores when each run's episode returns
    (``[runs][episodes]``) are resampled with replacement and the runs themselves are kept.

    It measures evaluation noise only (how much more episodes could move the number), not the
    variation between training runs, and says nothing about a difference between methods.
    """
    rng = np.random.default_rng(seed)
    runs = [np.asarray(r, dtype=np.float64).ravel() for r in episodes if len(r)]
    if not runs:
        raise ValueError("bootstrap of an empty sample")
    means = np.stack([r[rng.integers(0, r.size, size=(reps, r.size))].mean(axis=1) for r in runs], axis=1)
    return _interval(_iqm_rows(means), confidence)
