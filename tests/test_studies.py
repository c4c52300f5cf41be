"""Parameter studies: grid names, sweeps on every executor, the run cache, the CLI, the studies."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios, stability, studies
from cacc_mpc.cli import main
from cacc_mpc.constants import kmh_to_mps
from cacc_mpc.errors import ConfigError
from cacc_mpc.studies import GridSpec, SweepInterrupted, parse_values, sweep
from cacc_mpc.studies.builtin import smallest_passing

SHORT = 5.0
"""Duration [s] of the runs that only have to exist."""

# --- metric callables used by the tests (module level: picklable for the process pool) ------

CALLS: list[float] = []


def followers_time_gaps(result: cacc_mpc.Result) -> dict[str, float]:
    """The time gap of every follower as the simulation saw it, and the first initial gap."""
    gaps = result.metadata["time_gap_s"][1:]
    return {"h_min": min(gaps), "h_max": max(gaps), "gap0_m": float(result.gap_m[1, 0])}


def counting(result: cacc_mpc.Result) -> dict[str, float]:
    CALLS.append(result.metadata["time_gap_s"][1])
    return {"h": result.metadata["time_gap_s"][1]}


def failing_at_0p8(result: cacc_mpc.Result) -> dict[str, float]:
    h = result.metadata["time_gap_s"][1]
    if h == 0.8:
        raise RuntimeError("metric failed on purpose at h = 0.8 s")
    return {"h": h}


def kill_once(result: cacc_mpc.Result) -> dict[str, float]:
    """Logs each call to $STUDY_CALLS; SIGKILLs its own worker at h = $STUDY_KILL_AT."""
    h = result.metadata["time_gap_s"][1]
    with open(os.environ["STUDY_CALLS"], "a", encoding="utf-8") as fh:
        fh.write(f"{h}\n")
    if os.environ.get("STUDY_KILL_AT") and h == float(os.environ["STUDY_KILL_AT"]):
        os.kill(os.getpid(), signal.SIGKILL)
    return {"h": h}


# --- grid names -------------------------------------------------------------------------------


def test_controller_time_gap_reaches_every_follower():
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=4, duration_s=SHORT)
    table = sweep(
        base, {"controller.time_gap_s": [0.6, 0.9, 1.5]}, metrics=followers_time_gaps, executor="serial", progress=False
    )
    assert table["controller.time_gap_s"].tolist() == [0.6, 0.9, 1.5]
    # the simulation saw exactly that h on all three followers
    assert table["h_min"].tolist() == [0.6, 0.9, 1.5]
    assert table["h_max"].tolist() == [0.6, 0.9, 1.5]
    # a dotted name replaces the field only: the initial gap stays the one of the ACC's 1.1 s
    assert table["gap0_m"].tolist() == pytest.approx([2.0 + 1.1 * kmh_to_mps(80.0)] * 3)
    assert (table["status"] == "ok").all() and table["error"].isna().all()


def _leader_and_first_gap(result):
    return {"leader_lag": result.metadata["leader_lag_s"], "gap0_m": float(result.gap_m[1, 0])}


def test_the_leader_lag_is_a_factory_parameter_so_the_cars_are_placed_behind_that_leader():
    # leader_lag_s goes to the factory (not a field set afterwards), which places the MPC's
    # car 1 at its credited gap behind a car that declares its lag (17.0 m at 90 km/h,
    # h = 0.6 s) and at its radar-only gap behind the lag-free leader
    from cacc_mpc.controllers import MPCConfig

    table = sweep(
        scenarios.braking_to_standstill, {"controller": ["mpc"], "n_vehicles": [2], "duration_s": [SHORT],
                                          "leader_lag_s": [None, 0.5]},
        metrics=_leader_and_first_gap, executor="serial", progress=False,
    )  # fmt: skip
    v = kmh_to_mps(90.0)
    honest = MPCConfig().equilibrium_gap_m(v, predecessor_declares_lag=False)
    assert table["leader_lag"].isna().tolist() == [True, False]
    assert table["gap0_m"].tolist() == pytest.approx([honest, MPCConfig().equilibrium_gap_m(v)])


def test_factory_time_gap_gives_the_equilibrium_gap():
    # a factory parameter goes to the factory: the initial gap is d_min + h·v of that h
    table = sweep(
        scenarios.paper_oscillation,
        {"time_gap_s": [0.6, 1.2], "n_vehicles": [3], "duration_s": [SHORT]},
        metrics=followers_time_gaps,
        seeds=(0,),
        executor="serial",
        progress=False,
        window_s=None,
    )
    v = kmh_to_mps(80.0)
    assert table["gap0_m"].tolist() == pytest.approx([2.0 + 0.6 * v, 2.0 + 1.2 * v], abs=1e-9)
    assert table["h_min"].tolist() == [0.6, 1.2]


def test_dotted_names_reach_nested_fields():
    spec = GridSpec(
        scenarios.paper_braking,
        {
            "mu": [0.5],
            "road.mu": [0.6],
            "channel.latency_mean_s": [0.05],
            "radar.dropout_probability": [0.1],
            "plant.lag_s": [0.3],
            "vehicle.set_speed_mps": [30],
            "duration_s": [12],
            "leader.profile.initial_speed_mps": [20.0],
            "controller.standstill_gap_m": [3.0],
        },
    )
    (point,) = spec.points()
    sc = spec.resolve(point, seed=4)
    assert sc.seed == 4 and sc.road.mu == 0.6  # road.mu applied after the factory's mu
    assert sc.channel.latency_mean_s == 0.05 and sc.radar.dropout_probability == 0.1
    assert sc.leader.profile.initial_speed_mps == 20.0
    assert sc.duration_s == 12.0 and isinstance(sc.duration_s, float)  # 12 stored as the float field it is
    for f in sc.followers:
        assert f.plant.lag_s == 0.3 and f.set_speed_mps == 30.0 and f.controller.standstill_gap_m == 3.0


def test_unknown_names_are_rejected_with_the_valid_list_before_any_run():
    CALLS.clear()
    with pytest.raises(ConfigError, match="unknown grid name") as err:
        sweep(scenarios.paper_braking, {"controller.time_gap": [1.0], "mu": [0.5]}, metrics=counting, progress=False)
    message = str(err.value)
    assert "'controller.time_gap'" in message
    assert "(did you mean 'controller.time_gap_s'?)" in message
    for name in ("channel.* (13)", "road.* (3)", "plant.* (3)", "time_gap_s", "mu"):  # grouped, one short line
        assert name in message
    assert CALLS == []
    with pytest.raises(ConfigError, match="seeds="):
        sweep(scenarios.paper_braking, {"seed": [1]}, progress=False)
    # a field of the MPC is a name once the MPC is in the grid, and rejected for the ACC's point
    with pytest.raises(ConfigError, match=r"controller\.horizon"):
        sweep(scenarios.paper_braking, {"controller": ["acc"], "controller.horizon": [10]}, progress=False)
    with pytest.raises(ConfigError, match="does not apply to CommercialACCConfig"):
        sweep(
            scenarios.paper_braking,
            {"controller": ["mpc", "acc"], "controller.horizon": [10]},
            metrics=counting,
            executor="serial",
            progress=False,
        )
    # a value that does not validate stops the sweep before it starts, naming the point
    with pytest.raises(ConfigError, match=r"latency_mean_s.*0\.5"):
        sweep(scenarios.paper_braking, {"channel.latency_mean_s": [0.02, 0.5]}, metrics=counting, progress=False)
    assert CALLS == []


def test_parse_values():
    assert parse_values("0.3:1.2:0.1") == [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2]
    assert parse_values("0:5") == [0, 1, 2, 3, 4, 5]
    assert parse_values("0.02,0.05,0.1") == [0.02, 0.05, 0.1]
    assert parse_values("acc,cacc") == ["acc", "cacc"]
    assert parse_values("1:2:0.4") == [1.0, 1.4, 1.8]
    for bad, why in (("1:2:0", "step"), ("1:x", "numbers"), ("2:1", "below start"), ("1,,2", "empty"), ("1:2:3:4", "")):
        with pytest.raises(ConfigError, match=f"--grid mu '{bad}'.*{why}"):
            parse_values(bad, "--grid mu")


# --- metrics, status and errors --------------------------------------------------------------


def test_default_metrics_are_the_metrics_module_over_every_follower():
    sc = scenarios.stop_and_go(controller="acc", time_gap_s=0.8, n_vehicles=4, duration_s=40.0)
    row = sweep(sc, {}, executor="serial", progress=False).iloc[0]
    result = cacc_mpc.simulate(sc)
    table = metrics.summarize(result)
    assert row["min_gap_m"] == table["min_gap_m"].iloc[1:].min()
    assert row["min_gap_vehicle"] == int(table.loc[table["min_gap_m"].iloc[1:].idxmin(), "vehicle"])
    assert row["max_decel_mps2"] == table["max_decel_mps2"].iloc[1:].max()
    assert row["rms_accel_mps2"] == table["rms_accel_mps2"].iloc[1:].max()
    assert row["rms_accel_last_mps2"] == table["rms_accel_mps2"].iloc[-1]
    assert row["max_ttc_inv_1ps"] == table["max_ttc_inv_1ps"].iloc[1:].max()
    assert row["min_ttc_s"] == pytest.approx(1.0 / row["max_ttc_inv_1ps"])
    gains = metrics.string_gain(result)
    assert row["string_gain_l2_max"] == gains.max() and row["string_gain_l2_max_from_car2"] == gains[1:].max()
    assert row["string_gain_linf_max"] == metrics.string_gain(result, norm="linf").max()
    lead_mean = float(np.mean(result.speed_mps[0]))
    assert row["tfc_vph"] == pytest.approx(metrics.traffic_flow_capacity(lead_mean, 0.8, 2.0, 4.1))
    assert row["status"] == "ok" and not row["collided"] and row["n_collisions"] == 0
    assert 0.0 < row["min_gap_m"] < 2.0 + 0.8 * kmh_to_mps(50.0) and row["max_decel_mps2"] > 1.0  # the stop


def test_error_and_collision_rows_are_recorded_and_the_sweep_goes_on():
    grid = {"controller.time_gap_s": [0.6, 0.8, 1.0]}
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    table = sweep(base, grid, metrics=["min_gap_m", failing_at_0p8], executor="serial", progress=False)
    assert table["status"].tolist() == ["ok", "error", "ok"]
    assert table.loc[1, "error"] == "RuntimeError: metric failed on purpose at h = 0.8 s"
    assert math.isnan(table.loc[1, "min_gap_m"]) and math.isnan(table.loc[1, "h"])
    assert table.loc[[0, 2], "h"].tolist() == [0.6, 1.0] and table["min_gap_m"].iloc[[0, 2]].gt(0).all()
    # a cut-in 1 m ahead at 20 km/h closing speed is a collision: recorded, metrics up to it
    crash = sweep(
        scenarios.cut_in, {"cut_in_gap_m": [1.0, 40.0], "duration_s": [15.0]}, executor="serial", progress=False
    )
    assert crash["status"].tolist() == ["collision", "ok"]
    assert crash.loc[0, "collided"] and crash.loc[0, "first_collision_s"] == pytest.approx(10.19)
    assert crash.loc[0, "min_gap_vehicle"] == 1


# --- executors ---------------------------------------------------------------------------------


def test_every_executor_gives_the_same_table():
    distributed = pytest.importorskip("distributed")
    base = scenarios.paper_oscillation(
        controller="cacc", n_vehicles=3, duration_s=10.0, radar=cacc_mpc.RadarConfig(range_noise_std_m=0.2)
    )
    grid = {"controller.time_gap_s": [0.6, 1.1], "channel.latency_mean_s": [0.02, 0.05]}
    kwargs = {"seeds": (0, 1), "progress": False}
    serial = sweep(base, grid, executor="serial", **kwargs)
    processes = sweep(base, grid, executor="processes", workers=2, **kwargs)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        on_dask = sweep(base, grid, executor="dask", address=cluster.scheduler_address, **kwargs)
    assert len(serial) == 8 and serial["seed"].tolist() == [0, 1] * 4
    # the seeds matter here (radar noise), so equal tables are not equal by accident
    assert serial.loc[0, "rms_accel_mps2"] != serial.loc[1, "rms_accel_mps2"]
    expected = serial.drop(columns="wall_time_s")
    pd.testing.assert_frame_equal(processes.drop(columns="wall_time_s"), expected)
    pd.testing.assert_frame_equal(on_dask.drop(columns="wall_time_s"), expected)
    assert (serial["wall_time_s"] > 0).all()


def scheduler_of_worker(result: cacc_mpc.Result) -> dict[str, str]:
    """The address of the scheduler the worker that ran this metric answers to."""
    from distributed import get_worker

    return {"scheduler": get_worker().scheduler.address}


def test_dask_local_cluster_of_its_own():
    pytest.importorskip("distributed")
    base = scenarios.paper_oscillation(controller="ploeg", n_vehicles=3, duration_s=SHORT)
    grid = {"controller.time_gap_s": [0.7, 1.2]}
    # a LocalCluster of its own, which listens with TLS (temporary credentials) on the loopback
    own = sweep(base, grid, metrics=[*studies.METRICS, scheduler_of_worker], executor="dask", workers=1, progress=False)
    assert own["scheduler"].str.startswith("tls://127.0.0.1:").all()
    serial = sweep(base, grid, executor="serial", progress=False)
    pd.testing.assert_frame_equal(own.drop(columns=["wall_time_s", "scheduler"]), serial.drop(columns="wall_time_s"))


def worker_settings(result: cacc_mpc.Result) -> dict[str, Any]:
    """Whether Dask's stack sampler is on in the worker that ran this metric."""
    import dask

    return {"profiled": bool(dask.config.get("distributed.worker.profile.enabled"))}


def test_dask_sweep_starts_one_cluster_and_gives_the_process_table(monkeypatch):
    distributed = pytest.importorskip("distributed")
    started = []

    class CountedCluster(distributed.LocalCluster):
        def __init__(self, *args, **kwargs):
            started.append(kwargs)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(distributed, "LocalCluster", CountedCluster)
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    grid = {"controller.time_gap_s": [0.6, 0.8, 1.0, 1.2], "road.mu": [0.5, 0.8]}
    on_dask = sweep(
        base, grid, metrics=["min_gap_m", "rms_accel_mps2", worker_settings], executor="dask", workers=2, progress=False
    )
    assert len(started) == 1  # one cluster for all 8 runs
    processes = sweep(
        base, grid, metrics=["min_gap_m", "rms_accel_mps2"], executor="processes", workers=2, progress=False
    )
    pd.testing.assert_frame_equal(
        on_dask.drop(columns=["wall_time_s", "profiled"]), processes.drop(columns="wall_time_s")
    )
    # the cluster of its own runs without Dask's 10 ms stack sampler (it has no dashboard)
    assert not on_dask["profiled"].any()


def test_dask_sweep_submits_batches_and_leaves_a_given_client_open(monkeypatch):
    distributed = pytest.importorskip("distributed")
    from cacc_mpc.studies import runner

    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    grid = {"controller.time_gap_s": [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]}
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        submitted = []
        real_submit = client.submit

        def counting_submit(*args, **kwargs):
            submitted.append(args[2] if len(args) > 2 else None)
            return real_submit(*args, **kwargs)

        monkeypatch.setattr(client, "submit", counting_submit)
        first = sweep(base, grid, executor="dask", address=client, progress=False)
        # 8 runs on 1 worker thread: 4 batches of 2 runs, not 8 tasks
        assert [len(batch) for batch in submitted] == [2, 2, 2, 2]
        assert client.status == "running"  # the caller's client is not closed by the sweep
        again = sweep(base, grid, executor="dask", address=client, progress=False)  # and serves another sweep
        assert client.status == "running"
    serial = sweep(base, grid, executor="serial", progress=False)
    for table in (first, again):
        pd.testing.assert_frame_equal(table.drop(columns="wall_time_s"), serial.drop(columns="wall_time_s"))
    assert runner.batches([], 2) == []


def test_batches_cover_every_run_once_in_order():
    from cacc_mpc.studies.runner import BATCHES_PER_WORKER, batches

    keys = [f"k{n}" for n in range(37)]
    for threads in (1, 2, 3, 16):
        cut = batches(keys, threads)
        assert [k for batch in cut for k in batch] == keys
        assert len(cut) <= BATCHES_PER_WORKER * threads
        assert len({len(batch) for batch in cut[:-1]}) <= 1  # equal sizes but the last
    assert batches(keys[:3], 2) == [["k0"], ["k1"], ["k2"]]  # fewer runs than batches: one run each
    with pytest.raises(ConfigError, match="threads must be an integer >= 1, got 0"):
        batches(keys, 0)


def test_bad_executor_options():
    with pytest.raises(ConfigError, match="executor must be one of serial, processes, dask"):
        sweep(scenarios.paper_braking, {}, executor="threads")
    with pytest.raises(ConfigError, match="picklable"):
        sweep(scenarios.paper_braking, {}, metrics=lambda r: {}, executor="processes")


# --- cache ---------------------------------------------------------------------------------------


def test_cache_resumes_and_computes_only_missing_runs(tmp_path):
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    opts = {"metrics": ["min_gap_m", counting], "executor": "serial", "cache_dir": tmp_path, "progress": False}
    CALLS.clear()
    first = sweep(base, {"controller.time_gap_s": [0.8, 1.0]}, **opts)
    assert CALLS == [0.8, 1.0] and first.attrs["computed"] == 2 and first.attrs["cached"] == 0
    assert len(list(tmp_path.glob("run-*.json"))) == 2
    CALLS.clear()
    second = sweep(base, {"controller.time_gap_s": [0.8, 1.0, 1.2]}, **opts)
    assert CALLS == [1.2]  # only the new grid point ran
    assert second.attrs["computed"] == 1 and second.attrs["cached"] == 2
    # cached rows come back exactly, wall time included
    pd.testing.assert_frame_equal(second.iloc[:2], first)
    CALLS.clear()
    third = sweep(base, {"controller.time_gap_s": [0.8, 1.0, 1.2]}, **opts)
    assert CALLS == [] and third.attrs["computed"] == 0
    pd.testing.assert_frame_equal(third, second)
    # another metric spec is another key: recomputed
    CALLS.clear()
    sweep(base, {"controller.time_gap_s": [0.8]}, **{**opts, "metrics": ["min_gap_m", "max_decel_mps2", counting]})
    assert CALLS == [0.8]
    assert not list(tmp_path.glob("*.tmp"))


def test_error_runs_are_cached_unless_retried(tmp_path):
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    opts = {"metrics": failing_at_0p8, "executor": "serial", "cache_dir": tmp_path, "progress": False}
    grid = {"controller.time_gap_s": [0.8, 1.0]}
    assert sweep(base, grid, **opts)["status"].tolist() == ["error", "ok"]
    again = sweep(base, grid, **opts)
    assert again.attrs["computed"] == 0 and again.loc[0, "error"].startswith("RuntimeError")
    assert sweep(base, grid, retry_errors=True, **opts).attrs["computed"] == 1


def test_killed_worker_leaves_a_consistent_cache(tmp_path, monkeypatch):
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv("STUDY_CALLS", str(calls))
    monkeypatch.setenv("STUDY_KILL_AT", "1.0")
    cache = tmp_path / "cache"
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=SHORT)
    grid = {"controller.time_gap_s": [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]}
    opts = {"metrics": kill_once, "cache_dir": cache, "progress": False}
    with pytest.raises(SweepInterrupted, match="worker process died") as err:
        sweep(base, grid, executor="processes", workers=2, **opts)
    finished = len(list(cache.glob("run-*.json")))
    assert finished == len(err.value.table) < 8
    assert 1.0 not in err.value.table["controller.time_gap_s"].tolist()
    assert not list(cache.glob("*.tmp"))
    # the rerun computes exactly the runs the cache lacks
    monkeypatch.delenv("STUDY_KILL_AT")
    calls.write_text("")
    rerun = sweep(base, grid, executor="serial", **opts)
    assert rerun.attrs["computed"] == 8 - finished == len(calls.read_text().split())
    assert rerun["h"].tolist() == grid["controller.time_gap_s"] and (rerun["status"] == "ok").all()
    cached_rows = rerun[rerun["controller.time_gap_s"].isin(err.value.table["controller.time_gap_s"])]
    pd.testing.assert_frame_equal(cached_rows.reset_index(drop=True), err.value.table)


CTRL_C_SCRIPT = """
import json, os, sys, time
from cacc_mpc import scenarios
from cacc_mpc.studies import sweep


def slow(result):
    time.sleep(float(os.environ.get("STUDY_SLEEP", "0")))  # a slow run without using the CPU
    return {"h": result.metadata["time_gap_s"][1]}


base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=2.0)
grid = {"controller.time_gap_s": [round(0.5 + 0.05 * k, 2) for k in range(30)]}
table = sweep(base, grid, metrics=["min_gap_m", slow], executor="processes", workers=2, cache_dir=sys.argv[1],
              progress=False)
print(json.dumps({**table.attrs, "ok": int((table["status"] == "ok").sum())}))
"""


def test_ctrl_c_leaves_a_consistent_cache(tmp_path):
    cache = tmp_path / "cache"
    script = tmp_path / "sweep_script.py"
    script.write_text(CTRL_C_SCRIPT, encoding="utf-8")
    command = [sys.executable, str(script), str(cache)]
    # its own process group, as a terminal's: Ctrl-C reaches the parent and its workers
    env = {**os.environ, "STUDY_SLEEP": "0.2"}
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 60.0
    while len(list(cache.glob("run-*.json"))) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and b"KeyboardInterrupt" in err
    finished = sorted(cache.glob("run-*.json"))
    assert 2 <= len(finished) < 30 and not list(cache.glob("*.tmp"))
    for path in finished:  # every record is whole
        assert json.loads(path.read_text(encoding="utf-8"))["status"] == "ok"
    rerun = subprocess.run(command, capture_output=True, check=True, env={**os.environ, "STUDY_SLEEP": "0"})
    counts = json.loads(rerun.stdout)
    assert counts["cached"] == len(finished) and counts["computed"] == 30 - len(finished) and counts["ok"] == 30


def test_progress_bar_on_stderr(capsys):
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=2, duration_s=1.0)
    sweep(base, {"controller.time_gap_s": [0.8, 1.0]}, executor="serial", progress=True)
    err = capsys.readouterr().err
    assert "2/2" in err and "run/s" in err
    sweep(base, {"controller.time_gap_s": [0.8, 1.0]}, executor="serial", progress=False)
    assert capsys.readouterr().err == ""


# --- command line ----------------------------------------------------------------------------


def test_cli_sweep_writes_tables_and_heatmaps(tmp_path, capsys):
    out = tmp_path / "out"
    argv = [
        "sweep", "paper_oscillation", "--controller", "acc",
        "--grid", "controller.time_gap_s=0.8:1.2:0.4", "--grid", "channel.latency_mean_s=0.02,0.05",
        "--grid", "duration_s=5", "--grid", "n_vehicles=3", "--seeds", "0:1",
        "--metric", "min_gap_m", "--metric", "rms_accel_mps2", "--executor", "serial", "--quiet", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0
    table = pd.read_csv(out / "sweep.csv")
    assert len(table) == 8 and table["controller.time_gap_s"].unique().tolist() == [0.8, 1.2]
    assert set(table.columns) >= {"seed", "min_gap_m", "rms_accel_mps2", "status", "error", "wall_time_s"}
    parquet = pd.read_parquet(out / "sweep.parquet")
    np.testing.assert_array_equal(parquet["min_gap_m"].to_numpy(), table["min_gap_m"].to_numpy())
    assert (out / "heatmap_min_gap_m.png").stat().st_size > 0 and (out / "heatmap_rms_accel_mps2.png").exists()
    assert "8 runs: 8 ok" in capsys.readouterr().out
    assert main(argv) == 2  # the tables are there: not overwritten without --force
    assert "pass --force" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0  # again: everything from the cache in OUT/cache
    assert "(0 computed, 8 from the cache; metrics over the whole run)" in capsys.readouterr().out
    assert set(pd.read_csv(out / "sweep.csv")["metric_window"]) == {"the whole run"}
    assert main([*argv, "--force", "--window-s", "1", "4"]) == 0  # another window: other metrics, recomputed
    assert "(8 computed, 0 from the cache; metrics over 1–4 s)" in capsys.readouterr().out
    assert set(pd.read_parquet(out / "sweep.parquet")["metric_window"]) == {"1–4 s"}


def test_cli_sweep_one_varying_name_draws_lines(tmp_path):
    out = tmp_path / "o"
    argv = ["sweep", "cut_in", "--grid", "cut_in_gap_m=1,40", "--grid", "duration_s=12", "--executor", "serial"]
    assert main([*argv, "--quiet", "--no-cache", "--out", str(out)]) == 0
    assert (out / "line_min_gap_m.png").exists() and not (out / "cache").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--grid", "controller.time_gap_s=0.3:1.2:0"], "--grid controller.time_gap_s '0.3:1.2:0': step must be > 0"),
        (["--grid", "controller.time_gap_s"], "--grid 'controller.time_gap_s': expected NAME=VALUES"),
        (["--grid", "nope=1"], "unknown grid name(s) 'nope'; valid names ("),
        (["--grid", "controller.time_gapp_s=1"], "'controller.time_gapp_s' (did you mean 'controller.time_gap_s'?)"),
        (["--grid", "mu=0.5", "--seeds", "a:b"], "--seeds 'a:b': start, stop and step must be numbers"),
        (["--grid", "mu=0.5", "--controller", "foo"], "--controller must be one of"),
    ],
)
def test_cli_sweep_bad_input_exits_2(tmp_path, capsys, argv, message):
    assert main(["sweep", "paper_braking", *argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


# --- built-in studies -------------------------------------------------------------------------


def test_smallest_passing():
    assert smallest_passing([0.4, 0.8, 1.2], [False, True, True]) == 0.8
    assert smallest_passing([0.4, 0.8, 1.2], [True, False, True]) == 1.2  # a pass below a failure does not count
    assert smallest_passing([0.4, 0.8, 1.2], [True, True, False]) == math.inf


def test_min_stable_time_gap_vs_latency_tiny(tmp_path):
    result = studies.min_stable_time_gap_vs_latency(
        latencies_s=(0.02,),
        controllers=("ploeg",),
        time_gaps_s=(0.2, 0.4),
        n_vehicles=3,
        duration_s=150.0,
        analytic_points=2,
        executor="processes",
        workers=2,
        progress=False,
        out_dir=tmp_path,
    )
    runs, summary = result.runs, result.summary
    assert runs["time_gap_s"].tolist() == [0.2, 0.4]
    # the criterion: no collision and the L2 gain behind the first follower <= 1
    assert runs["passes"].tolist() == (runs["string_gain_l2_max_from_car2"] <= 1.0).tolist()
    expected = smallest_passing(runs["time_gap_s"].tolist(), runs["passes"].tolist())
    assert summary.loc[0, "min_stable_time_gap_s"] == expected
    assert summary.loc[0, "analytic_min_time_gap_s"] == stability.min_stable_time_gap("ploeg", 0.5, 0.02)
    assert summary.loc[0, "analytic_min_time_gap_s"] == pytest.approx(0.268, abs=1e-3)
    # at h = 0.2 s, below the analytic bound, the string amplifies
    assert runs.loc[0, "string_gain_l2_max_from_car2"] > 1.0 and not runs.loc[0, "passes"]
    assert {p.name for p in result.files} == {
        "min_stable_time_gap_vs_latency.csv",
        "min_stable_time_gap_vs_latency_runs.csv",
        "min_stable_time_gap_vs_latency.png",
    }
    lines = result.figure.axes[0].get_lines()
    assert {ln.get_label() for ln in lines} >= {"ploeg simulated", "ploeg analytic"}


def test_braking_vs_mu_and_h_tiny():
    result = studies.braking_vs_mu_and_h(
        mus=(0.5, 0.8),
        time_gaps_s=(0.6, 1.1),
        controllers=("acc",),
        duration_s=SHORT,
        executor="serial",
        progress=False,
    )
    assert len(result.runs) == 4 and result.runs["mu"].tolist() == [0.5, 0.5, 0.8, 0.8]
    means = result.summary.set_index(["mu", "time_gap_s"])
    for row in result.runs.itertuples(index=False):
        assert means.loc[(row.mu, row.time_gap_s), "min_gap_m"] == row.min_gap_m
    assert len(result.figure.axes) == 4  # two heatmaps and their colour bars


def test_tradeoff_tiny():
    result = studies.tradeoff(
        controllers=("acc", "ploeg"), time_gaps_s=(0.7, 1.1), n_vehicles=2, duration_s=SHORT, executor="serial",
        progress=False,
    )  # fmt: skip
    s = result.summary
    assert list(s["controller"]) == ["acc", "acc", "ploeg", "ploeg"]
    # TFC at 80 km/h: 3600 v / (h v + d_min + L)
    v = kmh_to_mps(80.0)
    assert s["tfc_vph"].tolist() == pytest.approx([3600 * v / (h * v + 2.0 + 4.1) for h in (0.7, 1.1, 0.7, 1.1)])
    assert set(result.runs["scenario"]) == {"paper_oscillation", "paper_braking"} and len(result.runs) == 8
    assert result.runs.attrs["computed"] == 8
    assert np.isfinite(s["max_ttc_inv_1ps"]).all() and np.isfinite(s["rms_accel_mps2"]).all()


def test_cli_study_quick(tmp_path, capsys):
    argv = ["study", "braking_vs_mu_and_h", "--quick", "--duration-s", "5", "--quiet", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert (tmp_path / "braking_vs_mu_and_h.png").exists()
    assert len(pd.read_csv(tmp_path / "braking_vs_mu_and_h_runs.csv")) == 4
    assert "4 runs: 4 ok" in capsys.readouterr().out


def test_grid_name_channel_latency_s_scales_the_latency_distribution():
    # latency_mean_s = 0.1 alone fails against the default maximum of 60 ms; latency_s scales it
    with pytest.raises(ConfigError, match="latency_mean_s"):
        GridSpec(scenarios.paper_braking, {"channel.latency_mean_s": [0.1]}).resolve({"channel.latency_mean_s": 0.1}, 0)
    spec = GridSpec(scenarios.paper_braking, {"channel.latency_s": [0.02, 0.1]})
    assert "channel.latency_s" in spec.valid_names
    ch = spec.resolve({"channel.latency_s": 0.1}, 0).channel
    assert (ch.latency_mean_s, ch.latency_std_s, ch.latency_min_s, ch.latency_max_s) == (0.1, 0.025, 0.025, 0.1 * 3.0)
    with pytest.raises(ConfigError, match=r"grid point .*with_latency mean_s"):
        spec.resolve({"channel.latency_s": -1.0}, 0)


UNGUARDED_SPAWN_SCRIPT = """
import multiprocessing
multiprocessing.set_start_method("spawn")
from cacc_mpc import scenarios
from cacc_mpc.studies import sweep
sweep(scenarios.paper_braking, {"time_gap_s": [0.6, 1.1]}, executor="processes", workers=1, progress=False,
      metrics=["min_gap_m"], window_s=None)
"""


def test_unguarded_script_under_spawn_is_told_to_use_the_main_guard(tmp_path):
    # under spawn every worker imports the script again and dies starting a pool of its own:
    # rerunning cannot help, the error names the guard
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SPAWN_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(Path(cacc_mpc.__file__).parent.parent)}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert "SweepInterrupted" in last and "'spawn' start method" in last
    assert 'if __name__ == "__main__":' in last


def test_an_unknown_grid_name_gets_a_short_line(tmp_path, capsys):
    # the valid names for paper_braking (dozens): grouped by their table, the line stays short
    assert main(["sweep", "paper_braking", "--grid", "nope=1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 500, err
    names = GridSpec(scenarios.paper_braking, {}).valid_names
    n_controller = sum(name.startswith("controller.") for name in names)
    assert f"valid names ({len(names)}):" in err
    assert f"controller.* ({n_controller})" in err and "controller.time_gap_s" not in err


# --- another engine: sweep(run=...) ---------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Stamped:
    """A runner: simulate, and stamp the result (module level: picklable)."""

    stamp: float = 7.0

    def __call__(self, scenario: cacc_mpc.Scenario) -> cacc_mpc.Result:
        result = cacc_mpc.simulate(scenario)
        return dataclasses.replace(result, metadata={**result.metadata, "stamp": self.stamp})


def stamp_of(result: cacc_mpc.Result) -> dict[str, float]:
    return {"stamp": float(result.metadata.get("stamp", -1.0))}


def test_sweep_runs_each_scenario_with_the_given_runner_and_caches_it_apart(tmp_path):
    base = scenarios.stop_and_go(controller="acc", n_vehicles=2, duration_s=SHORT)
    grid = {"controller.time_gap_s": [1.0, 1.2]}
    for executor in ("serial", "processes"):
        ran = sweep(base, grid, metrics=[stamp_of], run=_Stamped(), executor=executor, workers=2, progress=False)
        assert ran["stamp"].tolist() == [7.0, 7.0]
    plain = sweep(base, grid, metrics=[stamp_of], executor="serial", cache_dir=tmp_path, progress=False)
    assert plain["stamp"].tolist() == [-1.0, -1.0]
    # the runner is part of the cache key: neither another runner nor simulate() reads its records
    other = sweep(
        base, grid, metrics=[stamp_of], run=_Stamped(3.0), executor="serial", cache_dir=tmp_path, progress=False
    )
    assert other["stamp"].tolist() == [3.0, 3.0] and other.attrs["computed"] == 2
    again = sweep(
        base, grid, metrics=[stamp_of], run=_Stamped(3.0), executor="serial", cache_dir=tmp_path, progress=False
    )
    assert again.attrs["cached"] == 2
    with pytest.raises(ConfigError, match="run must be a callable"):
        sweep(base, grid, run=5, executor="serial")
