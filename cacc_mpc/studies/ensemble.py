"""Ensemble statistics of a sweep over seeds: what a claim such as "no collision" or "every
string gain ≤ 1" is worth when the channel's latency and loss are random.

:func:`ensemble_table` groups a :func:`~cacc_mpc.studies.sweep` table (one row per run, a
``seed`` column) by its setting columns and gives per group:

- ``n_seeds``, ``n_errors`` (runs that raised; left out of every statistic below);
- ``collisions`` (runs in which some follower collided) and the exact two-sided
  **Clopper–Pearson** interval of the collision probability (:func:`clopper_pearson`): with
  0 collisions in 20 seeds the probability is only known to be below 1 − 0.025^(1/20) =
  0.168 at 95 %, which is why a count is never reported without its interval;
- the minimum gap's minimum over seeds, its 5th percentile (NumPy's default linear
  interpolation between order statistics, Hyndman & Fan type 7) and the follower of the
  smallest gap (``min_gap_vehicle`` of the worst seed);
- for every string-gain column present (``string_gain_l2_max``, ``string_gain_linf_max``
  and their ``_from_car2`` variants): its largest value over seeds (the ensemble's worst
  seed) and its mean.

Clopper–Pearson rather than Wilson: it is exact (its coverage is at least the nominal level
for every n and p), and for the counts that matter here, 0 or 1 events in a few tens of runs,
Wilson's interval is too short (Brown, Cai & DasGupta 2001, Statist. Sci. 16(2)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from ..errors import ConfigError, check_int, check_range

__all__ = ["GAIN_COLUMNS", "clopper_pearson", "ensemble_table"]

GAIN_COLUMNS = (
    "string_gain_l2_max",
    "string_gain_linf_max",
    "string_gain_l2_max_from_car2",
    "string_gain_linf_max_from_car2",
)
"""The sweep's string-gain columns :func:`ensemble_table` summarises (those present)."""


def clopper_pearson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact two-sided interval of a binomial probability from ``successes`` in ``trials``.

    With α = 1 − ``confidence``: lower = Beta⁻¹(α/2; k, n − k + 1) (0 when k = 0), upper =
    Beta⁻¹(1 − α/2; k + 1, n − k) (1 when k = n) (Clopper & Pearson 1934, Biometrika 26).
    For k = 0 the upper bound is 1 − (α/2)^(1/n): 0/20 gives [0, 0.1684].
    """
    n = check_int("trials", trials, 1)
    k = check_int("successes", successes, 0)
    if k > n:
        raise ConfigError(f"successes must be <= trials={n}, got {k}")
    level = check_range("confidence", confidence, 0.0, 1.0, low_open=True, high_open=True)
    alpha = 1.0 - level
    lower = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2.0, k, n - k + 1))
    upper = 1.0 if k == n else float(stats.beta.ppf(1.0 - alpha / 2.0, k + 1, n - k))
    return lower, upper


def _numbers(frame: pd.DataFrame, column: str) -> np.ndarray:
    return pd.to_numeric(frame[column], errors="coerce").to_numpy(float)


def _collided(frame: pd.DataFrame) -> np.ndarray:
    """A run collided: status "collision", or the ``collided`` metric when there is no status."""
    if "status" in frame:
        return frame["status"].eq("collision").to_numpy()
    return frame["collided"].astype(bool).to_numpy()


def _group_row(rows: pd.DataFrame, confidence: float, percentile: float) -> dict[str, float | int]:
    errors = rows["status"].eq("error").to_numpy() if "status" in rows else np.zeros(len(rows), bool)
    runs = rows[~errors]
    out: dict[str, float | int] = {"n_seeds": int(rows["seed"].nunique()), "n_errors": int(errors.sum())}
    n = len(runs)
    hits = int(_collided(runs).sum()) if n else 0
    lo, hi = clopper_pearson(hits, n, confidence) if n else (math.nan, math.nan)
    out.update({"collisions": hits, "collision_ci_low": lo, "collision_ci_high": hi})
    if "min_gap_m" in runs:
        gaps = _numbers(runs, "min_gap_m")
        finite = np.isfinite(gaps)
        out["min_gap_min_m"] = float(gaps[finite].min()) if finite.any() else math.nan
        out[f"min_gap_p{percentile:g}_m"] = float(np.percentile(gaps[finite], percentile)) if finite.any() else math.nan
        if "min_gap_vehicle" in runs and finite.any():
            worst = np.flatnonzero(finite)[np.argmin(gaps[finite])]
            out["worst_follower"] = int(_numbers(runs, "min_gap_vehicle")[worst])
    for column in GAIN_COLUMNS:
        if column in runs:
            gains = _numbers(runs, column)
            finite = gains[np.isfinite(gains)]
            out[f"{column}_worst"] = float(finite.max()) if finite.size else math.nan
            out[f"{column}_mean"] = float(finite.mean()) if finite.size else math.nan
    return out


def ensemble_table(
    table: pd.DataFrame,
    by: Sequence[str] | None = None,
    *,
    confidence: float = 0.95,
    percentile: float = 5.0,
) -> pd.DataFrame:
    """One row per setting of a sweep ``table`` run over several seeds (see the module
    docstring for the columns).

    ``by``: the columns that name a setting; None: every column before ``seed`` (a sweep
    table's grid names). A group whose seeds repeat (two rows with one seed) is rejected: its
    statistics would count one realisation twice.
    """
    if "seed" not in table:
        raise ConfigError(f"an ensemble table needs a 'seed' column; the table has {list(table.columns)}")
    check_range("percentile", percentile, 0.0, 100.0)
    keys = list(table.columns[: list(table.columns).index("seed")]) if by is None else list(by)
    missing = [k for k in keys if k not in table]
    if missing:
        raise ConfigError(f"by names column(s) {missing} that the table lacks; it has {list(table.columns)}")
    if "min_gap_m" not in table and not any(c in table for c in GAIN_COLUMNS) and "status" not in table:
        raise ConfigError("the table has none of status, min_gap_m or a string-gain column: nothing to summarise")
    groups = table.groupby(keys, sort=False, dropna=False) if keys else [((), table)]
    rows = []
    for name, rows_of in groups:
        if rows_of["seed"].duplicated().any():
            raise ConfigError(f"setting {dict(zip(keys, np.atleast_1d(name), strict=False))} repeats a seed")
        label = dict(zip(keys, name if isinstance(name, tuple) else (name,), strict=True))
        rows.append({**label, **_group_row(rows_of, confidence, percentile)})
    return pd.DataFrame(rows)
