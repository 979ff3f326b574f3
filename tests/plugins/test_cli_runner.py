"""dofnerf.testing.cli: a command forked from the preloaded server behaves as ``python -m`` does (exit
status, stdout and stderr, working folder, environment, signals, timeouts), and an environment that
changes a start-up variable gets a fresh interpreter."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from dofnerf.testing.cli import run_cli, start_cli

pytestmark = pytest.mark.slow

SLEEP = ("timeit", "-n", "1", "-r", "1", "import time; time.sleep(60)")


def test_stdout_and_exit_zero():
    proc = run_cli("this")
    assert proc.returncode == 0 and "Beautiful is better than ugly" in proc.stdout and proc.stderr == ""
    assert proc.args[1:3] == ["-m", "this"]


def test_working_folder_and_exit_status_of_a_user_error(tmp_path):
    (tmp_path / "in.json").write_text('{"b": 1, "a": [2]}')
    proc = run_cli("json.tool", "--sort-keys", "in.json", cwd=tmp_path)
    assert proc.returncode == 0 and json.loads(proc.stdout) == {"a": [2], "b": 1}
    proc = run_cli("json.tool", "missing.json", cwd=tmp_path)
    assert proc.returncode == 2 and "missing.json" in proc.stderr  # argparse's error: exit 2


def test_sys_exit_with_a_message_is_status_one(tmp_path):
    (tmp_path / "bad.json").write_text("{not json")
    proc = run_cli("json.tool", "bad.json", cwd=tmp_path)  # json.tool raises SystemExit(the ValueError)
    assert proc.returncode == 1 and "Expecting property name" in proc.stderr and "Traceback" not in proc.stderr


def test_an_uncaught_exception_prints_its_traceback_and_exits_one(tmp_path):
    proc = run_cli("zipfile", "-l", "missing.zip", cwd=tmp_path)
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr and "FileNotFoundError" in proc.stderr


def test_the_given_environment_and_threads_are_the_childs():
    env = dict(os.environ, DOFNERF_PROBE="yes", OMP_NUM_THREADS="2")  # the tests' processes have 1
    threads = min(2, os.cpu_count())  # a fresh torch takes at most one thread per core
    check = f"import os, torch; assert os.environ['DOFNERF_PROBE'] == 'yes'; assert torch.get_num_threads() == {threads}"
    assert run_cli("timeit", "-n", "1", "-r", "1", check, env=env).returncode == 0
    env.pop("DOFNERF_PROBE")
    proc = run_cli("timeit", "-n", "1", "-r", "1", check, env=env)
    assert proc.returncode == 1 and "KeyError: 'DOFNERF_PROBE'" in proc.stderr


def test_kill_gives_minus_the_signal_and_a_timeout_raises():
    proc = start_cli(*SLEEP)
    assert proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(30) == -signal.SIGKILL == proc.returncode
    with pytest.raises(subprocess.TimeoutExpired):
        run_cli(*SLEEP, timeout=1)


def test_a_changed_start_up_variable_gets_a_fresh_interpreter(tmp_path):
    (tmp_path / "dofnerf_probe_module.py").write_text("print('probe ran')\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    proc = run_cli("dofnerf_probe_module", env=env)  # only a fresh interpreter reads PYTHONPATH
    assert proc.returncode == 0 and proc.stdout == "probe ran\n"
    assert run_cli("dofnerf_probe_module").returncode == 1  # the forked child cannot import it


def test_start_up_variables_are_compared_with_the_servers(tmp_path, monkeypatch):
    """A variable changed in this process after the server started is a change too (the server's
    children keep the server's sys.path)."""
    run_cli("this")  # the server is running
    (tmp_path / "dofnerf_probe_module.py").write_text("print('probe ran')\n")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    proc = run_cli("dofnerf_probe_module")
    assert proc.returncode == 0 and proc.stdout == "probe ran\n"


def test_a_script_that_is_not_pytest_can_use_it(tmp_path):
    """The server does not re-import the caller's main module (as multiprocessing would)."""
    script = tmp_path / "caller.py"
    script.write_text("from dofnerf.testing.cli import run_cli\n"
                      "proc = run_cli('this')\n"
                      "print('caller', proc.returncode, 'Beautiful' in proc.stdout)\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.count("caller 0 True") == 1, out.stderr[-2000:]
