"""The command line writes its three files and reports bad input."""

from __future__ import annotations

import pandas as pd

from cacc_mpc.cli import main


def test_run_writes_result_metrics_and_plot(tmp_path, capsys):
    rc = main(
        ["run", "paper_braking", "--controller", "ctg", "--time-gap-s", "1.2", "--mu", "0.5", "--out", str(tmp_path)]
    )
    assert rc == 0
    table = pd.read_csv(tmp_path / "metrics.csv")
    assert len(table) == 3 and "rms_accel_mps2" in table.columns
    assert (tmp_path / "overview.png").stat().st_size > 10_000
    frame = pd.read_csv(tmp_path / "result.csv", nrows=5)
    assert "gap_m" in frame.columns
    assert "wall time" in capsys.readouterr().out


def test_bad_input_is_an_error_message(tmp_path, capsys):
    assert main(["run", "paper_braking", "--controller", "ctg", "--mu", "2.0", "--out", str(tmp_path)]) == 2
    assert "mu" in capsys.readouterr().err


def test_reproduce_writes_table_figures_and_report(tmp_path):
    doc = tmp_path / "paper_reproduction.md"
    assert main(["reproduce", "--out", str(tmp_path), "--doc", str(doc)]) == 0
    table = pd.read_csv(tmp_path / "reproduction.csv")
    assert len(table) == 4 * 5
    assert set(table["run"]) == {"braking_mu0.8", "braking_mu0.5", "oscillation_T40", "oscillation_T20"}
    assert len(list(tmp_path.glob("*.png"))) == 4
    text = doc.read_text(encoding="utf-8")
    assert "0.121" in text and "## Findings" in text
