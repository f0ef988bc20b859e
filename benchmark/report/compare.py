"""Any two rows of Table 1 against each other: the difference with its seed-aware interval, the
probability that a run of one beats a run of the other, a verdict, and the smallest difference
these seeds and scans can detect.

For a pair (a, b) of rows, on one protocol's scans (the held-out test rooms, or the by-scan
split's validation):

- ``d``: acc(a) - acc(b) in pp, each the mean over its seeds.
- ``ci_low``, ``ci_high``: the findings' 95 % interval of ``d`` (benchmark/report/uncertainty.py:
  the seeds' part pooled over the two rows, the scans' part clustered by room, a t quantile with
  Welch-Satterthwaite degrees of freedom), with the pool's own degrees of freedom by Satterthwaite
  too (:data:`POOL_DOF`): wider than the findings' where a row has two seeds, calibrated where
  the two rows' seeds vary unalike. Under the by-scan protocol's one seed the seeds' part is
  the same pair's on the room-disjoint split.
- ``verdict``: ``a better`` where the interval lies above 0, ``b better`` where it lies below,
  else ``no detectable difference``: a two-sided test at 5 %.
- ``p_better``: P(a run of a scores above a run of b on a new draw of test rooms), with the
  difference of two single runs taken as normal: its mean ``d``, its variance one seed's variance
  of each row plus the rooms' shared part, ``Phi(d / sd_run)``. ``p_low``, ``p_high``: the same
  at the interval's ends (Bouthillier et al., MLSys 2021: decide only where ``p_low`` clears 0.5).
- ``mdd``: the smallest true difference that a comparison with these seeds and scans detects
  with 80 % power: the noncentral t's noncentrality at the interval's degrees of freedom, times
  its standard error.
- ``seeds_needed``: where no difference is detected, the seeds a row that would bring ``mdd``
  below ``|d|`` (normal quantiles; the scans' part does not shrink with seeds, so a difference
  inside what the test scans alone can resolve gets none: empty).

tests/benchmark/report/test_compare.py checks the false-positive rate, the coverage and the mdd
by simulation.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.report.uncertainty import LEVEL, interval

POWER = 0.80
# Two rows of one pair need not vary alike from seed to seed (Table 1's seed spreads differ by 40x):
# the pooled seed variance gets Satterthwaite's degrees of freedom, not the sum of the rows' (the
# findings' rule, exact only for alike rows: with two seeds a row and one row's seed variance 16x
# the other's it called 8 % of null pairs different, tests/benchmark/report/test_compare.py).
POOL_DOF = "satterthwaite"
COLOUR_LIMIT = 20.0  # pp: compare.png's colour scale ends there (the cells beyond take its end colours)
MAX_SEEDS = 100  # seeds_needed above this reads as "more than 100"
VERDICTS = ("a better", "b better", "no detectable difference")
COLUMNS = ["protocol", "a", "b", "acc_a", "acc_b", "seeds_a", "seeds_b", "d", "ci_low", "ci_high", "p_better",
           "p_low", "p_high", "verdict", "mdd", "seeds_needed"]


def _groups(a: str, b: str) -> dict[str, str]:
    """The predicted class histogram reads the multi-task net's labels: the same trained model."""
    def g(r):
        return "multitask_color" if r == "class_hist_pred" else r
    return {a: g(a), b: g(b)}


def compare_pair(a: str, b: str, cols: dict[str, pd.DataFrame], fallback: tuple[float, float] | None = None,
                 level: float = LEVEL) -> dict:
    """One pair's line (module docstring). ``cols``: row -> scan x seed correctness (0/1) as
    benchmark.report.findings.by_seed gives it; ``fallback``: the seeds' pooled variance per unit
    weight and its degrees of freedom, where neither row has two seeds."""
    from scipy import stats as st

    iv = interval({a: cols[a], b: cols[b]}, lambda x: x[a] - x[b], _groups(a, b), fallback=fallback, level=level,
                  pool_dof=POOL_DOF)
    line = {"a": a, "b": b, "acc_a": 100 * float(np.nanmean(cols[a].to_numpy())),
            "acc_b": 100 * float(np.nanmean(cols[b].to_numpy())), "seeds_a": cols[a].shape[1],
            "seeds_b": cols[b].shape[1], "d": iv.estimate, "ci_low": iv.low, "ci_high": iv.high}
    if not np.isfinite(iv.low):
        return {**line, "p_better": np.nan, "p_low": np.nan, "p_high": np.nan, "verdict": "no detectable difference",
                "mdd": np.nan, "seeds_needed": np.nan}
    line["verdict"] = VERDICTS[0] if iv.low > 0 else VERDICTS[1] if iv.high < 0 else VERDICTS[2]
    same_model = len(set(_groups(a, b).values())) == 1
    unit = 0.0 if not np.isfinite(iv.seed_unit) else iv.seed_unit
    # one run of each: one seed's variance a row (none where both read one trained model) + the rooms' part
    sd_run = math.sqrt((0.0 if same_model else 2 * unit) + iv.se_scan ** 2)
    if sd_run > 0:
        line["p_better"], line["p_low"], line["p_high"] = (float(st.norm.cdf(v / sd_run)) for v in (iv.estimate, iv.low, iv.high))
    else:
        line["p_better"] = line["p_low"] = line["p_high"] = float(iv.estimate > 0) if iv.estimate != 0 else 0.5
    se = math.sqrt(iv.se_seed ** 2 + iv.se_scan ** 2)
    dof = iv.dof if np.isfinite(iv.dof) else 1e9
    line["mdd"] = mdd(se, dof, level)
    line["seeds_needed"] = seeds_needed(abs(iv.estimate), unit, iv.se_scan, same_model, level) \
        if line["verdict"] == VERDICTS[2] else np.nan
    return line


def mdd(se: float, dof: float, level: float = LEVEL, power: float = POWER) -> float:
    """The true difference that a two-sided t test at ``1 - level`` with this standard error and
    degrees of freedom detects with probability ``power``: the noncentral t's noncentrality
    times ``se`` (at a few degrees of freedom the normal rule ``(t + t) * se`` falls short of 80 %)."""
    from scipy import optimize
    from scipy import stats as st

    if not se > 0:
        return 0.0
    if not dof < 1000:  # the normal limit (scipy's noncentral t is undefined far out)
        return float(st.norm.ppf((1 + level) / 2) + st.norm.ppf(power)) * se
    crit = float(st.t.ppf((1 + level) / 2, dof))

    def miss(ncp: float) -> float:  # power at noncentrality ncp, minus the target
        wrong_side = float(np.nan_to_num(st.nct.cdf(-crit, dof, ncp)))  # scipy's far tail is NaN, and 0
        return float(st.nct.sf(crit, dof, ncp)) + wrong_side - power

    hi = crit + 4.0
    while miss(hi) < 0:
        hi *= 2
    return float(optimize.brentq(miss, 0.0, hi, xtol=1e-6)) * se


def seeds_needed(d: float, unit: float, se_scan: float, same_model: bool = False, level: float = LEVEL) -> float:
    """The fewest seeds a row at which ``mdd`` falls below ``d`` (normal quantiles), NaN where no
    number of seeds does (the scans' part alone is too wide) and ``inf`` above :data:`MAX_SEEDS`."""
    from scipy import stats as st

    z = float(st.norm.ppf((1 + level) / 2) + st.norm.ppf(POWER))
    if d <= 0 or z * se_scan >= d or same_model:
        return np.nan
    # z * sqrt(2 unit / S + se_scan^2) < d  <=>  S > 2 unit / ((d / z)^2 - se_scan^2)
    need = 2 * unit / ((d / z) ** 2 - se_scan ** 2)
    s = max(2, math.floor(need) + 1)
    return float(s) if s <= MAX_SEEDS else math.inf


def compare_frame(runs: dict[str, list], protocol: str, order: list[str] | None = None,
                  fallbacks: dict[tuple[str, str], tuple[float, float]] | None = None) -> pd.DataFrame:
    """Every unordered pair of the rows with finished runs (``runs``: row -> Scored runs, as
    benchmark.report.findings.table1_runs reads them), in ``order`` (default: the runs' order)."""
    from benchmark.report.findings import by_seed

    rows = [r for r in (order or list(runs)) if runs.get(r)]
    cols = {r: by_seed(runs[r]) for r in rows}
    lines = [{"protocol": protocol, **compare_pair(a, b, cols, (fallbacks or {}).get((a, b)))}
             for a, b in itertools.combinations(rows, 2)]
    return pd.DataFrame(lines, columns=COLUMNS)


def seed_pools(runs: dict[str, list], order: list[str] | None = None) -> dict[tuple[str, str], tuple[float, float]]:
    """Each pair's pooled seed variance on these runs: the by-scan protocol's fallback (one seed)."""
    from benchmark.report.findings import by_seed

    rows = [r for r in (order or list(runs)) if runs.get(r)]
    cols = {r: by_seed(runs[r]) for r in rows}
    out = {}
    for a, b in itertools.combinations(rows, 2):
        iv = interval({a: cols[a], b: cols[b]}, lambda x, a=a, b=b: x[a] - x[b], _groups(a, b), pool_dof=POOL_DOF)
        if np.isfinite(iv.seed_unit):
            out[(a, b)] = (iv.seed_unit, iv.seed_dof)
    return out


def pair(df: pd.DataFrame, a: str, b: str, protocol: str) -> dict | None:
    """The line of (a, b) in a compare frame, turned round where the frame holds (b, a)."""
    hit = df[(df["protocol"] == protocol) & (df["a"] == a) & (df["b"] == b)]
    if len(hit):
        return hit.iloc[0].to_dict()
    hit = df[(df["protocol"] == protocol) & (df["a"] == b) & (df["b"] == a)]
    if not len(hit):
        return None
    r = hit.iloc[0].to_dict()
    flip = {"a": a, "b": b, "acc_a": r["acc_b"], "acc_b": r["acc_a"], "seeds_a": r["seeds_b"], "seeds_b": r["seeds_a"],
            "d": -r["d"], "ci_low": -r["ci_high"], "ci_high": -r["ci_low"], "p_better": 1 - r["p_better"],
            "p_low": 1 - r["p_high"], "p_high": 1 - r["p_low"],
            "verdict": {"a better": "b better", "b better": "a better"}.get(r["verdict"], r["verdict"])}
    return {**r, **flip}


def describe(line: dict, protocol: str) -> str:
    """The pair in words, as ``scenebench compare`` prints it."""
    a, b = line["a"], line["b"]
    where = "the held-out test rooms" if protocol == "rooms" else "the by-scan split's validation (the paper's protocol)"
    head = (f"{a} ({line['acc_a']:.1f} %, {line['seeds_a']} seed{'s' * (line['seeds_a'] != 1)}) vs "
            f"{b} ({line['acc_b']:.1f} %, {line['seeds_b']} seed{'s' * (line['seeds_b'] != 1)}) on {where}")
    if not np.isfinite(line["ci_low"]):
        return head + f"\nd = {line['d']:+.1f} pp; no interval: neither row has two seeds, and no other protocol's pool"
    text = [head,
            f"d = {line['d']:+.1f} pp, {int(LEVEL * 100)} % interval [{line['ci_low']:+.1f}, {line['ci_high']:+.1f}]",
            (f"P({a} > {b}) on a new draw of rooms, one run each: {line['p_better']:.2f} "
             f"[{line['p_low']:.2f}, {line['p_high']:.2f}]"),
            f"verdict: {line['verdict']}; smallest detectable difference (80 % power): {line['mdd']:.1f} pp"]
    if line["verdict"] == "no detectable difference":
        need = line["seeds_needed"]
        if math.isnan(need):
            text.append("no number of seeds would detect a difference this small: the test scans alone cannot "
                        "resolve it")
        elif need == math.inf:
            text.append(f"more than {MAX_SEEDS} seeds a row would be needed to detect |d| = {abs(line['d']):.1f} pp")
        else:
            text.append(f"{int(need)} seeds a row would bring the smallest detectable difference below "
                        f"|d| = {abs(line['d']):.1f} pp")
    return "\n".join(text)


def write_compare(df: pd.DataFrame, out_dir: Path, profile: str) -> list[Path]:
    """compare.csv (every pair, every protocol), compare.md (a table per protocol) and compare.png."""
    from benchmark.store.files import atomic_write_text

    atomic_write_text(out_dir / "compare.csv", df.to_csv(index=False, float_format="%.4f"))
    lines = [f"# Every pair of Table 1 rows ({profile} profile)", "",
             ("d = acc(a) - acc(b) in pp (mean over seeds) with its seed-aware 95 % interval; P(a > b): a run of a "
              "above a run of b on a new draw of rooms, with its interval; verdict: the interval clear of 0; mdd: the "
              "smallest difference these seeds and scans detect with 80 % power (benchmark/report/compare.py)."), ""]
    for protocol, part in df.groupby("protocol", sort=False):
        lines += [f"## {'held-out test rooms' if protocol == 'rooms' else 'by-scan protocol (its validation)'}", ""]
        shown = pd.DataFrame({
            "a": part["a"], "b": part["b"], "d": part["d"].map(lambda v: f"{v:+.1f}"),
            "95 % interval": [f"[{lo:+.1f}, {hi:+.1f}]" if np.isfinite(lo) else "-"
                              for lo, hi in zip(part["ci_low"], part["ci_high"])],
            "P(a > b)": [f"{p:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(p) else "-"
                         for p, lo, hi in zip(part["p_better"], part["p_low"], part["p_high"])],
            "verdict": part["verdict"], "mdd": part["mdd"].map(lambda v: f"{v:.1f}" if np.isfinite(v) else "-")})
        lines += [shown.to_markdown(index=False, disable_numparse=True), ""]  # the cells are formatted already
    atomic_write_text(out_dir / "compare.md", "\n".join(lines))
    return [out_dir / "compare.csv", out_dir / "compare.md", compare_figure(df, out_dir / "compare.png", profile)]


def compare_figure(df: pd.DataFrame, path: Path, profile: str) -> Path:
    """Rows x rows per protocol: colour = d (row minus column), a dot where the difference is detected."""
    from benchmark.report.plots import plt, save

    protocols = list(dict.fromkeys(df["protocol"]))
    rows_of = {p: list(dict.fromkeys([*df.loc[df["protocol"] == p, "a"], *df.loc[df["protocol"] == p, "b"]]))
               for p in protocols}
    n = max(len(r) for r in rows_of.values())
    fig, axes = plt.subplots(1, len(protocols), figsize=(0.42 * n * len(protocols) + 2.5, 0.42 * n + 1.6),
                             squeeze=False, layout="constrained")
    # the networks differ by a few to 20 pp; the colour histogram's 60 would wash them out
    lim = min(COLOUR_LIMIT, float(np.nanmax(np.abs(df["d"])))) if len(df) and np.isfinite(df["d"]).any() else 1.0
    for ax, p in zip(axes[0], protocols):
        rows = rows_of[p]
        m = np.full((len(rows), len(rows)), np.nan)
        part = df[df["protocol"] == p]
        for _, r in part.iterrows():
            i, j = rows.index(r["a"]), rows.index(r["b"])
            m[i, j], m[j, i] = r["d"], -r["d"]
            if r["verdict"] != "no detectable difference":
                ax.plot([j, i], [i, j], "k.", markersize=5)
        im = ax.imshow(m, cmap="PuOr", vmin=-lim, vmax=lim)  # diverging, colour-blind safe
        ax.set_xticks(range(len(rows)), rows, rotation=90, fontsize=7)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_title("held-out test rooms" if p == "rooms" else "by-scan protocol", fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, extend="both", label="d = acc(row) - acc(column), pp")
    fig.suptitle(f"Every pair of Table 1 rows ({profile}): a dot where the 95 % interval clears 0", fontsize=9)
    return save(fig, path)


PROTOCOLS = {"rooms": "table1", "by_scan": "table1-by-scan"}


def table1_order(runs: dict[str, list]) -> list[str]:
    """Table 1's rows in the paper's order, then the others (PointNeXt-S, user rows) as found."""
    from benchmark.report.paper import TABLE1

    return [r for r in TABLE1 if r in runs] + [r for r in runs if r not in TABLE1]


def report_frame(rooms: dict[str, list], by_scan: dict[str, list] | None = None) -> pd.DataFrame:
    """Table 1's report's compare frame: every pair on the held-out test rooms, and on the by-scan
    split (its seeds' part from the same pair's room-disjoint runs) where it ran."""
    frames = [compare_frame(rooms, "rooms", table1_order(rooms))]
    if by_scan:
        frames.append(compare_frame(by_scan, "by_scan", table1_order(by_scan),
                                    seed_pools(rooms, table1_order(rooms))))
    return pd.concat(frames, ignore_index=True)


def pair_runs(a: str, b: str, profile: str, protocol: str, results: Path, data: str = "synthetic",
              scannet_root: str | None = None) -> tuple[dict[str, list], dict[str, list], str]:
    """(the protocol's runs, the room-disjoint runs, where they came from) of rows a and b: from
    the store where it holds finished runs of both, else from results/<profile>/predictions/. A
    row without a finished run anywhere is one line (UsageError)."""
    from benchmark.errors import UsageError
    from benchmark.report.findings import table1_runs
    from benchmark.report.predictions import FilesSource
    from benchmark.store import tracking

    wanted = {PROTOCOLS[protocol], PROTOCOLS["rooms"]}
    in_store = all(tracking.finished(exp, row=r) is not None for exp in wanted for r in (a, b))
    if in_store:
        from benchmark.store.dataset import readable_data

        ref = readable_data(profile, data, scannet_root)
        got = {exp: {r: v for r, v in table1_runs(profile, None, ref, exp, {a, b}).items() if v} for exp in wanted}
        if all(len(v) == 2 for v in got.values()):
            return got[PROTOCOLS[protocol]], got[PROTOCOLS["rooms"]], "the store"
    files = FilesSource(results / profile)
    got = {exp: {r: v for r, v in files.table1(exp).items() if r in (a, b) and v} for exp in wanted}
    for exp in sorted(wanted):
        lacking = [r for r in (a, b) if r not in got[exp]]
        if lacking:
            raise UsageError(f"{', '.join(lacking)}: no finished run of {exp} ({profile} profile) in the store "
                             f"or under {results / profile / 'predictions'}")
    return got[PROTOCOLS[protocol]], got[PROTOCOLS["rooms"]], str(results / profile / "predictions")


def compare_rows(a: str, b: str, profile: str, protocol: str = "rooms", results: Path = Path("results"),
                 data: str = "synthetic", scannet_root: str | None = None) -> str:
    """``scenebench compare A B``: the pair in words (:func:`describe`)."""
    from benchmark.errors import UsageError

    if protocol not in PROTOCOLS:
        raise UsageError(f"unknown protocol {protocol!r}; choose one of {', '.join(PROTOCOLS)}")
    if a == b:
        raise UsageError(f"compare a row with another one, not with itself ({a})")
    runs, rooms, where = pair_runs(a, b, profile, protocol, results, data, scannet_root)
    fallbacks = seed_pools(rooms, [a, b]) if protocol == "by_scan" else None
    line = pair(compare_frame(runs, protocol, [a, b], fallbacks), a, b, protocol)
    return describe(line, protocol) + f"\n(runs read from {where})"
