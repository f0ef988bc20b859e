"""Seed-aware intervals for the findings: the scans and the seeds both count.

A row's accuracy is a mean over its seeds (training runs) of a mean over the evaluation scans, so
it moves for two reasons: which seeds were trained, and which scans were drawn. Resampling only
the scans (what the findings did before) treats the seeds as fixed and misses the first; with
more scans such an interval shrinks while the seed noise stays. A bootstrap of the seeds does not
serve either: with the two seeds a quick row has, resampling them gives three outcomes, and its
interval covers a true difference about 70 % of the time instead of 95 %.

So the interval of a claim's statistic ``d = f(accuracies)`` is a t-interval on the delta method's
variance, split the way the data is crossed (every row is scored on the same scans, each row's
seeds are trained independently of the other rows'):

- **seed part**: for each *group* (the runs of one trained model family: one Table 1 row; all crop
  ratios of one model, which evaluate the same checkpoints; a predicted histogram with the net
  whose labels it reads), the variance over its seeds of the gradient-weighted sum of its columns'
  per-seed accuracies, divided by the number of seeds. It contains each seed's own scan-by-scan
  luck too (which scans a model happens to get wrong), so that part is not counted again below.
- **scan part**: ``g' C g / N``, where ``C`` holds the covariances over scans of the columns'
  per-scan correctness *between different seeds* (or between independent groups): the difficulty
  of the drawn scans that all seeds share. A column with one seed has no second seed to pair with;
  its own covariance is then taken same-seed, which counts its scan-by-scan luck twice (wider, not
  narrower).
- **pooled seed variance**: each group's per-seed variance (per unit of gradient weight) is pooled
  over the claim's groups, weighted by their degrees of freedom (S - 1 for S seeds), and the pool
  serves every group, one with a single seed too. This assumes that the rows of one claim vary
  about as much from seed to seed; it is what makes two seeds a row usable: an interval on one row's
  own two seeds has one degree of freedom (a t quantile of 12.7), and Welch's intervals on two
  such rows cover a true difference about 97 % of the time instead of 95. With the pool the
  interval is exact for normal seed effects of a common size (a t interval).
- **rooms, not scans**: the re-scans of one room share its luck (the same furniture, seen twice),
  so every variance over scans is taken over rooms (a cluster-robust variance: the sums within a
  room vary from room to room; ``_over_scans``), the room of ``sceneXXXX_YY`` being ``sceneXXXX``.
  With one scan a room it is the plain variance over scans.
- **degrees of freedom**: Welch-Satterthwaite over the two parts (the pool's, and R - 1 for the
  R rooms).
- **no group with two seeds** (the by-scan protocol's one seed): the ``fallback`` pool, the same
  claim's under the room-disjoint protocol (the same rows and recipes, with their seeds), with its
  degrees of freedom; without one the interval is undefined (NaN: the verdict says so).

The gradient of ``f`` is taken by forward differences at the estimate (the claims' statistics are
differences, means, maxima and absolute values: linear between kinks; ``_gradient``). tests/benchmark/report/
test_uncertainty.py checks the coverage by simulation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

LEVEL = 0.95
STEP = 1e-3  # percentage points, for the forward differences


@dataclass
class Interval:
    estimate: float
    low: float
    high: float
    se_seed: float = np.nan  # the seed part's standard error (pp)
    se_scan: float = np.nan  # the scan part's
    dof: float = np.nan
    seed_unit: float = np.nan  # the pooled per-seed variance per unit weight (pp²): a fallback elsewhere
    seed_dof: float = np.nan


def align(columns: dict[str, pd.DataFrame]) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """(column -> (scans, seeds) array of 0/1 correctness on the scans every column has, each
    scan's room as an integer label or None: every scan its own). Arrays of that shape, rows the
    same scans, pass as they are."""
    if all(isinstance(v, np.ndarray) for v in columns.values()):
        return {k: v.astype(float, copy=False) for k, v in columns.items()}, None
    frames = list(columns.values())
    if all(df.index.equals(frames[0].index) for df in frames) and not any(df.isna().to_numpy().any() for df in frames):
        common = frames[0].index  # the usual case
    else:
        common = None
        for df in columns.values():
            idx = df.dropna().index
            common = idx if common is None else common.intersection(idx)
    x = {k: df.loc[common, sorted(df.columns)].to_numpy(dtype=float) for k, df in columns.items()}
    return x, rooms_of(common)


def rooms_of(scene_ids) -> np.ndarray | None:
    """Each scan's room (``sceneXXXX`` of ``sceneXXXX_YY``) as an integer label; None when the
    ids are not ScanNet's (every scan its own room)."""
    ids = pd.Index(scene_ids).astype(str)
    if not ids.str.fullmatch(r"scene\d{4}_\d{2}").all():
        return None
    return pd.factorize(ids.str.slice(0, 9))[0]


def _over_scans(v: np.ndarray, rooms: np.ndarray | None) -> float:
    """The variance over scans of ``v`` (scans,) with the re-scans of a room as one draw: R / (R - 1)
    times the sum over rooms of the squared within-room sums of deviations, over N scans. One scan
    a room: the plain variance (ddof 1)."""
    if rooms is None:
        return float(np.var(v, ddof=1))
    d = v - v.mean()
    sums = np.bincount(rooms, weights=d)
    r = len(sums)
    return float(r / max(r - 1, 1) * np.sum(sums ** 2) / len(v))


def _gradient(stat, point: dict[str, float]) -> dict[str, float]:
    """Forward differences: exact where ``stat`` is linear; at the kink of an absolute value or a
    tied maximum they give each column the full slope (a central difference would give |x| at 0 a
    slope of 0, and so no uncertainty at all), which widens the interval there."""
    base, g = stat(point), {}
    for k in point:
        up = dict(point)
        up[k] += STEP
        g[k] = (stat(up) - base) / STEP
    return g


def _scan_part(x: dict[str, np.ndarray], g: dict[str, float], groups: dict[str, str],
               rooms: np.ndarray | None = None) -> float:
    """``g' C g`` (module docstring), from per-scan sums instead of every pair of columns: the
    variance over scans (over rooms: ``_over_scans``) of the gradient-weighted seed means, with each
    group's same-seed covariances replaced by its covariances between different seeds."""
    z = sum(g[k] * 100 * x[k].mean(1) for k in x if g[k] != 0)
    if np.isscalar(z) or len(z) < 2:
        return 0.0

    def var(v):
        return _over_scans(v, rooms)

    total = var(z)
    for grp in dict.fromkeys(groups[k] for k in x):
        cols = [k for k in x if groups[k] == grp and g[k] != 0]
        if not cols:
            continue
        seeds = min(x[k].shape[1] for k in cols)
        y = sum(g[k] * 100 * x[k][:, :seeds] for k in cols)  # scans x seeds
        within = var(y.mean(1))  # what ``total`` holds of this group
        if seeds >= 2:  # a variance is a quadratic form: the same identity holds over rooms
            cross = (var(y.sum(1)) - sum(var(y[:, s]) for s in range(seeds))) / (seeds * (seeds - 1))
        else:  # one seed: only its same-seed covariance exists (counts its scan luck twice)
            cross = within
        total += cross - within
    return max(total, 0.0)


def interval(columns: dict[str, pd.DataFrame | np.ndarray], stat, groups: dict[str, str] | None = None,
             fallback: tuple[float, float] | None = None, level: float = LEVEL, pool_dof: str = "sum") -> Interval:
    """The seed-aware interval of ``stat`` (a function of {column: accuracy in %}).

    ``columns``: column -> DataFrame (index: scan id, one 0/1 column per seed, the seeds' labels
    shared within a group); ``groups``: column -> its group (default: each column its own);
    ``fallback``: (per-seed variance per unit weight in pp², its degrees of freedom) when no group
    has two seeds (``Interval.seed_unit`` and ``seed_dof`` of the same claim on another protocol).
    ``pool_dof``: the pooled seed variance's degrees of freedom, ``sum`` (the groups' S - 1 added:
    exact where the groups' seeds vary alike) or ``satterthwaite`` (the pool as a weighted sum of
    the groups' own variances, Satterthwaite's effective degrees of freedom: fewer where one
    group's seeds vary far more than another's, so the interval widens instead of under-covering).
    """
    from scipy import stats as st

    x, rooms = align(columns)
    groups = groups or {k: k for k in x}
    n = len(next(iter(x.values())))
    draws = n if rooms is None else int(rooms.max()) + 1  # independent draws: scans, or their rooms
    point = {k: 100 * float(v.mean()) for k, v in x.items()}
    est = float(stat(point))
    g = _gradient(stat, point)
    keys = list(x)
    v_scan = _scan_part(x, g, groups, rooms) / n
    # seed part: each group's seed variance per unit weight, pooled over the claim's groups
    units, dofs, loads, own = [], [], [], []
    for grp in dict.fromkeys(groups[k] for k in keys):
        cols = [k for k in keys if groups[k] == grp and g[k] != 0]
        if not cols:
            continue
        seeds = min(x[k].shape[1] for k in cols)
        weight2 = sum(g[k] ** 2 for k in cols)
        loads.append(weight2 / seeds)
        if seeds >= 2:
            per_seed = sum(g[k] * 100 * x[k][:, :seeds].mean(0) for k in cols)  # (seeds,)
            units.append(float(np.var(per_seed, ddof=1)) / weight2)
            dofs.append(seeds - 1.0)
            own.append(units[-1] * loads[-1])  # this group's own estimate of its share of the seed part
    if dofs:
        unit, dof_seed = float(np.dot(dofs, units) / np.sum(dofs)), float(np.sum(dofs))
        if pool_dof == "satterthwaite" and sum(own) > 0:
            dof_seed = float(sum(own) ** 2 / sum(o ** 2 / d for o, d in zip(own, dofs)))
    elif fallback is not None:
        unit, dof_seed = fallback
    else:
        unit, dof_seed = np.nan, np.nan
    v_seed = unit * float(sum(loads))
    total = v_seed + v_scan
    if not np.isfinite(total):
        return Interval(est, np.nan, np.nan, np.nan, float(np.sqrt(v_scan)), np.nan, unit, dof_seed)
    if total <= 0:
        return Interval(est, est, est, 0.0, 0.0, np.inf)
    denom = v_scan ** 2 / max(draws - 1, 1) + (v_seed ** 2 / dof_seed if v_seed > 0 else 0.0)
    dof = total ** 2 / denom if denom > 0 else np.inf
    half = float(st.t.ppf((1 + level) / 2, dof)) * np.sqrt(total)
    return Interval(est, est - half, est + half, float(np.sqrt(v_seed)), float(np.sqrt(v_scan)), float(dof),
                    unit, dof_seed)


def scans_only(columns: dict[str, pd.DataFrame], stat, level: float = LEVEL) -> Interval:
    """The interval the findings had before: the scans' part alone, with the seeds held fixed
    (normal quantile). For comparison in tests and reports only."""
    from scipy import stats as st

    x, _ = align(columns)
    n = len(next(iter(x.values())))
    point = {k: 100 * float(v.mean()) for k, v in x.items()}
    est = float(stat(point))
    g = _gradient(stat, point)
    z = sum(g[k] * 100 * x[k].mean(1) for k in x)  # per scan
    se = float(np.std(z, ddof=1) / np.sqrt(n))
    half = float(st.norm.ppf((1 + level) / 2)) * se
    return Interval(est, est - half, est + half, 0.0, se, np.inf)
