"""The command line: what it writes equals what the library computes; bad input is one line."""

from __future__ import annotations

import errno
import functools
import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cacc_mpc
from cacc_mpc import metrics, paper, scenarios
from cacc_mpc.cli import EXIT_COLLISION, main
from cacc_mpc.reports import main_job
from cacc_mpc.reports import paper_reproduction as report
from cacc_mpc.studies import paper_runs


@functools.cache
def wet_collision():
    """The collision of the h_mod-in-gains CACC in the wet braking, computed by the library."""
    return metrics.collision_table(cacc_mpc.simulate(scenarios.paper_braking(0.5, "cacc_h_mod_gains"))).iloc[0]


def test_run_writes_the_library_metrics_and_plot(tmp_path, capsys):
    rc = main(
        ["run", "paper_braking", "--controller", "ctg", "--time-gap-s", "1.2", "--mu", "0.5", "--out", str(tmp_path)]
    )
    assert rc == 0
    table = pd.read_csv(tmp_path / "metrics.csv")
    expected = metrics.summarize(cacc_mpc.simulate(scenarios.paper_braking(0.5, "ctg", 1.2)))
    np.testing.assert_allclose(table["min_gap_m"].iloc[1:], expected["min_gap_m"].iloc[1:], rtol=1e-12)
    np.testing.assert_allclose(table["max_decel_mps2"], expected["max_decel_mps2"], rtol=1e-12)
    assert (tmp_path / "overview.png").stat().st_size > 10_000
    frame = pd.read_parquet(tmp_path / "result.parquet")  # the default files: result.npz and result.parquet
    assert "gap_m" in frame.columns
    loaded = cacc_mpc.Result.load(tmp_path / "result.npz")
    np.testing.assert_array_equal(loaded.gap_m, cacc_mpc.simulate(scenarios.paper_braking(0.5, "ctg", 1.2)).gap_m)
    assert not (tmp_path / "result.csv").exists()
    assert "wall time" in capsys.readouterr().out


def test_variant_controller_and_its_collision(tmp_path, capsys):
    # h_mod also in the Winner gains, wet braking: the first follower hits the leader
    # (the same run as the reproduction report's); a collided run exits with status 3
    argv = ["run", "paper_braking", "--controller", "cacc_h_mod_gains", "--mu", "0.5", "--out", str(tmp_path)]
    assert main(argv) == EXIT_COLLISION == 3
    hit = wet_collision()
    out = capsys.readouterr().out
    assert f"vehicle 1 at {hit.time_s:.2f} s at {hit.impact_speed_mps:.2f} m/s" in out
    table = pd.read_csv(tmp_path / "metrics.csv")
    assert table["collided"].tolist() == [False, True, False]
    assert not table["complete"].any()
    # the CACC's diagnostics are columns of result.parquet
    frame = pd.read_parquet(tmp_path / "result.parquet")
    assert {"ttc_inv_lead_1ps", "range_rate_mod_mps", "braking_distance_m", "time_gap_mod_s"} <= set(frame.columns)


def test_existing_outputs_need_force_and_plant_option(tmp_path, capsys, monkeypatch):
    # a 5 s braking run on the detailed plant, twice: the second needs --force
    from cacc_mpc import scenarios

    short = scenarios.make_scenario
    monkeypatch.setattr(scenarios, "make_scenario", lambda name, **kw: short(name, duration_s=5.0, **kw))
    argv = ["run", "paper_braking", "--controller", "acc", "--plant", "detailed", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert np.isfinite(cacc_mpc.Result.load(tmp_path / "result.npz")["gear"]).any()
    before = (tmp_path / "metrics.csv").stat().st_mtime_ns
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "already holds result.npz, result.parquet, metrics.csv, overview.png, scenario.toml; pass --force" in err
    assert (tmp_path / "metrics.csv").stat().st_mtime_ns == before  # nothing overwritten
    assert main([*argv, "--force"]) == 0
    assert main(["run", "paper_braking", "--plant", "beetle", "--out", str(tmp_path / "b")]) == 2
    assert "plant must be one of" in capsys.readouterr().err


def test_period_reaches_the_oscillation(tmp_path, monkeypatch):
    # a short 2-car run; at t = 130 + T/4 = 132.5 s the leader is at the top of its sine,
    # 80 + 4 km/h, with T = 10 s (with the default T = 40 s it would be 80 + 4 sin(π/8))
    short = lambda **kw: scenarios.paper_oscillation(n_vehicles=2, duration_s=210.0, **kw)  # noqa: E731
    monkeypatch.setitem(scenarios.SCENARIOS, "paper_oscillation", short)
    argv = ["run", "paper_oscillation", "--controller", "ctg", "--period-s", "10", "--format", "csv"]
    argv += ["--out", str(tmp_path)]
    assert main(argv) == 0
    frame = pd.read_csv(tmp_path / "result.csv")
    leader = frame[(frame["vehicle"] == 0) & np.isclose(frame["time_s"], 132.5)]
    assert leader["speed_mps"].iloc[0] == pytest.approx(84.0 / 3.6, abs=1e-9)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "paper_braking", "--controller", "ctg", "--mu", "2.0"], "mu"),
        (["run", "paper_braking", "--controller", "nope"], "--controller must be one of acc, "),
        (["run", "paper_braking", "--period-s", "20"], "--period-s applies to paper_oscillation only"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert "ControllerConfig" not in err and "Traceback" not in err


def test_unknown_controller_lists_every_registered_name(tmp_path, capsys):
    assert main(["run", "paper_braking", "--controller", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert all(name in err for name in cacc_mpc.controllers.available_controllers())
    assert main(["controllers", "--names"]) == 0
    assert capsys.readouterr().out.split() == cacc_mpc.controllers.available_controllers()
    assert main(["controllers"]) == 0  # one line each: name, default h, what it is
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == cacc_mpc.controllers.available_controllers()
    ploeg = next(line for line in lines if line.startswith("ploeg "))
    assert "h = 0.7  s  steady gap/v at 90 km/h 0.78 s" in ploeg and "Ploeg" in ploeg  # (2 + 0.7 * 25) / 25


def test_a_mistyped_name_gets_a_did_you_mean(tmp_path, capsys):
    assert main(["run", "paper_braking", "--controller", "ploge", "--out", str(tmp_path)]) == 2
    assert "got 'ploge' (did you mean 'ploeg'?)" in capsys.readouterr().err
    with pytest.raises(cacc_mpc.ConfigError, match=r"got 'cut_inn' \(did you mean 'cut_in'\?\)"):
        scenarios.make_scenario("cut_inn")
    with pytest.raises(cacc_mpc.ConfigError, match=r"got 'mcp' \(did you mean 'mpc'\?\)"):
        cacc_mpc.controllers.controller_config("mcp")
    with pytest.raises(cacc_mpc.ConfigError, match=r"got 'zzzz'$"):  # nothing close: no guess
        cacc_mpc.controllers.controller_config("zzzz")


@pytest.mark.parametrize("command", [["reproduce"], ["run", "paper_braking"]])
def test_unwritable_out_is_found_before_any_run(tmp_path, capsys, monkeypatch, command):
    def no_runs(*args, **kwargs):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(paper_runs, "run_jobs", no_runs)
    monkeypatch.setattr(cacc_mpc.simulation, "simulate", no_runs)
    (tmp_path / "a_file").write_text("x")
    assert main([*command, "--out", str(tmp_path / "a_file" / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cacc-mpc: error: --out") and "cannot be written" in err and err.count("\n") == 1


def test_missing_template_is_found_before_any_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(paper_runs, "run_jobs", lambda *a, **k: pytest.fail("ran before checking the template"))
    argv = ["reproduce", "--out", str(tmp_path), "--doc", str(tmp_path / "r.md"), "--template", str(tmp_path / "no")]
    assert main(argv) == 2
    assert "--doc needs the report template" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cacc-mpc {cacc_mpc.__version__}"


def test_reproduce_shows_progress_and_writes_both_tables(tmp_path, capsys, monkeypatch):
    # the wet braking only, with the ACC, the h_mod-in-gains CACC and a handover variant:
    # one progress line per run, every follower in followers.csv, and the collided run has
    # an outcome and no figures
    monkeypatch.setattr(paper_runs, "RUNS", {"braking_mu0.5": paper_runs.RUNS["braking_mu0.5"]})
    monkeypatch.setattr(paper, "CONTROLLERS", (("cacc_h_mod_gains", "cacc_h_mod_gains", 0.6, {}),))
    monkeypatch.setattr(paper, "BRAKING_VARIANTS", (("acc_spacing_to_parabolic", "acc_spacing_to_parabolic", 1.1, {}),))
    monkeypatch.setattr(paper, "COMPARED", (("mpc", "mpc", 0.6, {}),))
    assert main(["reproduce", "--out", str(tmp_path), "--workers", "1"]) == 0
    specs = paper.controllers_for("braking_mu0.5", paper.COMPARED)
    err = capsys.readouterr().err.splitlines()
    expected = [f"[{i}/{len(specs)}] done braking_mu0.5 {label} h={h} s" for i, (label, _, h, _) in enumerate(specs, 1)]
    assert err[: len(specs)] == expected
    table = pd.read_csv(tmp_path / "reproduction.csv")
    followers = pd.read_csv(tmp_path / "followers.csv")
    assert len(table) == len(specs) and len(followers) == 2 * len(specs)
    hit = wet_collision()
    collided = table[table["controller"] == "cacc_h_mod_gains"].iloc[0]
    assert collided["outcome"] == f"car 1 hits car 0 at {hit.time_s:.2f} s at {hit.impact_speed_mps:.2f} m/s"
    assert math.isnan(collided["min_gap_worst_m"]) and math.isnan(collided["rms_accel_last_mps2"])
    assert followers[followers["controller"] == "cacc_h_mod_gains"]["min_gap_m"].isna().all()
    figures = {"braking_mu0.5.png", "tfc.png", "acc_range_plane.png", "mpc_solve_time.png"}
    assert {p.name for p in tmp_path.glob("*.png")} == figures


@pytest.mark.slow
def test_reproduce_writes_the_report_from_the_runs(tmp_path):
    """The full reproduction (≈ 50 s): the report holds the measured values, not typed ones."""
    doc = tmp_path / "paper_reproduction.md"
    assert main(["reproduce", "--out", str(tmp_path), "--doc", str(doc), "--quiet"]) == 0
    table = pd.read_csv(tmp_path / "reproduction.csv")
    followers = pd.read_csv(tmp_path / "followers.csv")
    n_runs = sum(len(paper.controllers_for(run, paper.COMPARED)) for run in paper_runs.RUNS)
    assert len(table) == n_runs
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(main_job.FIGURES)
    text = doc.read_text(encoding="utf-8")
    assert "${" not in text
    # numbers of the tables, as the command measured them, are in the report
    acc = table[(table["run"] == "oscillation_T40") & (table["controller"] == "acc") & (table["time_gap_s"] == 1.1)]
    assert f"{acc['rms_accel_last_steady_mps2'].iloc[0]:.3f} m/s²" in text
    first = followers[
        (followers["run"] == "braking_mu0.8") & (followers["controller"] == "cacc") & (followers["car"] == 1)
    ]
    assert f"{first['min_gap_m'].iloc[0]:.4g}" in text
    for _, row in table[~table["complete"]].iterrows():
        assert row["outcome"] in text


# --- checks before the work, and what a failed or interrupted command leaves ----------------


def _no_work(monkeypatch):
    """Make every expensive step fail the test: the checks must come before them."""
    from cacc_mpc import bench

    def ran(*args, **kwargs):
        pytest.fail("ran before checking the input")

    monkeypatch.setattr(paper_runs, "run_jobs", ran)
    monkeypatch.setattr(cacc_mpc.simulation, "simulate", ran)
    monkeypatch.setattr(bench, "recorded_steps", ran)
    monkeypatch.setattr(bench, "bench_table", ran)


def _one_line(capsys, *words):
    err = capsys.readouterr().err
    assert err.startswith("cacc-mpc: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert all(w in err for w in words), err
    return err


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("Result: ${no_such_value} m\n", ("placeholders the report does not fill: no_such_value",)),
        ("Costs $5 per ${braking_table}\n", ("invalid placeholder '$5 per ${bra'", "on line 1", "$$")),
    ],
)
def test_a_bad_template_placeholder_is_found_before_any_run(tmp_path, capsys, monkeypatch, text, words):
    _no_work(monkeypatch)
    template = tmp_path / "t.md"
    template.write_text(text, encoding="utf-8")
    argv = ["reproduce", "--out", str(tmp_path), "--doc", str(tmp_path / "r.md"), "--template", str(template)]
    assert main(argv) == 2
    _one_line(capsys, str(template), *words)
    # the shipped template passes the check
    assert report.check_template(report.REPORT_TEMPLATE) == report.template_placeholders()


TEMPLATE_SCRIPT = """
import resource, sys
limit = 4 * 1024**3  # an unbounded read fails here rather than taking the machine's memory
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
import cacc_mpc.studies.paper_runs as runs
def ran(*args, **kwargs):
    raise SystemExit("ran before checking the template")
runs.run_jobs = ran
from cacc_mpc.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("kind", ["/dev/zero", "fifo", "fifo with --doc"])
def test_a_template_that_is_not_a_regular_file_is_refused_before_any_run(tmp_path, kind):
    # /dev/zero has no end (read whole: MemoryError) and a FIFO without a writer blocks the
    # read for ever: both are refused in one line, exit 2, before the runs. In a subprocess
    # with a memory limit and a timeout, so that a regression fails instead of hanging.
    template = Path("/dev/zero") if kind == "/dev/zero" else tmp_path / "template.md"
    if kind != "/dev/zero":
        os.mkfifo(template)
    argv = ["reproduce", "--out", str(tmp_path / "out"), "--template", str(template)]
    if kind.endswith("--doc"):
        argv += ["--doc", str(tmp_path / "report.md")]
    root = str(Path(cacc_mpc.__file__).resolve().parent.parent)
    run = subprocess.run(
        [sys.executable, "-c", TEMPLATE_SCRIPT, *argv],
        capture_output=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": root},
    )
    err = run.stderr.decode()
    assert run.returncode == 2, err
    assert err == (
        f"cacc-mpc: error: the report template {str(template)!r} is not a regular file "
        "(a FIFO, a device or a socket); give a Markdown file\n"
    )


def test_a_template_larger_than_the_bound_is_refused(tmp_path, capsys, monkeypatch):
    from cacc_mpc.reports.markdown import MAX_TEMPLATE_BYTES

    _no_work(monkeypatch)
    big = tmp_path / "big.md"
    big.write_bytes(b"x" * (MAX_TEMPLATE_BYTES + 1))
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--template", str(big)]) == 2
    _one_line(capsys, str(big), f"is larger than {MAX_TEMPLATE_BYTES} bytes")
    big.write_bytes(b"x" * MAX_TEMPLATE_BYTES)  # at the bound: read (and checked: no placeholders is fine)
    assert report.check_template(big) == set()


@pytest.mark.parametrize("option", ["--json", "--markdown"])
def test_bench_output_that_is_a_folder_is_found_before_the_bench(tmp_path, capsys, monkeypatch, option):
    _no_work(monkeypatch)
    assert main(["bench", option, str(tmp_path), "--quiet"]) == 2
    _one_line(capsys, f"{option} {str(tmp_path)!r} is a folder")
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--doc", str(tmp_path)]) == 2
    _one_line(capsys, f"--doc {str(tmp_path)!r} is a folder")


def test_bench_with_an_unknown_solver_lists_the_installed_ones(capsys, monkeypatch):
    from cacc_mpc.controllers.mpc.solvers import installed_qpsolvers

    _no_work(monkeypatch)
    assert main(["bench", "--solver", "daqp", "bogus", "--quiet"]) == 2
    err = _one_line(capsys, "--solver 'bogus' is not installed", "floor")
    assert all(name in err for name in installed_qpsolvers())
    with pytest.raises(cacc_mpc.errors.ConfigError, match="bogus"):
        cacc_mpc.bench.rows_for(10, ("bogus",))


def test_an_out_path_that_is_not_utf8_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    out = os.fsdecode(os.fsencode(str(tmp_path)) + b"/out\xff")
    assert main(["run", "paper_braking", "--out", out]) == 2
    _one_line(capsys, "--out", "out\\udcff", "is not a valid UTF-8 path")
    assert list(tmp_path.iterdir()) == []  # not even the folder was made
    assert main(["bench", "--json", out + ".json", "--quiet"]) == 2
    _one_line(capsys, "--json", "is not a valid UTF-8 path")


@pytest.fixture
def five_second_runs(monkeypatch):
    short = scenarios.make_scenario
    monkeypatch.setattr(scenarios, "make_scenario", lambda name, **kw: short(name, duration_s=5.0, **kw))


def test_an_output_name_taken_by_a_folder_is_found_before_the_run(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    (tmp_path / "metrics.csv").mkdir()
    assert main(["run", "paper_braking", "--out", str(tmp_path), "--force"]) == 2
    _one_line(capsys, "holds metrics.csv, which is not a regular file")


def test_force_with_a_failing_output_leaves_the_earlier_run_whole(tmp_path, capsys, monkeypatch, five_second_runs):
    import cacc_mpc.plotting

    argv = ["run", "paper_braking", "--controller", "acc", "--out", str(tmp_path)]
    assert main(argv) == 0
    earlier = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert sorted(earlier) == ["metrics.csv", "overview.png", "result.npz", "result.parquet", "scenario.toml"]

    def disk_full(result):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cacc_mpc.plotting, "plot_overview", disk_full)  # the last output fails
    capsys.readouterr()
    assert main(["run", "paper_braking", "--controller", "ctg", "--out", str(tmp_path), "--force"]) == 2
    _one_line(capsys, "No space left on device", "nothing in it was changed")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == earlier  # no mix, no staging folder left


FSIZE_SCRIPT = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit then fails with EFBIG
from cacc_mpc import paper
from cacc_mpc.studies import paper_runs
paper_runs.RUNS = {"braking_mu0.5": paper_runs.RUNS["braking_mu0.5"]}
paper.CONTROLLERS, paper.BRAKING_VARIANTS, paper.COMPARED = (("acc", "acc", 1.1, {}),), (), (("ctg", "ctg", 1.1, {}),)
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot  # its caches written before the limit
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from cacc_mpc.cli import main
sys.exit(main(sys.argv[2:]))
"""
SWEEP_ARGV = ["sweep", "paper_oscillation", "--grid", "duration_s=5", "--grid", "n_vehicles=3", "--executor", "serial"]


@pytest.mark.parametrize("command", ["reproduce", "sweep"])
def test_force_under_a_file_size_limit_leaves_the_earlier_outputs_whole(tmp_path, capsys, monkeypatch, command):
    # an earlier run fills --out; the same command with --force and other runs, under a file-size
    # limit (RLIMIT_FSIZE, the probe's case) that cuts every figure: --out is left exactly as it
    # was, with no truncated file, no table of the new run beside the old figures and no
    # staging folder (before: 4 new tables, a PNG cut at the limit and the old figures)
    out = tmp_path / "out"
    if command == "reproduce":
        monkeypatch.setattr(paper_runs, "RUNS", {"braking_mu0.5": paper_runs.RUNS["braking_mu0.5"]})
        monkeypatch.setattr(paper, "CONTROLLERS", (("acc", "acc", 1.1, {}),))
        monkeypatch.setattr(paper, "BRAKING_VARIANTS", ())
        monkeypatch.setattr(paper, "COMPARED", ())
        first = ["reproduce", "--out", str(out), "--workers", "1", "--quiet"]
        again = [*first, "--force"]  # the script adds the CTG law: other tables
    else:
        grid = ["--metric", "min_gap_m", "--quiet", "--no-cache", "--out", str(out)]
        first = [*SWEEP_ARGV, "--grid", "controller.time_gap_s=0.8,1.2", *grid]
        again = [*SWEEP_ARGV, "--grid", "controller.time_gap_s=0.8,1.0,1.2", *grid, "--force"]
    assert main(first) == 0
    capsys.readouterr()
    earlier = {p.name: p.read_bytes() for p in out.iterdir()}
    limit = 16_384
    figures = [name for name in earlier if name.endswith(".png")]
    assert figures and all(len(earlier[name]) > limit for name in figures)  # every figure is cut
    root = str(Path(cacc_mpc.__file__).resolve().parent.parent)
    run = subprocess.run(
        [sys.executable, "-c", FSIZE_SCRIPT, str(limit), *again],
        capture_output=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": root},
    )
    err = run.stderr.decode()
    assert run.returncode == 2, err
    assert err.startswith("cacc-mpc: error: --out") and err.count("\n") == 1, err
    assert "File too large" in err and "nothing in it was changed" in err, err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == earlier


def test_a_failed_move_says_which_files_are_from_which_run(tmp_path, capsys, monkeypatch, five_second_runs):
    argv = ["run", "paper_braking", "--controller", "acc", "--out", str(tmp_path)]
    assert main(argv) == 0
    replace = os.replace

    def fail_on_metrics(src, dst):
        if str(dst).endswith("metrics.csv"):
            raise OSError(errno.EIO, "Input/output error")
        replace(src, dst)

    monkeypatch.setattr(cacc_mpc.cli_support.os, "replace", fail_on_metrics)
    capsys.readouterr()
    assert main([*argv, "--force"]) == 2
    err = _one_line(capsys, "moving metrics.csv into place failed (Input/output error)")
    assert (
        "from this run: result.npz, result.parquet; still from the earlier run: metrics.csv, overview.png, "
        "scenario.toml" in err
    )
    (stage,) = tmp_path.glob(".cacc-mpc-run-*")
    assert sorted(p.name for p in stage.iterdir()) == ["metrics.csv", "overview.png", "scenario.toml"]


def test_ctrl_c_exits_130_with_one_line(tmp_path):
    # a subprocess whose run blocks; SIGINT once it is inside the run
    script = (
        "import sys, time\n"
        "import cacc_mpc.simulation\n"
        "def blocked(*a, **k):\n"
        "    print('running', flush=True)\n"
        "    time.sleep(60)\n"
        "cacc_mpc.simulation.simulate = blocked\n"
        "from cacc_mpc.cli import main\n"
        f"sys.exit(main(['run', 'paper_braking', '--out', {str(tmp_path)!r}]))\n"
    )
    root = str(Path(cacc_mpc.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": root}
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        assert proc.stdout.readline() == b"running\n"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.decode() == "cacc-mpc: interrupted\n"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_stops_reproduce_and_its_workers_at_once(tmp_path):
    # reproduce on two worker processes, in a session of its own; once the first of its 41 runs
    # is done, SIGINT to the command alone (kill -INT, a CI runner or an IDE stopping it; a
    # terminal's Ctrl-C reaches the workers too). The pool is stopped, not waited for (the 40
    # runs left take about a minute on two cores): exit 130 with one line, no worker left in
    # the group, no --out folder left behind. The timeout bounds a hang; it is not a timing check.
    root = str(Path(cacc_mpc.__file__).resolve().parent.parent)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "cacc_mpc", "reproduce", "--out", str(out), "--workers", "2"]
    env = {**os.environ, "PYTHONPATH": root}
    proc = subprocess.Popen(
        command, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        assert proc.stderr.readline().startswith(b"[1/")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        with pytest.raises(ProcessLookupError):  # every worker has ended with it
            os.killpg(proc.pid, 0)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    assert proc.returncode == 130
    lines = err.decode().splitlines()
    assert lines[-1] == "cacc-mpc: interrupted" and "Traceback" not in err.decode(), lines
    assert all(line.startswith("[") for line in lines[:-1])  # only progress lines before it
    assert not out.exists()


def test_failed_commands_leave_no_empty_folders(tmp_path):
    # --out is made before the sweep finds the bad grid name and before reproduce finds the
    # template missing; at exit neither leaves the folders it made (nor their new parents)
    script = (
        "import sys\n"
        "from cacc_mpc.cli import main\n"
        "codes = [main(['sweep', 'paper_braking', '--grid', 'no_such_name=1', '--out', 'new/sweep', '--quiet']),\n"
        "         main(['reproduce', '--out', 'rep', '--doc', 'rep.md', '--template', 'missing.md'])]\n"
        "sys.exit(10 * codes[0] + codes[1])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(cacc_mpc.__file__).resolve().parent.parent)}
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 22, done.stderr
    assert "unknown grid name(s) 'no_such_name'" in done.stderr and "missing.md" in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_created_folders_are_removed_only_when_empty(tmp_path):
    from cacc_mpc.cli_support import _remove_created_dirs, _writable_dir

    (tmp_path / "kept").mkdir()
    _writable_dir(tmp_path / "kept", "--out")  # there before: never removed
    _writable_dir(tmp_path / "a" / "b" / "c", "--out")
    _writable_dir(tmp_path / "full" / "x", "--out")
    (tmp_path / "full" / "x" / "sweep.csv").write_text("written\n")
    _remove_created_dirs()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full", "kept"]
    assert (tmp_path / "full" / "x" / "sweep.csv").read_text() == "written\n"


def test_help_says_what_the_toolbox_does(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "connected adaptive cruise control" in out and "model predictive CACC" in out
    assert "cacc-mpc reproduce --out out/" in out and "exit status: 0 done, 2 bad input" in out


def test_run_takes_the_channel_the_platoon_and_the_window_and_its_scenario_file_repeats_it(tmp_path, capsys):
    first, again = tmp_path / "first", tmp_path / "again"
    argv = ["run", "paper_oscillation", "--controller", "ctg", "--n-vehicles", "3", "--latency-s", "0.1"]
    argv += ["--loss-probability", "0.2", "--loss-model", "bernoulli", "--window-s", "130", "200", "--seed", "4"]
    assert main([*argv, "--out", str(first)]) == 0
    assert "(metrics over 130–200 s; seed 4)" in capsys.readouterr().out
    from cacc_mpc.scenario import Scenario

    sc = Scenario.from_toml(first / "scenario.toml")
    # the mean latency's distribution scaled with it: 0.1 ± 0.025 s in [0.025, 0.3] s
    assert sc.channel.latency_mean_s == 0.1 and sc.channel.latency_std_s == 0.025
    assert sc.channel.latency_max_s == pytest.approx(0.3)
    assert (sc.channel.loss_model, sc.channel.loss_probability, sc.n_vehicles, sc.seed) == ("bernoulli", 0.2, 3, 4)
    assert (
        main(["run", "--scenario", str(first / "scenario.toml"), "--window-s", "130", "200", "--out", str(again)]) == 0
    )
    assert (first / "metrics.csv").read_bytes() == (again / "metrics.csv").read_bytes()
    table = pd.read_csv(first / "metrics.csv")
    expected = metrics.summarize(cacc_mpc.simulate(sc), window_s=(130.0, 200.0))
    np.testing.assert_allclose(table["rms_accel_mps2"], expected["rms_accel_mps2"], rtol=1e-12)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--controller", "ctg"], "run needs a SCENARIO name or --scenario FILE.toml"),
        (["run", "cut_in", "--window-s", "80", "100"], r"--window-s 80 100 must lie within the run's 0 … 90 s"),
        (["run", "paper_braking", "--n-vehicles", "5"], "n_vehicles"),
        (["run", "cut_in", "--loss-probability", "1.5"], r"ChannelConfig.loss_probability must be in \[0.0, 1.0\)"),
        (["run", "cut_in", "--seed", "1", "--seeds", "0:2"], "run takes --seed 1 or --seeds '0:2', not both"),
        (["run", "cut_in", "--seeds", "a:b"], "--seeds 'a:b'"),
        (["run", "cut_in", "--seeds", "1,1"], "--seeds '1,1': seed 1 is given more than once"),
    ],
)
def test_run_options_are_checked_before_the_run(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_a_scenario_file_fixes_the_setup(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(scenarios.cut_in("ctg", duration_s=12.0).to_toml(), encoding="utf-8")
    assert main(["run", "--scenario", str(path), "--mu", "0.5", "--out", str(tmp_path / "o")]) == 2
    assert "fixes the whole setup: drop --mu" in capsys.readouterr().err
    assert main(["run", "cut_in", "--scenario", str(path), "--out", str(tmp_path / "o")]) == 2


def test_run_over_a_seed_range_writes_each_seed_and_the_spread(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(scenarios.cut_in("ctg", duration_s=12.0).to_toml(), encoding="utf-8")
    out = tmp_path / "o"
    assert main(["run", "--scenario", str(path), "--seeds", "3:5", "--format", "npz", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "(metrics over the whole run; 3 seeds)" in printed and "collisions in 0 of 3 seeds" in printed
    table = pd.read_csv(out / "metrics.csv")
    assert table["seed"].unique().tolist() == [3, 4, 5]
    from cacc_mpc.result import Result
    from cacc_mpc.scenario import Scenario

    sc = Scenario.from_toml(path)
    gaps = []
    for seed in (3, 4, 5):
        # each seed's file is the run of that seed, and its rows its metrics
        result = cacc_mpc.simulate(sc.replace(seed=seed))
        np.testing.assert_array_equal(Result.load(out / f"result_seed{seed}.npz").gap_m, result.gap_m)
        rows = table[table["seed"] == seed].reset_index(drop=True)
        np.testing.assert_allclose(rows["rms_accel_mps2"], metrics.summarize(result)["rms_accel_mps2"], rtol=1e-12)
        gaps.append(float(np.nanmin(result.gap_m[1:])))
        assert f"seed {seed}: smallest gap {gaps[-1]:.2f} m" in printed
    from cacc_mpc.plotting import mean_interval

    mean, half = mean_interval(np.array(gaps))
    assert f"smallest gap of any follower [m]: mean {mean:.4g} ± {half:.2g}" in printed
    assert Scenario.from_toml(out / "scenario.toml").seed == 3


def test_run_and_run_seeds_refuse_each_others_files_without_force(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(scenarios.cut_in("ctg", duration_s=12.0).to_toml(), encoding="utf-8")
    out = tmp_path / "o"
    seeded = ["run", "--scenario", str(path), "--seeds", "0:1", "--format", "npz", "--out", str(out)]
    single = ["run", "--scenario", str(path), "--format", "npz", "--out", str(out)]
    assert main(single) == 0
    (out / "result_seed_notes.txt").write_text("mine", encoding="utf-8")  # not a result file
    assert main(seeded) == 2  # it would remove the single run's result.npz
    assert "result.npz" in capsys.readouterr().err and (out / "result.npz").exists()
    assert main([*seeded, "--force"]) == 0
    assert not (out / "result.npz").exists() and (out / "result_seed1.npz").exists()
    assert main(single) == 2  # it would remove result_seed0/1.npz
    assert main([*single, "--force"]) == 0
    assert not list(out.glob("result_seed[0-9]*")) and (out / "result.npz").exists()
    assert (out / "result_seed_notes.txt").read_text(encoding="utf-8") == "mine"


def test_leader_lag_option(tmp_path, capsys):
    # --leader-lag-s none / plant / seconds reach the factory; anything else is refused by name
    import argparse

    from cacc_mpc.cli import _run_scenario

    def scenario(value):
        args = argparse.Namespace(
            scenario="braking_to_standstill", scenario_file=None, controller="mpc", time_gap_s=None, mu=None,
            seed=None, period_s=None, plant=None, n_vehicles=3, leader_lag_s=value, latency_s=None,
            loss_probability=None, loss_model=None,
        )  # fmt: skip
        return _run_scenario(args)

    assert scenario(None).leader.lag_s == 0.5  # the default: the followers' plant lag
    assert scenario("none").leader.lag_s is None
    assert scenario("plant").leader.lag_s == 0.5
    assert scenario("0.8").leader.lag_s == 0.8
    argv = ["run", "braking_to_standstill", "--leader-lag-s", "soon", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "--leader-lag-s must be none, plant or a lag in seconds, got 'soon'" in capsys.readouterr().err
