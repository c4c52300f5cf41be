"""The reports wing: its core (tables, templates with checked claims), the shipped templates and
the documents' registry behind ``cacc-mpc docs``."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from cacc_mpc.errors import ConfigError
from cacc_mpc.reports import markdown
from cacc_mpc.reports.markdown import Claims, ReportClaimError, fill, markdown_rows, markdown_table


def test_markdown_rows_and_table_by_hand():
    assert markdown_rows(["a", "b"], [[1, "x"], [2.5, None]]) == "| a | b |\n|---|---|\n| 1 | x |\n| 2.5 | None |"
    table = pd.DataFrame({"run": ["r1", "r2"], "v": [0.123456, math.nan]})
    # floats to 4 significant digits, NaN as an en dash
    assert markdown_table(table) == "| run | v |\n|---|---|\n| r1 | 0.1235 |\n| r2 | – |"


def test_a_failed_claim_is_a_runtime_error():
    assert issubclass(ReportClaimError, RuntimeError)


def test_fill_checks_claims_before_substituting():
    claims = Claims()
    claims.claim(True, "holds")
    assert fill("gap ${g} m, $$5", {"g": "6.07"}, claims=claims) == "gap 6.07 m, $5"
    claims.claim(False, "the CACC brakes later")
    claims.claim(False, "Ploeg keeps 5 m")
    with pytest.raises(ReportClaimError, match="the CACC brakes later; Ploeg keeps 5 m"):
        fill("gap ${g} m", {"g": "6.07"}, claims=claims)


def test_fill_names_a_missing_value_and_a_bad_placeholder():
    with pytest.raises(ConfigError, match="unknown placeholder 'h'"):
        fill("${g} and ${h}", {"g": "1"}, "t.md")
    with pytest.raises(ConfigError, match=r"invalid placeholder '\$5' on line 2"):
        fill("a\ncosts $5", {}, "t.md")


def test_unknown_template_names_the_shipped_ones():
    with pytest.raises(ConfigError, match=r"no report template 'nope.md'.*paper_reproduction.md"):
        markdown.template_path("nope.md")


def test_every_template_ships_as_package_data():
    # what a non-editable install sees: the templates read through importlib.resources
    from importlib import resources

    folder = resources.files("cacc_mpc.reports") / "templates"
    names = sorted(entry.name for entry in folder.iterdir() if entry.name.endswith(".md"))
    assert names == ["detailed_plant.md", "maneuvers.md", "mpc.md", "paper_reproduction.md"]
    for name in names:
        text = (folder / name).read_text(encoding="utf-8")
        assert markdown.placeholders(text, name), name  # each has computed numbers
    from cacc_mpc.reports import paper_reproduction

    assert paper_reproduction.REPORT_TEMPLATE == markdown.template_path("paper_reproduction.md")
    assert "cacc_mpc/reports/templates" in paper_reproduction.REPORT_TEMPLATE.as_posix()


def test_package_data_declares_the_templates():
    from pathlib import Path

    import tomllib

    config = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text(encoding="utf-8"))
    assert "templates/*.md" in config["tool"]["setuptools"]["package-data"]["cacc_mpc.reports"]


def test_every_document_has_a_writer_and_its_template():
    import inspect

    from cacc_mpc.cli import build_parser
    from cacc_mpc.reports.documents import DOCUMENTS

    assert set(DOCUMENTS) == {
        "paper_reproduction", "mpc", "degraded_modes", "detailed_plant", "plant_comparison", "solve_time",
        "studies_throughput", "loop_speed", "maneuvers", "safety_oracles", "traffic", "sumo", "mpc_connected",
    }  # fmt: skip
    for name, doc in DOCUMENTS.items():
        assert doc.module.__name__ == f"cacc_mpc.reports.{name}"
        parameters = inspect.signature(doc.module.write).parameters
        assert list(parameters)[:2] == ["out_dir", "progress"], name
        assert doc.outputs[0].endswith(".md"), name
        if doc.template is not None:
            assert doc.template in markdown.template_names(), name
    used = {d.template for d in DOCUMENTS.values()} - {None}
    assert used == set(markdown.template_names())  # no template is left unused
    docs = next(a for a in build_parser()._subparsers._group_actions[0].choices["docs"]._actions if a.dest == "name")
    assert docs.choices == ["all", *DOCUMENTS]


def test_docs_checks_names_and_out_before_any_work(tmp_path, capsys):
    from cacc_mpc.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["docs", "paper", "--out", str(tmp_path / "d")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'paper'" in err and "'paper_reproduction'" in err and "'loop_speed'" in err
    assert not (tmp_path / "d").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    assert main(["docs", "loop_speed", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


def test_docs_writes_the_cheapest_document(tmp_path, monkeypatch, capsys):
    # the loop-speed page on a 2 s run timed once (the real one: 300 s, nine rounds)
    import functools

    from cacc_mpc.cli import main
    from cacc_mpc.reports import loop_speed

    monkeypatch.setattr(loop_speed, "write", functools.partial(loop_speed.write, duration_s=2.0, rounds=1))
    assert main(["docs", "loop_speed", "--out", str(tmp_path), "--quiet"]) == 0
    text = (tmp_path / "loop_speed.md").read_text(encoding="utf-8")
    assert text.startswith("# ") and "ratio" in text
    assert f"wrote {tmp_path / 'loop_speed.md'}" in capsys.readouterr().out


def test_the_bare_loop_is_the_harness_physics():
    import numpy as np

    from cacc_mpc import simulate
    from cacc_mpc.reports import loop_speed

    scenario = loop_speed.oscillation(duration_s=5.0)
    bare = loop_speed.bare_ctg_loop(scenario)
    assert bare.shape == (loop_speed.N_VEHICLES, scenario.n_steps)
    np.testing.assert_allclose(bare, simulate(scenario).speed_mps, atol=1e-9)


def test_the_plain_loop_is_the_harness_physics():
    import numpy as np

    from cacc_mpc import simulate
    from cacc_mpc.reports import loop_speed

    scenario = loop_speed.oscillation(duration_s=5.0, n_vehicles=5)
    plain = loop_speed.plain_ctg_loop(scenario)
    assert plain.shape == (5, scenario.n_steps)
    np.testing.assert_allclose(plain, simulate(scenario).speed_mps, atol=1e-9)
    np.testing.assert_allclose(plain, loop_speed.bare_ctg_loop(scenario), atol=1e-12)


def test_a_result_records_94_bytes_per_car_step():
    # 11 float64 signals (position, speed, acceleration, command, gap, range rate, TTC⁻¹,
    # message age, solve time, μ, μ̂) = 88 B, int8 mode and status = 2 B, int32 iterations
    # = 4 B: 94 B per car and step for a law without diagnostics on a plant without signals
    from cacc_mpc import simulate
    from cacc_mpc.reports import loop_speed

    result = simulate(loop_speed.oscillation(duration_s=1.0, n_vehicles=3))
    assert loop_speed.recorded_bytes_per_car_step(result) == 11 * 8 + 2 * 1 + 4


def test_studies_throughput_splices_between_its_markers(tmp_path):
    from cacc_mpc.reports.studies_throughput import BEGIN, END, splice

    doc = tmp_path / "studies.md"
    doc.write_text(f"# Studies\n\nprose\n\n{BEGIN}\nold numbers\n{END}\n\nmore prose\n", encoding="utf-8")
    splice(doc, f"{BEGIN}\nnew numbers\n{END}")
    assert doc.read_text(encoding="utf-8") == f"# Studies\n\nprose\n\n{BEGIN}\nnew numbers\n{END}\n\nmore prose\n"
    fresh = splice(tmp_path / "out" / "studies.md", f"{BEGIN}\nn\n{END}")
    assert fresh.read_text(encoding="utf-8") == f"{BEGIN}\nn\n{END}\n"


def test_plant_comparison_page_names_the_runs_only_the_detailed_plant_crashes():
    from cacc_mpc.reports.plant_comparison import document

    table = pd.DataFrame(
        {"case": ["cut_in", "wet_patch"], "controller": ["acc", "ploeg"], "min_gap_m_lag": [3.21, 5.0],
         "only_detailed_collides": [False, True]}
    )  # fmt: skip
    text = document(table)
    assert "| cut_in | acc | 3.21 | False |" in text
    assert text.endswith("Runs that collide on the detailed plant but not on the lag plant: 1: wet_patch with ploeg.\n")


def test_the_mpc_reports_template_is_shipped():
    from cacc_mpc.reports import mpc

    assert mpc.TEMPLATE == markdown.template_path("mpc.md")


def test_neither_the_package_nor_the_scripts_import_benchmarks_or_scripts():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    offenders = [
        str(p.relative_to(root))
        for folder in ("cacc_mpc", "scripts")
        for p in (root / folder).rglob("*.py")
        if any(
            line.lstrip().startswith(("from benchmarks", "import benchmarks", "from scripts", "import scripts"))
            for line in p.read_text(encoding="utf-8").splitlines()
        )
    ]
    assert offenders == []


@pytest.mark.slow
def test_docs_paper_reproduction_regenerates_the_shipped_page(tmp_path):
    # about a minute: every number of docs/paper_reproduction.md comes back
    from pathlib import Path

    from cacc_mpc.cli import main

    assert main(["docs", "paper_reproduction", "--out", str(tmp_path), "--quiet"]) == 0
    shipped = Path(__file__).resolve().parent.parent / "docs" / "paper_reproduction.md"
    assert (tmp_path / "paper_reproduction.md").read_text(encoding="utf-8") == shipped.read_text(encoding="utf-8")


def test_plant_comparison_through_the_sweep_matches_single_runs(monkeypatch):
    from cacc_mpc import scenarios
    from cacc_mpc.reports import plant_comparison as pc

    monkeypatch.setattr(
        pc, "CASES", {"cut_in": lambda c, p: scenarios.cut_in(c, plant=p, duration_s=3.0, cut_in_time_s=1.0)}
    )
    monkeypatch.setattr(pc, "CONTROLLERS", ("acc", "ctg"))
    table = pc.comparison_table(executor="serial")
    assert list(table["controller"]) == ["acc", "ctg"]
    for row in table.itertuples():
        for plant in pc.PLANTS:
            single = pc.run_case("cut_in", row.controller, plant)
            assert getattr(row, f"min_gap_m_{plant}") == single["min_gap_m"]
            assert getattr(row, f"max_decel_mps2_{plant}") == single["max_decel_mps2"]
            assert bool(getattr(row, f"collided_{plant}")) == single["collided"]
    assert not table["only_detailed_collides"].any()


def test_degraded_modes_through_the_sweep_keep_the_collision_record(monkeypatch):
    # the ACC, blind from 25 s while the stop-and-go leader brakes, coasts into car 0 (the
    # table's window, cut at 30 s)
    import math

    from cacc_mpc.faults import RadarDropout
    from cacc_mpc.reports import degraded_modes as dm
    from cacc_mpc.result import Collision

    window = ("stop-and-go", {"faults": (RadarDropout(1, 25.0, 46.0),), "duration_s": 30.0})
    monkeypatch.setattr(dm, "WINDOWS", {"blind": window})
    (swept,) = dm._sweep(dm.window_run, {"window": ["blind"], "controller": ["acc"]}, executor="serial", progress=False)
    direct = dm.measure(("acc", *window))
    assert isinstance(swept["collision"], Collision) and swept["collision"].follower == 1
    assert math.isnan(swept.pop("max_cmd_behind_stopped_mps2")) and math.isnan(
        direct.pop("max_cmd_behind_stopped_mps2")
    )
    assert swept == direct
    assert dm.cell(swept) == "**collision** (car 1, 27.7 s)"  # as in docs/degraded_modes.md


# --- the MPC report's ensembles, steady time gap, comfort–spacing and time-gap search --------


def test_mpc_ensemble_tables_match_direct_runs():
    import dataclasses

    import numpy as np

    from cacc_mpc import metrics, simulate
    from cacc_mpc.reports import mpc
    from cacc_mpc.studies import NamedRun

    runs = {
        "stop": NamedRun("stop", "braking_to_standstill", "braking", (("n_vehicles", 3), ("mu", 0.3))),
        "osc": NamedRun("osc", "paper_oscillation", "oscillation", (("period_s", 10.0), ("n_vehicles", 3))),
    }
    table = mpc.ensemble_runs(
        runs, ("ploeg",), 2, scenario_fields={"duration_s": 170.0}, window_s=(130.0, 170.0), executor="serial",
        progress=False,
    )  # fmt: skip
    assert table["run"].tolist() == ["stop", "stop", "osc", "osc"] and table["seed"].tolist() == [0, 1, 0, 1]
    safety, string = mpc.safety_table(table), mpc.string_table(table)
    gaps, l2, hits = [], [], 0
    for seed in (0, 1):
        r = simulate(dataclasses.replace(runs["stop"].scenario("ploeg", 0.6, duration_s=170.0), seed=seed))
        gaps.append(float(np.nanmin(r.gap_m[1:])))
        hits += r.collided
        o = simulate(dataclasses.replace(runs["osc"].scenario("ploeg", 0.6, duration_s=170.0), seed=seed))
        l2.append(float(np.nanmax(metrics.string_gain(o, window_s=(130.0, 170.0)))))
    row = safety.iloc[0]
    assert row["min_gap_min_m"] == min(gaps)
    assert row["min_gap_p5_m"] == pytest.approx(min(gaps) + 0.05 * (max(gaps) - min(gaps)))
    # Ploeg at h = 0.6 s does not stop behind a full braking at μ = 0.3: 2 of 2 collide, the
    # interval [0.025^(1/2), 1] = [0.158, 1]
    assert hits == 2 and row["collisions [95 % CI]"] == "2/2 [0.158, 1.000]"
    assert string.iloc[0]["l2_worst"] == max(l2) and string.iloc[0]["l2_mean"] == pytest.approx(np.mean(l2))
    assert "ploeg: collisions [95 % CI]" in mpc._safety_markdown(safety)


def test_mpc_effective_time_gap_of_a_constant_time_gap_law_is_its_h():
    from cacc_mpc import simulate
    from cacc_mpc.reports import mpc

    table = mpc.effective_time_gap_table((90.0,), (0.5,), controller="ctg", executor="serial", progress=False)
    direct = mpc._steady_gap(simulate(mpc.steady_following("ctg", speed_kmh=90.0, mu=0.5)))
    assert table.loc[0, "effective_h_s"] == direct["effective_time_gap_s"]
    # started at its equilibrium behind a constant-speed leader the CTG law stays there
    assert table.loc[0, "nominal_h_s"] == 1.1
    assert table.loc[0, "effective_h_s"] == pytest.approx(1.1, abs=1e-3)


def test_mpc_comfort_spacing_point_and_figure(tmp_path):
    import numpy as np

    from cacc_mpc import metrics, scenarios, simulate
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.reports import mpc

    fields = {"n_vehicles": 3, "duration_s": 215.0}
    table = mpc.comfort_spacing_table(
        (5.0,), (3.0,), (20.0,), others=("ploeg",), scenario_fields=fields, executor="serial", progress=False
    )
    assert table["controller"].tolist() == ["mpc", "ploeg"] and table["default"].tolist() == [True, False]
    r = simulate(scenarios.paper_oscillation(20.0, MPCConfig(), **fields))
    mask = r.window_mask((130.0, 210.0))
    error = metrics.spacing_error_m(r)[-1, mask]
    assert table.loc[0, "rms_accel_mps2"] == pytest.approx(np.sqrt(np.mean(r.accel_mps2[-1, mask] ** 2)), rel=1e-12)
    assert table.loc[0, "rms_spacing_error_m"] == pytest.approx(np.std(error), rel=1e-12)
    assert table.loc[0, "mean_spacing_error_m"] == pytest.approx(np.mean(error), rel=1e-12)
    figure = mpc.comfort_spacing_figure(table)
    assert figure.axes[0].get_xlabel().endswith("[m]") and figure.axes[0].get_ylabel().endswith("[m/s²]")
    figure.savefig(tmp_path / "f.png")


def test_mpc_study_markdown_puts_bursts_beside_the_papers_loss():
    import pandas as pd

    from cacc_mpc.reports import mpc

    study = pd.DataFrame(
        {
            "controller": ["mpc", "mpc"],
            "latency_s": [0.02, 0.02],
            "loss": [0.1, 0.1],
            "loss_model": ["delay", "gilbert_elliott"],
            "time_gap_s": [0.5, 0.7],
            "why": ["l2 gain 1.01 at T=20 s", "collision at mu=0.8"],
        }
    )
    text = mpc.study_markdown(study)
    assert text.splitlines()[0] == (
        "| latency_ms | loss_pct | mpc | mpc bursts | mpc: fails below by | mpc bursts: fails below by |"
    )
    assert "| 20 | 10 | 0.5 | 0.7 | l2 gain 1.01 at T=20 s | collision at mu=0.8 |" in text
    assert "| mpc |" in mpc.study_markdown(study.iloc[:1].drop(columns="loss_model"))  # an old cached table


@pytest.mark.slow
def test_mpc_smallest_passing_time_gap_through_the_sweep_agrees_with_passes(tmp_path):
    from cacc_mpc.reports import mpc

    grid = (0.3, 1.2)
    found = mpc.smallest_passing_time_gap("ploeg", 0.02, 0.01, grid, cache_dir=tmp_path)
    channel = mpc.study_channel(0.02, 0.01)
    verdicts = [mpc.passes("ploeg", h, channel) for h in grid]
    expected = 0.3 if verdicts[0][0] else (1.2 if verdicts[1][0] else float("inf"))
    assert found["time_gap_s"] == expected
    assert found["why"] == (
        "below the grid" if verdicts[0][0] else verdicts[0][1] if verdicts[1][0] else verdicts[1][1]
    )


def test_mpc_report_counts_its_runs():
    from cacc_mpc.reports import mpc

    counts = mpc.run_count(20)
    # (4 tuning + 57 validation runs: 43 brakings, 18 oscillations) × 3 controllers, the
    # brakings × 20 seeds, the oscillations × 5 (its default); the weight grid 3 × 3 and two
    # other laws in two oscillations; 43 brakings × 2 reference laws with their AEB × 5 seeds;
    # 2 leaders × 3 speeds × 4 μ; 3 controllers × 4 latencies × 3 losses × 2 loss models = 72
    # searches of at most ⌈log2(19 + 1)⌉ + 1 = 6 rounds of 4 runs
    assert counts == {
        "ensemble": 3 * (43 * 20 + 18 * 5),
        "comfort_spacing": 22,
        "equal_authority": 43 * 2 * 5,
        "effective_time_gap": 24,
        "time_gap_study_at_most": 1728,
        "single_runs": 6,
        "radar_only_stops": 16,  # 2 radar-only gaps × 4 μ × 2 speeds
        "radar_noise": 80,  # V2V on/off × 4 range-rate noises × 2 laws × 5 seeds
        "cpu_time": 7,  # 3 rounds of the MPC and the CTG run, one warm-up
    }
    assert mpc.run_count(2, oscillation_seeds=2)["ensemble"] == 3 * 61 * 2


def test_mpc_passes_batch_gives_the_reasons_of_passes_in_its_order(monkeypatch):
    import math

    import pandas as pd

    from cacc_mpc.reports import mpc

    # per point: braking 0.8, braking 0.5, oscillation T = 40 s, T = 20 s
    statuses = ["ok"] * 4 + ["ok", "collision", "collision", "ok"] + ["ok"] * 4
    l2 = [math.nan, math.nan, 0.99, 1.0] * 2 + [math.nan, math.nan, 0.98, 0.97]
    linf = [math.nan, math.nan, 0.99, 1.0] * 2 + [math.nan, math.nan, 0.99, 1.0213]
    seen = {}

    def fake(cases, **options):
        seen["cases"] = cases
        return pd.DataFrame({"case": range(12), "status": statuses, "l2_gain": l2, "linf_gain": linf})

    monkeypatch.setattr(mpc, "run_scenarios", fake)
    points = [(("mpc", 0.02, 0.01, "delay"), h) for h in (0.4, 0.5)] + [(("mpc", 0.02, 0.01, "gilbert_elliott"), 0.6)]
    assert mpc.passes_batch(points) == [
        (True, ""),
        (False, "collision at mu=0.5"),
        (False, "linf gain 1.0213 at T=20 s"),
    ]
    cases = seen["cases"]
    assert [c.name for c in cases[:4]] == ["paper_braking", "paper_braking", "paper_oscillation", "paper_oscillation"]
    assert cases[1].road.mu == 0.5 and cases[3].leader.profile.period_s == 20.0
    assert cases[4].followers[0].controller.time_gap_s == 0.5
    assert cases[8].channel.loss_model == "gilbert_elliott" and cases[0].channel.loss_model == "delay"
