"""The reproduction report: its prose is a template whose numbers are all computed."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pandas as pd
import pytest

import cacc_mpc
from cacc_mpc import paper, scenarios
from cacc_mpc.errors import ConfigError
from cacc_mpc.reports import paper_reproduction as report
from cacc_mpc.studies import paper_runs


def test_template_types_no_measured_numbers():
    # every measured number is a ${placeholder}; what is left are settings of the scenarios
    # and tolerances named in the text (0.5 s, −30 m, 4.5 m/s², ...), never a figure with
    # three or more decimals such as the 0.1234 or 1.007 a report would have measured
    text = report.REPORT_TEMPLATE.read_text(encoding="utf-8")
    prose = re.sub(r"\$\{\w+\}", "", text)
    assert not re.findall(r"\d+\.\d{3,}", prose)
    assert "≈" not in prose
    placeholders = report.template_placeholders()
    assert {"oscillation_table", "braking_followers_table", "braking_table", "stability_table"} <= placeholders
    assert all(re.fullmatch(r"[a-z][a-z0-9_]*", name, flags=re.IGNORECASE) for name in placeholders)


def test_reproduction_module_holds_no_prose():
    # the module assembles: apart from docstrings (bare string statements, also those after
    # a constant) no string in it is longer than a message
    tree = ast.parse(Path(report.__file__).read_text(encoding="utf-8"))
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    strings = [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]
    strings += [
        "".join(v.value for v in node.values if isinstance(v, ast.Constant))
        for node in ast.walk(tree)
        if isinstance(node, ast.JoinedStr)
    ]
    assert max(len(s) for s in strings) < 200


def test_write_report_needs_its_template(tmp_path):
    with pytest.raises(ConfigError, match="report template not found"):
        report.write_report(None, tmp_path / "r.md", [], template_path=tmp_path / "missing.md")


def test_the_variants_run_in_braking_only():
    osc = {label for label, *_ in paper.controllers_for("oscillation_T20")}
    assert osc == {"acc", "cacc", "cacc_h_mod_gains", "ploeg"}
    brk = paper.controllers_for("braking_mu0.5")
    assert len(brk) == len(paper.CONTROLLERS) + 3 and all("spacing_to_parabolic" in s[0] for s in brk[-3:])


# --------------------------------------------------------------------------- the main job

import dataclasses  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402

from cacc_mpc.cli import main  # noqa: E402
from cacc_mpc.reports import main_job  # noqa: E402

SHORT_S = 6.0
"""Duration of the short main job [s]: every run and figure, none of the physics."""


@pytest.fixture(scope="module")
def short_job():
    return main_job.run_main_job(workers=1, duration_s=SHORT_S)


def test_the_main_job_runs_the_mpc_and_ctg_beside_the_papers_controllers(short_job):
    keys = {(r.run, r.controller, r.time_gap_s) for r in short_job.runs}
    for run in paper.PAPER_RUNS:
        assert {(run, "mpc", 0.6), (run, "ctg", 1.1), (run, "acc", 1.1), (run, "acc", 0.6)} <= keys
        assert {(run, "cacc", 0.6), (run, "cacc_h_mod_gains", 0.6), (run, "ploeg", 0.6)} <= keys
    assert {r.result.metadata["plants"][-1] for r in short_job.detailed} == {"detailed"}
    assert {r.run for r in short_job.detailed} == {main_job.DETAILED_RUN}


def test_metrics_table_has_one_row_per_controller_and_run(short_job):
    table = main_job.metrics_table(short_job.runs)
    n = sum(len(paper.controllers_for(run, paper.COMPARED)) for run in paper.PAPER_RUNS)
    assert len(table) == n == len(short_job.runs)
    assert not table.duplicated(["run", "controller", "time_gap_s"]).any()
    # by hand from one result: the smallest gap and the largest TTC⁻¹ over every follower
    run = next(r for r in short_job.runs if (r.run, r.controller) == ("oscillation_T20", "mpc"))
    row = table[(table["run"] == "oscillation_T20") & (table["controller"] == "mpc")].iloc[0]
    gaps = np.nanmin(run.result.gap_m[1:], axis=1)
    assert row["min_gap_m"] == gaps.min() and row["min_gap_car"] == 1 + int(np.argmin(gaps))


def test_the_worst_follower_is_searched_over_every_follower_not_the_last(short_job):
    # car 3 of 8 gets the smallest gap and the largest TTC⁻¹ at one sample: the row names it
    run = next(r for r in short_job.runs if (r.run, r.controller) == ("oscillation_T40", "acc"))
    gap, ttc = run.result.gap_m.copy(), run.result.ttc_inv_1ps.copy()
    gap[3, 100], ttc[3, 100] = 1.5, 2.0
    res = dataclasses.replace(run.result, gap_m=gap, ttc_inv_1ps=ttc)
    row = main_job.metrics_row(paper_runs.Run(run.run, run.controller, run.time_gap_s, res))
    assert (row["min_gap_m"], row["min_gap_car"]) == (1.5, 3)
    assert (row["max_ttc_inv_1ps"], row["max_ttc_inv_car"]) == (2.0, 3)
    assert row["collisions"] == 0 and row["outcome"] == "complete"


def test_published_values_are_in_their_own_column(short_job):
    table = main_job.metrics_table(short_job.runs).set_index(["run", "controller", "time_gap_s"])
    paper_col = table["paper_rms_accel_last_mps2"]
    assert paper_col[("oscillation_T40", "acc", 1.1)] == 0.121
    assert paper_col[("oscillation_T20", "acc", 1.1)] == 0.248
    assert paper_col[("oscillation_T40", "cacc", 0.6)] == 0.101
    assert paper_col[("oscillation_T20", "cacc", 0.6)] == 0.170
    assert paper_col.notna().sum() == 4  # the paper has no others (no MPC, no CTG, no braking RMS)
    assert math.isnan(paper_col[("oscillation_T20", "mpc", 0.6)])
    text = main_job.metrics_markdown(table.reset_index())
    assert "| oscillation_T20 | acc | 1.1 |" in text and "| 0.248 |" in text


def test_every_figure_of_the_main_job_is_written(short_job, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    paths = main_job.save_figures(short_job, tmp_path)
    assert sorted(p.name for p in paths) == sorted(main_job.FIGURES)
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_a_cached_mpc_run_is_timed_in_its_own_run_and_never_simulated_again(tmp_path, monkeypatch):
    # the solve-time figure's step times are taken in the run that fills the result cache,
    # kept beside its result (once per scenario and code), and shown with that run's load
    from cacc_mpc import bench

    mpc_braking = [j for j in main_job.main_jobs(duration_s=SHORT_S)[0] if j[2] == "mpc"][:1]
    monkeypatch.setattr(bench, "load_text", lambda: "load average 1.5 on 2 CPUs")
    runs = paper_runs.run_jobs(mpc_braking, cache_dir=tmp_path, timed=main_job.timed_mpc_run)  # serial: here
    assert sorted(p.name.split("-")[0] for p in tmp_path.iterdir()) == ["mpc", "result"]

    def no_rerun(scenario):
        raise AssertionError("an MPC run was simulated again")

    monkeypatch.setattr(bench, "timed_run", no_rerun)
    monkeypatch.setattr(bench, "load_text", lambda: "load average 9.0 on 2 CPUs")
    first, first_load = main_job.mpc_cpu_step_times(runs)
    assert first_load == "load average 1.5 on 2 CPUs"
    assert list(first) == ["braking_mu0.8"] and len(first["braking_mu0.8"]) > 0
    again, _ = main_job.mpc_cpu_step_times(paper_runs.run_jobs(mpc_braking, cache_dir=tmp_path))  # all cached
    assert all(np.array_equal(again[k], first[k]) for k in first)
    # a run held in memory has nowhere to keep them: measured again every time
    with pytest.raises(AssertionError, match="simulated again"):
        main_job.mpc_cpu_step_times(paper_runs.run_jobs(mpc_braking))


def test_figures_of_unchanged_cached_runs_are_copied_not_drawn(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    cached = main_job.run_main_job(workers=1, duration_s=SHORT_S, cache_dir=tmp_path / "cache")
    first = main_job.save_figures(cached, tmp_path / "first")
    assert sorted(p.name for p in first) == sorted(main_job.FIGURES)

    def no_drawing(*args):
        raise AssertionError("a figure was drawn again")

    monkeypatch.setattr(main_job, "_draw_figures", no_drawing)
    again = main_job.run_main_job(workers=1, duration_s=SHORT_S, cache_dir=tmp_path / "cache")
    copied = main_job.save_figures(again, tmp_path / "second")
    assert [p.name for p in copied] == [p.name for p in first]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(first, copied, strict=True))
    # other runs (here: another duration, so other results) are drawn
    other = main_job.run_main_job(workers=1, duration_s=SHORT_S + 1.0, cache_dir=tmp_path / "cache")
    with pytest.raises(AssertionError, match="drawn again"):
        main_job.save_figures(other, tmp_path / "third")


def test_the_report_keeps_to_the_papers_controllers():
    assert paper.is_reference("acc", 1.1) and paper.is_reference("acc_spacing_to_parabolic", 0.6)
    assert not paper.is_reference("mpc", 0.6) and not paper.is_reference("ctg", 1.1)
    assert paper.PAPER_RMS_LAST_CAR_MPS2 == {
        ("oscillation_T40", "acc", 1.1): 0.121,
        ("oscillation_T20", "acc", 1.1): 0.248,
        ("oscillation_T40", "cacc", 0.6): 0.101,
        ("oscillation_T20", "cacc", 0.6): 0.170,
    }


@pytest.mark.parametrize("case", ["out_is_a_file", "outputs_exist", "no_workers"])
def test_out_is_checked_before_any_run(tmp_path, capsys, monkeypatch, case):
    def ran(*args, **kwargs):
        pytest.fail("ran before checking --out")

    monkeypatch.setattr(paper_runs, "run_jobs", ran)
    monkeypatch.setattr(main_job, "run_main_job", ran)
    extra = []
    if case == "out_is_a_file":
        (tmp_path / "f").write_text("x")
        out, words = tmp_path / "f", "--out"
    elif case == "no_workers":
        out, words, extra = tmp_path / "o", "--workers must be an integer >= 1", ["--workers", "0"]
    else:
        out = tmp_path / "o"
        out.mkdir()
        (out / "metrics.md").write_text("earlier run")
        words = "metrics.md"
    assert main(["reproduce", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cacc-mpc: error: ") and words in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_the_full_main_job_writes_every_output(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(main_job.OUTPUTS)
    table = pd.read_csv(tmp_path / "metrics.csv")
    assert len(table) == sum(len(paper.controllers_for(r, paper.COMPARED)) for r in paper.PAPER_RUNS)


def test_metrics_table_names_its_windows_and_the_detailed_plant(short_job):
    table = main_job.metrics_table(short_job.runs, short_job.detailed)
    detailed = table[table["plant"] == main_job.DETAILED_PLANT]
    assert len(detailed) == len(short_job.detailed) and set(detailed["run"]) == {main_job.DETAILED_RUN}
    assert set(table.loc[table["plant"] == "lag", "run"]) == set(paper.PAPER_RUNS)
    # a 6 s check run: the paper's window 130–210 s starts after its end, so it becomes the second half
    assert set(table["comfort_window_s"]) == {"3–6"}
    assert set(table.loc[table["run"].str.startswith("braking"), "steady_window_s"]) == {"–"}


def test_the_accs_steady_window_reproduces_the_paper_and_its_window_falls_short():
    # the paper's T = 40 s oscillation with the commercial ACC at h = 1.1 s, whole: in the
    # steady window (210–290 s) the 8th car's RMS acceleration is within 5 % of the published
    # 0.121 m/s²; in the paper's own window (130–210 s) the oscillation has not yet grown to
    # the tail, and the value falls short of it
    (run,) = paper_runs.run_jobs([("oscillation_T40", "acc", "acc", 1.1, {}, {})])
    row = main_job.metrics_row(run)
    assert (row["comfort_window_s"], row["steady_window_s"]) == ("130–210", "210–290")
    assert row["paper_rms_accel_last_mps2"] == 0.121
    assert abs(row["delta_steady_pct"]) < 5.0
    assert row["delta_window_pct"] < row["delta_steady_pct"]
    assert row["delta_window_pct"] == pytest.approx(100 * (row["rms_accel_last_mps2"] / 0.121 - 1), rel=1e-12)


def test_the_metrics_table_states_each_laws_braking_authority_and_lane_capacity():
    # equal gap and equal brakes are what a comparison needs: at h = 0.6 s every law keeps
    # (gap − d₀)/v = 0.6 s, so its lane at 80 km/h carries 3600·v/(2 + 0.6 v + 4.1) = 4116.6
    # veh/h; the MPC may command −9.81 m/s² (its authority, the tyres limit it), the
    # reference laws −5 m/s² (the paper's limit, their emergency brake off)
    from cacc_mpc.reports import main_job
    from cacc_mpc.studies.paper_runs import Run

    v = 80 / 3.6
    import dataclasses

    for law, authority in (("mpc", -9.81), ("cacc", -5.0)):
        sc = scenarios.paper_oscillation(40.0, law, 0.6, n_vehicles=3, duration_s=150.0)
        # a leader declaring its lag: the MPC's car 1 gets the connected credit too
        sc = dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, lag_s=0.5))
        res = cacc_mpc.simulate(sc)
        row = main_job.metrics_row(Run("oscillation_T40", law, 0.6, res))
        assert row["braking_authority_mps2"] == authority
        assert row["leader"] == "lag 0.5 s, declared"
        assert row["capacity_veh_h_lane"] == pytest.approx(3600 * v / (2 + 0.6 * v + 4.1), rel=1e-3)
