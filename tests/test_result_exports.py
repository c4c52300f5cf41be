"""Result exports: Parquet, MATLAB and CSV hold the signals of the run, the integer codes with their names."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.io

import cacc_mpc
from cacc_mpc import result as result_module
from cacc_mpc import scenarios
from cacc_mpc.controllers.base import Mode, SolverStatus
from cacc_mpc.errors import ConfigError
from cacc_mpc.faults import SolverFault


@pytest.fixture(scope="module")
def run():
    # a 3-car MPC braking, 20 s, with a forced solver failure of car 2 over [2, 3) s: every
    # status occurs (NONE for the leader, OPTIMAL, FALLBACK)
    sc = scenarios.paper_braking(
        controller="mpc", duration_s=20.0, faults=(SolverFault(vehicle=2, start_s=2.0, end_s=3.0),)
    )
    return cacc_mpc.simulate(sc)


def test_code_names_follow_the_enums():
    assert result_module.MODE_NAMES[Mode.MPC] == "mpc" and result_module.MODE_NAMES[Mode.IMPOSED] == "imposed"
    assert result_module.SOLVER_STATUS_NAMES == ("none", "optimal", "fallback")
    from cacc_mpc import cli

    assert result_module.RESULT_FORMATS == cli.RESULT_FORMATS


def test_long_table_names_every_status(run):
    frame = run.to_dataframe()
    fault = (frame["vehicle"] == 2) & (frame["time_s"] >= 2.0 - 1e-9) & (frame["time_s"] < 3.0 - 1e-9)
    # the controller samples at 10 Hz inside the fault's [2, 3) s: t = 2.0, 2.1, …, 2.9, ten
    # commands, each held for 10 plant steps of 10 ms: 100 samples recorded as FALLBACK
    assert (frame.loc[fault, "solver_status_name"] == "fallback").sum() == 100
    assert set(frame.loc[frame["vehicle"] == 0, "solver_status_name"]) == {"none"}
    assert (frame["solver_status_name"] == "optimal").sum() == (run.solver_status == SolverStatus.OPTIMAL).sum()
    codes = frame["solver_status"].to_numpy()
    assert list(frame["solver_status_name"].astype(str)) == [result_module.SOLVER_STATUS_NAMES[c] for c in codes]


def test_parquet_holds_the_long_table(run, tmp_path):
    path = run.to_parquet(tmp_path / "run")  # the suffix is added
    assert path.name == "run.parquet"
    back = pd.read_parquet(path)
    frame = run.to_dataframe()
    pd.testing.assert_frame_equal(back, frame, check_categorical=False)
    assert back["mode_name"].dtype == "category"


def test_parquet_without_pyarrow_is_refused_before_writing(run, tmp_path, monkeypatch):
    monkeypatch.setattr(result_module, "parquet_available", lambda: False)
    with pytest.raises(ConfigError, match="needs pyarrow"):
        run.to_parquet(tmp_path / "run.parquet")
    assert not list(tmp_path.iterdir())


def test_mat_file_holds_matrices_structs_and_names(run, tmp_path):
    path = run.to_mat(tmp_path / "run.mat")
    mat = scipy.io.loadmat(path, simplify_cells=True)
    np.testing.assert_array_equal(mat["gap_m"], run.gap_m)  # vehicle × step, NaN kept
    np.testing.assert_array_equal(mat["solver_status"], run.solver_status)
    np.testing.assert_array_equal(mat["time_s"], run.time_s)
    np.testing.assert_array_equal(mat["diagnostics"]["max_slack_m"], run.diagnostics["max_slack_m"])
    assert list(mat["solver_status_names"]) == ["none", "optimal", "fallback"]
    assert list(mat["mode_names"]) == [m.name.lower() for m in Mode]
    assert list(mat["controller_names"]) == list(run.controller_names)
    assert mat["collisions"].size == 0


def test_csv_is_the_long_table(run, tmp_path):
    back = pd.read_csv(run.to_csv(tmp_path / "run.csv"))
    assert len(back) == run.n_vehicles * run.time_s.size
    assert list(back["solver_status_name"].iloc[: run.time_s.size].unique()) == ["none"]


@pytest.mark.parametrize("export", ["to_parquet", "to_mat", "to_csv"])
def test_exports_refuse_a_folder_and_a_non_path(run, tmp_path, export):
    folder = tmp_path / "taken.mat"
    folder.mkdir()
    (tmp_path / "taken.parquet").mkdir()
    (tmp_path / "taken.csv").mkdir()
    with pytest.raises(ConfigError, match="not a regular file"):
        getattr(run, export)(tmp_path / "taken")
    with pytest.raises(TypeError, match=r"path must be a str or os\.PathLike"):
        getattr(run, export)(3)
