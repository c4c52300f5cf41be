"""Ensemble statistics over seeds: the Clopper–Pearson interval and the per-setting table,
against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cacc_mpc.errors import ConfigError
from cacc_mpc.studies import clopper_pearson, ensemble_table


def test_clopper_pearson_closed_forms():
    # k = 0: upper = 1 - (α/2)^(1/n); 0/20 → 1 - 0.025^(1/20) = 0.16843
    assert clopper_pearson(0, 20) == (0.0, pytest.approx(0.168433, abs=1e-6))
    # k = n: lower = (α/2)^(1/n) = 0.83157
    assert clopper_pearson(20, 20) == (pytest.approx(0.831567, abs=1e-6), 1.0)
    # k = 1, n = 2: lower from Beta(1, 2), CDF 1 - (1 - x)² = 0.025 → 1 - √0.975 = 0.012579;
    # upper from Beta(2, 1), CDF x² = 0.975 → √0.975 = 0.987421
    lo, hi = clopper_pearson(1, 2)
    assert lo == pytest.approx(1 - math.sqrt(0.975), abs=1e-9) and hi == pytest.approx(math.sqrt(0.975), abs=1e-9)
    # k = 1, n = 10 at 90 %: lower from Beta(1, 10): 1 - 0.95^(1/10) = 0.0051162
    assert clopper_pearson(1, 10, confidence=0.9)[0] == pytest.approx(1 - 0.95**0.1, abs=1e-9)


@pytest.mark.parametrize(
    ("args", "field"), [((3, 2), "successes"), ((-1, 2), "successes"), ((0, 0), "trials"), ((0, 5, 1.0), "confidence")]
)
def test_clopper_pearson_rejects_bad_counts(args, field):
    with pytest.raises(ConfigError, match=field):
        clopper_pearson(*args)


def _sweep_like() -> pd.DataFrame:
    # two settings × 4 seeds, as a sweep table: grid columns, seed, metrics, status
    return pd.DataFrame(
        {
            "controller": ["mpc"] * 4 + ["cacc"] * 4,
            "mu": [0.5] * 8,
            "seed": [0, 1, 2, 3] * 2,
            "min_gap_m": [5.0, 1.0, 3.0, 2.0, 4.0, -0.2, 6.0, 7.0],
            "min_gap_vehicle": [1, 3, 2, 1, 1, 2, 1, 1],
            "string_gain_l2_max": [0.9, 0.95, 1.01, 0.98, 1.0, 1.0, 1.0, 1.0],
            "status": ["ok"] * 5 + ["collision", "ok", "error"],
        }
    )


def test_ensemble_table_by_hand():
    out = ensemble_table(_sweep_like()).set_index("controller")
    assert list(out.index) == ["mpc", "cacc"] and (out["mu"] == 0.5).all()
    mpc, cacc = out.loc["mpc"], out.loc["cacc"]
    assert mpc["n_seeds"] == 4 and mpc["n_errors"] == 0 and mpc["collisions"] == 0
    # 0/4: upper 1 - 0.025^(1/4) = 0.60236
    assert mpc["collision_ci_low"] == 0.0 and mpc["collision_ci_high"] == pytest.approx(1 - 0.025**0.25)
    # gaps sorted 1, 2, 3, 5: the 5th percentile sits at (4 - 1)·0.05 = 0.15 → 1 + 0.15·(2 - 1) = 1.15
    assert mpc["min_gap_min_m"] == 1.0 and mpc["min_gap_p5_m"] == pytest.approx(1.15)
    assert mpc["worst_follower"] == 3
    assert mpc["string_gain_l2_max_worst"] == 1.01 and mpc["string_gain_l2_max_mean"] == pytest.approx(0.96)
    # the error run (seed 3) is left out: 1 collision in 3 runs, gaps -0.2, 4, 6
    assert cacc["n_seeds"] == 4 and cacc["n_errors"] == 1 and cacc["collisions"] == 1
    assert (cacc["collision_ci_low"], cacc["collision_ci_high"]) == pytest.approx(clopper_pearson(1, 3))
    assert cacc["min_gap_min_m"] == -0.2 and cacc["worst_follower"] == 2
    assert cacc["min_gap_p5_m"] == pytest.approx(-0.2 + 0.1 * 4.2)  # (3 - 1)·0.05 = 0.1 of the way to 4
    assert "string_gain_linf_max_worst" not in out  # only the columns the table has


def test_ensemble_table_rejects_repeated_seeds_and_missing_columns():
    table = _sweep_like()
    with pytest.raises(ConfigError, match="repeats a seed"):
        ensemble_table(table, by=["mu"])  # two controllers share the seeds of one mu
    with pytest.raises(ConfigError, match="'seed'"):
        ensemble_table(table.drop(columns="seed"))
    with pytest.raises(ConfigError, match="lacks"):
        ensemble_table(table, by=["period_s"])


def test_ensemble_of_a_real_sweep_matches_its_rows(tmp_path):
    import functools

    from cacc_mpc import scenarios
    from cacc_mpc.studies import sweep

    runs = sweep(
        functools.partial(scenarios.braking_to_standstill, n_vehicles=3, mu=0.5),
        {"controller": ["ctg"], "time_gap_s": [0.3, 1.5]},
        seeds=[0, 1],
        metrics=["collided", "min_gap_m", "min_gap_vehicle"],
        executor="serial",
        progress=False,
        cache_dir=tmp_path,
    )
    out = ensemble_table(runs).set_index("time_gap_s")
    for h, rows in runs.groupby("time_gap_s"):
        assert out.loc[h, "min_gap_min_m"] == rows["min_gap_m"].min()
        assert out.loc[h, "collisions"] == int(rows["status"].eq("collision").sum())
        assert out.loc[h, "n_seeds"] == 2
    assert np.isfinite(out["collision_ci_high"]).all()
