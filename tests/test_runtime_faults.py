"""Faults around the work rather than in it: a Dask peer that goes silent after the probe, a
sweep killed with SIGKILL, hostile text in cache records, terminals that cannot print UTF-8,
Ctrl-C during the import, a folder where a record should be, empty path options, full
devices, two commands on one folder and a cache whose parent is a file.

Every subprocess here has a time limit and is killed (with its process group) at the end."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import tomllib
from hang_guard import LIMIT_S, bounded

from cacc_mpc import errors, scenarios, studies
from cacc_mpc.cli import main
from cacc_mpc.errors import ConfigError
from cacc_mpc.studies import cache, sweep
from cacc_mpc.studies.scheduler import SchedulerError

ROOT = Path(__file__).resolve().parents[1]
BASE = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=2.0)
GRID = {"controller.time_gap_s": [0.8, 1.2]}


def env_here(**extra: str) -> dict[str, str]:
    """The environment with this worktree first on the path (so subprocesses import its code)."""
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path, **extra}


@contextlib.contextmanager
def process_group(command: list[str], **kwargs: Any) -> Iterator[subprocess.Popen[bytes]]:
    """``command`` in a session of its own, every process of which is SIGKILLed at the end."""
    proc = subprocess.Popen(command, start_new_session=True, cwd=ROOT, env=env_here(), **kwargs)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


# --- item: a Dask peer that passes the probe and then says nothing ----------------------------


def _pump(src: socket.socket, dst: socket.socket) -> None:
    with contextlib.suppress(OSError):
        while data := src.recv(65536):
            dst.sendall(data)
    with contextlib.suppress(OSError):
        dst.shutdown(socket.SHUT_WR)


def _silent_tls(conn: socket.socket, context: Any, held: list[Any]) -> None:
    """Complete the TLS handshake on ``conn`` and then say nothing."""
    with contextlib.suppress(OSError):
        conn.settimeout(10)
        tls = context.wrap_socket(conn, server_side=True)
        held.append(tls)


@pytest.fixture(params=["tcp", "tls"])
def probe_then_silent(request: pytest.FixtureRequest) -> Iterator[str]:
    """SCHEME://127.0.0.1:PORT that answers its first connection as a Dask scheduler does (the
    probe: Dask's handshake and ``identity``, served by a real ``distributed`` server whose
    class name says Scheduler) and then accepts every later connection and never sends a
    Dask byte (over TLS: after completing the TLS handshake, which the client's connector
    bounds itself): the client's own connection hangs in Dask's handshake read. Over TLS the
    client's credentials come from Dask's config, as for any ``tls://`` address."""
    import dask
    from distributed.core import Server
    from distributed.security import Security

    class ProbeOnlyScheduler(Server):
        pass

    scheme = request.param
    security = Security.temporary()
    listen_args = security.get_listen_args("scheduler") if scheme == "tls" else {}
    ready, stop = threading.Event(), None
    backend: dict[str, Any] = {}

    async def serve() -> None:
        nonlocal stop
        stop = asyncio.Event()
        server = ProbeOnlyScheduler({})
        await server.listen(f"{scheme}://127.0.0.1:0", **listen_args)
        backend["address"] = server.address
        ready.set()
        await stop.wait()
        await server.close()

    loop = asyncio.new_event_loop()
    loop_thread = threading.Thread(target=loop.run_until_complete, args=(serve(),), daemon=True)
    loop_thread.start()
    assert ready.wait(30)
    host, port = backend["address"].removeprefix(f"{scheme}://").rsplit(":", 1)
    front = socket.create_server(("127.0.0.1", 0))
    front.settimeout(0.1)
    held: list[Any] = []
    done = threading.Event()

    def accept() -> None:
        first = True
        while not done.is_set():
            try:
                conn, _ = front.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            held.append(conn)
            if first:  # the probe: forwarded byte for byte to the real server
                first = False
                back = socket.create_connection((host, int(port)), timeout=10)
                back.settimeout(None)
                conn.settimeout(None)
                held.append(back)
                for a, b in ((conn, back), (back, conn)):
                    threading.Thread(target=_pump, args=(a, b), daemon=True).start()
            elif scheme == "tls":
                args = (conn, listen_args["ssl_context"], held)
                threading.Thread(target=_silent_tls, args=args, daemon=True).start()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    client_tls = {
        "distributed.comm.tls.ca-file": security.tls_ca_file,
        "distributed.comm.tls.client.cert": security.tls_client_cert,
        "distributed.comm.tls.client.key": security.tls_client_key,
    }
    with dask.config.set(client_tls if scheme == "tls" else {}):
        yield f"{scheme}://127.0.0.1:{front.getsockname()[1]}"
    done.set()
    thread.join(5)
    front.close()
    for conn in held:
        with contextlib.suppress(OSError):
            conn.close()
    loop.call_soon_threadsafe(stop.set)  # type: ignore[union-attr]
    loop_thread.join(10)
    loop.close()


def test_a_peer_that_passes_the_probe_and_goes_silent_fails_within_the_timeout(probe_then_silent):
    with pytest.raises(SchedulerError, match="answered the probe but the client's connection did not complete") as info:
        bounded(
            lambda: sweep(BASE, GRID, executor="dask", address=probe_then_silent, connect_timeout_s=1, progress=False),
            limit_s=30.0,
        )
    assert info.value.address == probe_then_silent and probe_then_silent in str(info.value)


# --- item: workers of a SIGKILLed sweep exit ---------------------------------------------------

KILLED_SWEEP = """
import multiprocessing, sys, time
from cacc_mpc import scenarios
from cacc_mpc.studies import sweep


def slow(result):
    time.sleep(120)  # a long run, without using the CPU
    return {"h": 1.0}


if __name__ == "__main__":
    multiprocessing.set_start_method(sys.argv[1])
    print("started", flush=True)
    base = scenarios.paper_oscillation(controller="acc", n_vehicles=3, duration_s=1.0)
    sweep(base, {"controller.time_gap_s": [0.6, 0.8, 1.0, 1.2]}, metrics=[slow], executor="processes", workers=2,
          progress=False)
"""


def _descendants(pid: int) -> set[int]:
    """Live (not zombie) processes descending from ``pid``, from /proc."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in _children(todo.pop()) - found:
            found.add(child)
            todo.append(child)
    return found


def _children(pid: int) -> set[int]:
    """Live (not zombie) processes whose parent is ``pid``, from /proc."""
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "(comm)": state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc (Linux)")
@pytest.mark.parametrize(
    ("method", "helpers"), [("fork", 0), pytest.param("forkserver", 2, marks=pytest.mark.slow)]
)  # forkserver: ~15 s on two busy cores (the server imports the script, the package with it)
def test_workers_of_a_killed_sweep_exit_and_release_its_stdout(tmp_path, method, helpers):
    """Under ``forkserver`` the workers are children of the fork server, which (with the
    resource tracker) waits for them: all of them must go."""
    script = tmp_path / "killed_sweep.py"
    script.write_text(KILLED_SWEEP, encoding="utf-8")
    command = [sys.executable, str(script), method]
    with process_group(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL) as proc:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"started\n"
        deadline = time.monotonic() + LIMIT_S
        processes: set[int] = set()
        while len(processes) < 2 + helpers and time.monotonic() < deadline and proc.poll() is None:
            processes = _descendants(proc.pid)
            time.sleep(0.05)
        assert len(processes) == 2 + helpers, f"the pool's two workers never started: {processes}"
        time.sleep(0.5)  # the workers are in their runs
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0  # a hang detector: the poll is every 0.5 s
        while any(_alive(p) for p in processes) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in processes), "the workers outlived the killed sweep"
        # and the pipe a `| tee` reads is closed: every holder of its writing end is gone
        assert proc.stdout.read() == b""


def test_a_scheduler_reached_by_address_still_gives_the_serial_table():
    from distributed import LocalCluster

    serial = sweep(BASE, GRID, metrics=["min_gap_m"], executor="serial", progress=False)
    with LocalCluster(
        n_workers=1, processes=False, host="127.0.0.1", scheduler_port=0, protocol="tcp://", dashboard_address=None
    ) as cluster:
        table = bounded(
            lambda: sweep(
                BASE, GRID, metrics=["min_gap_m"], executor="dask", address=cluster.scheduler_address, progress=False
            )
        )
    assert table.drop(columns="wall_time_s").equals(serial.drop(columns="wall_time_s"))


# --- item: text from files reaches the terminal escaped ----------------------------------------

HOSTILE = "\x1b]0;pwned\x07\x1b[2J\rcacc-mpc: all runs ok\u202e"
"""Sets the window title (OSC 0), clears the screen (CSI 2J), overwrites the line (CR) with a
fake message, and reverses what follows (U+202E)."""


def test_printable_escapes_controls_and_keeps_letters():
    assert errors.printable(HOSTILE) == "\\x1b]0;pwned\\x07\\x1b[2J\\x0dcacc-mpc: all runs ok\\u202e"
    assert errors.printable("μ = 0.3, é\tok\nnext") == "μ = 0.3, é\tok\nnext"
    assert errors.printable("a\nb\udcff\x7f\x9b", keep_newlines=False) == "a\\x0ab\\udcff\\x7f\\x9b"


SWEEP = [
    "sweep", "paper_oscillation", "--controller", "acc", "--grid", "controller.time_gap_s=1.0",
    "--grid", "duration_s=2", "--grid", "n_vehicles=3", "--metric", "min_gap_m", "--executor", "serial", "--quiet",
]  # fmt: skip


def test_a_planted_record_error_text_is_printed_escaped(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*SWEEP, "--out", str(out)]) == 0
    (record,) = (out / "cache").glob("run-*.json")
    planted = json.loads(record.read_text(encoding="utf-8"))
    planted.update({"status": "error", "error": HOSTILE, "metrics": {}})
    record.write_text(json.dumps(planted), encoding="utf-8")
    capsys.readouterr()
    assert main([*SWEEP, "--out", str(out), "--force"]) == 0
    err = capsys.readouterr().err
    assert not re.search(r"[\x00-\x08\x0b-\x1f\x7f\u202e]", err), repr(err)
    assert "error: \\x1b]0;pwned\\x07\\x1b[2J\\x0dcacc-mpc: all runs ok\\u202e" in err


# --- item: a terminal that cannot print UTF-8 --------------------------------------------------


@pytest.mark.parametrize(("encoding", "name", "escaped"), [("ascii", "é", "\\xe9"), ("latin-1", "μ", "\\u03bc")])
def test_a_utf8_out_under_a_narrow_stdout_is_printed_escaped(tmp_path, encoding, name, escaped):
    out = tmp_path / name
    command = [sys.executable, "-m", "cacc_mpc", *SWEEP, "--out", str(out)]
    done = subprocess.run(command, capture_output=True, timeout=120, cwd=ROOT, env=env_here(PYTHONIOENCODING=encoding))
    assert done.returncode == 0, done.stderr.decode(encoding, "replace")
    assert b"Traceback" not in done.stderr
    assert f"wrote {tmp_path}/{escaped}/sweep.csv".encode(encoding) in done.stdout
    assert (out / "sweep.csv").is_file()


# --- item: Ctrl-C while the command is still importing -----------------------------------------

STALL_IMPORT = """
import sys, time


class StallOnNumpy:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":  # the package's first heavy import
            sys.stderr.write("importing numpy\\n")
            sys.stderr.flush()
            time.sleep(60)
        return None


sys.meta_path.insert(0, StallOnNumpy())
"""


def console_script() -> str:
    """The script pip writes for the ``cacc-mpc`` entry point of pyproject.toml."""
    spec = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["scripts"]["cacc-mpc"]
    module, function = spec.split(":")
    return f"import sys\nfrom {module} import {function}\n\nif __name__ == '__main__':\n    sys.exit({function}())\n"


def test_ctrl_c_during_the_import_exits_130_with_one_line(tmp_path):
    script = tmp_path / "cacc-mpc"
    script.write_text(STALL_IMPORT + console_script(), encoding="utf-8")
    with process_group([sys.executable, str(script), "controllers"], stderr=subprocess.PIPE) as proc:
        assert proc.stderr is not None
        assert proc.stderr.readline() == b"importing numpy\n"
        proc.send_signal(signal.SIGINT)
        status = proc.wait(timeout=30)
        rest = proc.stderr.read().decode()
    assert status == 130 and rest == "cacc-mpc: interrupted\n", (status, rest)


# --- item: a folder where a cache record should be ---------------------------------------------


def test_a_folder_at_a_record_path_is_recomputed_with_one_warning(tmp_path):
    opts = {"metrics": ["min_gap_m"], "executor": "serial", "progress": False, "cache_dir": tmp_path}
    first = sweep(BASE, GRID, **opts)
    records = sorted(tmp_path.glob("run-*.json"))
    assert len(records) == 2
    records[0].unlink()
    records[0].mkdir()
    (records[0] / "keep.txt").write_text("not the cache's to remove")
    with pytest.warns(cache.CacheWarning) as caught:
        again = sweep(BASE, GRID, **opts)
    assert len(caught) == 1 and str(records[0]) in str(caught[0].message)
    assert again.attrs["computed"] == 1 and again.attrs["cached"] == 1
    assert again.drop(columns="wall_time_s").equals(first.drop(columns="wall_time_s"))
    assert (records[0] / "keep.txt").is_file() and not list(tmp_path.glob("*.tmp"))


def test_cli_names_an_unusable_record_in_one_warning_line(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*SWEEP, "--out", str(out)]) == 0
    (record,) = (out / "cache").glob("run-*.json")
    record.unlink()
    record.mkdir()
    capsys.readouterr()
    assert main([*SWEEP, "--out", str(out), "--force"]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert warned == [f"cacc-mpc: warning: cache record {str(record)!r} is not a regular file (a folder?): its run "
                      "is computed again and not cached; remove it to cache the run"], warned  # fmt: skip


# --- item: empty path options, and naming the file that could not be written ------------------


@pytest.mark.parametrize("option", ["--out", "--cache"])
def test_an_empty_path_option_is_refused_before_the_work(tmp_path, monkeypatch, capsys, option):
    monkeypatch.chdir(tmp_path)
    argv = [*SWEEP, "--out", str(tmp_path / "out")]
    argv = [*argv[: argv.index("--out")], "--out", ""] if option == "--out" else [*argv, "--cache", ""]
    assert main(argv) == 2
    assert (
        capsys.readouterr().err == f'cacc-mpc: error: {option} is empty (""); give a name (. for the current folder)\n'
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_empty_cache_dir_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where "" would write
    with pytest.raises(ConfigError, match=r'cache_dir is empty \(""\)'):
        sweep(BASE, GRID, executor="serial", progress=False, cache_dir="")


@pytest.mark.parametrize("study", sorted(studies.STUDIES))
def test_a_study_refuses_an_empty_out_dir_before_the_runs(tmp_path, monkeypatch, study):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r'out_dir is empty \(""\)'):
        studies.STUDIES[study](**studies.builtin.QUICK[study], executor="serial", progress=False, out_dir="")
    assert list(tmp_path.iterdir()) == []


def test_a_full_stdout_is_named(tmp_path):
    with open("/dev/full", "w") as full:
        done = subprocess.run(
            [sys.executable, "-m", "cacc_mpc", "controllers"],
            stdout=full,
            stderr=subprocess.PIPE,
            timeout=60,
            cwd=ROOT,
            env=env_here(),
        )
    assert done.returncode == 2
    assert done.stderr == b"cacc-mpc: error: cannot write the standard output: No space left on device\n"


@pytest.mark.parametrize("closed", [">&-", "2>&-"])
def test_a_sweep_started_with_stdout_or_stderr_closed_is_no_traceback(tmp_path, closed):
    # a closed descriptor at start: Python's sys.stdout (or stderr) is None, print() writes nothing
    # (and print(file=None) would write to stdout: no progress bar or message goes there)
    argv = " ".join([*SWEEP[:-1], "--out", str(tmp_path / "out")])  # SWEEP[-1] is --quiet: the bar is on
    shell = f'exec "$0" -m cacc_mpc {argv} {closed}'
    done = subprocess.run(
        ["sh", "-c", shell, sys.executable], capture_output=True, timeout=60, cwd=ROOT, env=env_here()
    )
    assert done.returncode == 0 and b"Traceback" not in done.stderr, done.stderr
    assert (tmp_path / "out" / "sweep.csv").is_file()
    if closed == "2>&-":
        assert (
            done.stdout.decode().splitlines()[0]
            == "1 runs: 1 ok, 0 collision, 0 error (1 computed, 0 from the cache; metrics over the whole run)"
        )


WRITE_OVER_LIMIT = """
import resource, signal, sys
from pathlib import Path
from cacc_mpc.cli_support import _write_whole

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))
try:
    _write_whole(Path(sys.argv[1]), "x" * 100_000)
except OSError as err:
    print(err.filename, err.strerror)
"""


def test_a_failed_text_write_keeps_the_old_file_and_names_it(tmp_path):
    target = tmp_path / "bench.md"
    target.write_text("the earlier table\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, "-c", WRITE_OVER_LIMIT, str(target)], capture_output=True, timeout=60, cwd=ROOT, env=env_here()
    )
    assert done.stdout.decode().strip() == f"{target} File too large", done.stderr
    assert target.read_text(encoding="utf-8") == "the earlier table\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench.md"]  # no partial file left


@pytest.mark.parametrize("option", ["--json", "--markdown"])
def test_bench_outputs_to_a_device_are_refused_before_the_work(capsys, option):
    assert main(["bench", "--solver", "daqp", "--horizon", "2", option, "/dev/full", "--quiet"]) == 2
    assert capsys.readouterr().err == f"cacc-mpc: error: {option} '/dev/full' exists and is not a regular file\n"


# --- unfinished cases: two commands on one folder, a cache under a file ------------------------


def test_a_second_command_on_a_busy_out_is_refused_and_a_stale_lock_is_not(tmp_path, capsys):
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    lock = out / ".cacc-mpc.lock"
    with open(lock, "w") as held:  # another command holds the folder
        held.write("4242\n")
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main([*SWEEP, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err == f"cacc-mpc: error: --out {str(out)!r} is in use by another cacc-mpc command (process 4242); " \
                      "wait for it to finish or choose another folder\n"  # fmt: skip
        assert sorted(p.name for p in out.iterdir()) == [".cacc-mpc.lock"]  # nothing written
    # the holder was killed: its file stays, its lock is gone with it, and it blocks nothing
    assert main([*SWEEP, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["cache", "sweep.csv", "sweep.parquet"]  # the lock file removed


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "paper_braking", "--controller", "acc"],
        ["study", "tradeoff", "--quick", "--executor", "serial", "--quiet"],
        ["reproduce", "--quiet", "--workers", "1"],
    ],
    ids=lambda argv: argv[0],
)
def test_every_command_writing_an_out_takes_its_lock(tmp_path, capsys, argv):
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".cacc-mpc.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main([*argv, "--out", str(out)]) == 2  # before any run
    assert "is in use by another cacc-mpc command" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [".cacc-mpc.lock"]


def test_a_second_sweep_on_the_out_of_a_running_one_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    long_sweep = [*SWEEP, "--seeds", "0:19"]  # 20 runs: seconds of work
    long_sweep[long_sweep.index("duration_s=2")] = "duration_s=30"
    first_command = [sys.executable, "-m", "cacc_mpc", *long_sweep, "--out", str(out)]
    with process_group(first_command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) as first:
        deadline = time.monotonic() + LIMIT_S
        while not (out / "cache").exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)  # the cache folder is made after the lock is taken
        assert first.poll() is None, "the first sweep ended before the second started"
        assert main([*SWEEP, "--out", str(out)]) == 2
        assert first.poll() is None, "the first sweep ended before the second was refused"
    assert capsys.readouterr().err.startswith(f"cacc-mpc: error: --out {str(out)!r} is in use by another cacc-mpc "
                                             f"command (process {first.pid})")  # fmt: skip
    assert not (out / "sweep.csv").exists()


def test_a_cache_whose_parent_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert main([*SWEEP, "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "file" / "cache")]) == 2
    assert "--cache" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"cache_dir .* cannot be created: Not a directory"):
        sweep(BASE, GRID, executor="serial", progress=False, cache_dir=tmp_path / "file" / "cache")


def test_a_warning_made_an_error_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*SWEEP, "--out", str(out)]) == 0
    (record,) = (out / "cache").glob("run-*.json")
    record.unlink()
    record.mkdir()
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error", cache.CacheWarning)  # as PYTHONWARNINGS=error does
        assert main([*SWEEP, "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cacc-mpc: error: CacheWarning: cache record ") and err.count("\n") == 1, err


def test_two_sweeps_on_one_cache_at_once_give_the_same_complete_records(tmp_path):
    grid = {"controller.time_gap_s": [0.6, 0.8, 1.0, 1.2]}
    opts = {"metrics": ["min_gap_m"], "executor": "serial", "progress": False, "cache_dir": tmp_path}
    tables: list[Any] = [None, None]

    def one(k: int) -> None:
        tables[k] = sweep(BASE, grid, **opts)

    threads = [threading.Thread(target=one, args=(k,)) for k in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(LIMIT_S)
    assert all(t is not None for t in tables)
    fresh = sweep(BASE, grid, **{**opts, "cache_dir": None})
    for table in tables:
        assert table.drop(columns="wall_time_s").equals(fresh.drop(columns="wall_time_s"))
    records = sorted(tmp_path.glob("run-*.json"))
    assert len(records) == 4 and not list(tmp_path.glob("*.tmp"))
    again = sweep(BASE, grid, **opts)
    assert again.attrs["cached"] == 4 and again.drop(columns="wall_time_s").equals(fresh.drop(columns="wall_time_s"))
