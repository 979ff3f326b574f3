"""Run a dofnerf command line app in a test as ``python -m <module> <args>`` would, at a fraction of the cost.

A fresh Python process spends about 7 s of CPU (on a 2-core machine) importing torch and Lightning
before a command does anything; a test suite that starts forty commands pays that forty times.
:func:`run_cli` and :func:`start_cli` instead fork each command from a *command server*: one Python
process per test process, started on first use, that imports :data:`PRELOAD_MODULES` once, runs
nothing else and has no threads (so that forking it is safe). Its forked child does what the
interpreter does for ``python -m``: it takes the given working folder and environment, points file
descriptors 0, 1 and 2 at ``/dev/null`` and its own stdout and stderr files, restores the default
signal handlers, sets ``sys.argv`` and runs the module as ``__main__``; at the end it runs the
``atexit`` handlers and flushes, as an interpreter's exit does. The exit status is the module's
(``SystemExit``'s code; 1 with the traceback on stderr for an uncaught exception; ``-N`` when killed by
signal N), as :mod:`subprocess` reports it.

What a forked child does not do as a fresh interpreter would: it does not re-read the start-up
variables (:data:`STARTUP_VARIABLES`, such as ``PYTHONPATH``), and the OpenMP runtime read
``OMP_NUM_THREADS`` when the server loaded it. A call whose environment changes a start-up variable
therefore runs as a real subprocess, and so does every call when ``DOFNERF_TEST_SUBPROCESS=1`` is set
(to check that a suite passes the same way with fresh interpreters). ``OMP_NUM_THREADS`` of the given
environment is applied with ``torch.set_num_threads``, at most one thread per core as torch does at
start-up.

    proc = run_cli("dofnerf.cli.train", "profile=smoke", f"output_root={tmp_path}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Mapping, Optional, Sequence

#: Modules the command server imports once (what every command's start-up spends its time on).
PRELOAD_MODULES = ("torch", "lightning", "dofnerf.runs.run", "dofnerf.train.module")

#: Variables the interpreter reads at start-up only: an environment that changes one of them gets a
#: real subprocess.
STARTUP_VARIABLES = ("PYTHONPATH", "PYTHONHOME", "PYTHONSAFEPATH", "PYTHONNOUSERSITE", "PYTHONSTARTUP",
                     "PYTHONUSERBASE", "PYTHONEXECUTABLE", "PYTHONWARNINGS", "PYTHONDEVMODE")

#: Set to ``1`` to run every command as a real subprocess.
SUBPROCESS_SWITCH = "DOFNERF_TEST_SUBPROCESS"

#: Seconds between the server's checks for finished children while it waits for requests.
SERVER_POLL_S = 0.02

# The command server: reads one JSON request per line on stdin, forks a child per request, answers
# {"id", "pid"} when the child has started and {"pid", "code"} when it has ended (stdout). Single-threaded.
_SERVER = r'''
import importlib, io, json, os, runpy, select, signal, sys, traceback
sys.path[:0] = json.loads(sys.argv[1])
for name in json.loads(sys.argv[2]):
    importlib.import_module(name)
requests, answers = sys.stdin.buffer, sys.stdout
live = set()

def answer(message):
    answers.write(json.dumps(message) + "\n")
    answers.flush()

def reap():
    while live:
        pid, status = os.waitpid(-1, os.WNOHANG)
        if pid == 0:
            return
        live.discard(pid)
        answer({"pid": pid, "code": os.waitstatus_to_exitcode(status)})

def run_child(request):
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    fds = [os.open(os.devnull, os.O_RDONLY)]
    fds += [os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600) for p in (request["stdout"], request["stderr"])]
    for fd, target in enumerate(fds):
        if target != fd:
            os.dup2(target, fd)
            os.close(target)
    sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False), encoding="utf-8")
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), encoding="utf-8", line_buffering=True)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), encoding="utf-8", line_buffering=True)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for sig in (signal.SIGTERM, signal.SIGCHLD, signal.SIGPIPE):
        signal.signal(sig, signal.SIG_DFL)
    threads = request["env"].get("OMP_NUM_THREADS", "")
    if threads.isdigit() and int(threads) > 0:
        import torch
        torch.set_num_threads(min(int(threads), os.cpu_count() or int(threads)))  # as a fresh torch caps it
    sys.argv = [request["module"], *request["args"]]
    sys.modules.pop(request["module"], None)  # run fresh as __main__, as python -m does
    code = 0
    try:
        runpy.run_module(request["module"], run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        if exc.code is None:
            code = 0
        elif isinstance(exc.code, int):
            code = exc.code
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    try:
        import atexit, logging
        atexit._run_exitfuncs()
        logging.shutdown()
    except BaseException:
        traceback.print_exc()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code & 0xFF)

buffer = b""
while True:
    ready, _, _ = select.select([requests], [], [], %(poll)r)
    reap()
    if not ready:
        continue
    chunk = os.read(requests.fileno(), 65536)
    if not chunk:
        for pid in live:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        break
    buffer += chunk
    while b"\n" in buffer:
        line, buffer = buffer.split(b"\n", 1)
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            run_child(request)
        live.add(pid)
        answer({"id": request["id"], "pid": pid})
''' % {"poll": SERVER_POLL_S}


class _CommandServer:
    """The client side of one command server: sends requests, a reader thread collects the answers."""

    def __init__(self) -> None:
        self.env = dict(os.environ)  # the start-up variables its children have
        paths = [p for p in sys.path if p]
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER, json.dumps(paths), json.dumps(list(PRELOAD_MODULES))],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=self.env,
        )
        self._lock = threading.Condition()
        self._next_id = 0
        self._pids: dict[int, int] = {}
        self._codes: dict[int, int] = {}
        self._reader = threading.Thread(target=self._read, name="dofnerf-command-server", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self._proc.stdout:
            message = json.loads(line)
            with self._lock:
                if "id" in message:
                    self._pids[message["id"]] = message["pid"]
                else:
                    self._codes[message["pid"]] = message["code"]
                self._lock.notify_all()
        with self._lock:
            self._lock.notify_all()

    def alive(self) -> bool:
        return self._proc.poll() is None

    def start(self, request: dict) -> int:
        """Fork a child for ``request``; its pid."""
        with self._lock:
            request_id = self._next_id
            self._next_id += 1
            self._proc.stdin.write((json.dumps({**request, "id": request_id}) + "\n").encode())
            self._proc.stdin.flush()
            while request_id not in self._pids:
                if not self.alive():
                    raise RuntimeError(f"the command server exited with status {self._proc.returncode} "
                                       "before it started the command (it could not import its preload modules?)")
                self._lock.wait(1.0)
            return self._pids.pop(request_id)

    def exit_code(self, pid: int, timeout: Optional[float]) -> Optional[int]:
        """The child's exit status once it has ended, or None after ``timeout`` seconds (0: do not wait)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            while pid not in self._codes:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                if not self.alive():
                    raise RuntimeError(f"the command server exited with status {self._proc.returncode}")
                self._lock.wait(remaining if remaining is not None else 1.0)
            return self._codes[pid]


_server: Optional[_CommandServer] = None
_server_lock = threading.Lock()


def _command_server() -> _CommandServer:
    global _server
    with _server_lock:
        if _server is None or not _server.alive():
            _server = _CommandServer()
        return _server


def _needs_fresh_interpreter(env: Mapping[str, str], server_env: Mapping[str, str]) -> bool:
    """True when ``env`` asks for real subprocesses or differs from the server's in a start-up variable."""
    if os.environ.get(SUBPROCESS_SWITCH) == "1" or env.get(SUBPROCESS_SWITCH) == "1":
        return True
    return any(env.get(name) != server_env.get(name) for name in STARTUP_VARIABLES)


class CliProcess:
    """A started command: ``poll()``, ``wait(timeout)``, ``send_signal(sig)``, ``kill()``, ``returncode``
    and ``pid`` as on :class:`subprocess.Popen`; ``communicate(timeout)`` returns (stdout, stderr) text."""

    def __init__(self, module: str, args: Sequence[str], *, cwd: Optional[Path], env: Optional[Mapping[str, str]]):
        self.args = [sys.executable, "-m", module, *args]
        env = {str(k): str(v) for k, v in (os.environ if env is None else env).items()}
        cwd = str(Path(cwd if cwd is not None else os.getcwd()).resolve())
        self._folder = tempfile.TemporaryDirectory(prefix="dofnerf-cli-")
        self._stdout = os.path.join(self._folder.name, "stdout")
        self._stderr = os.path.join(self._folder.name, "stderr")
        self._popen: Optional[subprocess.Popen] = None
        self._server: Optional[_CommandServer] = None
        self.returncode: Optional[int] = None
        server = None if _needs_fresh_interpreter(env, os.environ) else _command_server()
        if server is None or _needs_fresh_interpreter(env, server.env):
            with open(self._stdout, "wb") as out, open(self._stderr, "wb") as err:
                self._popen = subprocess.Popen(self.args, cwd=cwd, env=env, stdout=out, stderr=err,
                                               stdin=subprocess.DEVNULL)
            self.pid = self._popen.pid
        else:
            self._server = server
            self.pid = self._server.start(dict(module=module, args=list(args), cwd=cwd, env=env,
                                               stdout=self._stdout, stderr=self._stderr))

    def _code(self, timeout: Optional[float]) -> Optional[int]:
        if self.returncode is None:
            if self._popen is not None:
                try:
                    self.returncode = self._popen.wait(timeout)
                except subprocess.TimeoutExpired:
                    return None
            else:
                self.returncode = self._server.exit_code(self.pid, timeout)
        return self.returncode

    def poll(self) -> Optional[int]:
        return self._code(0)

    def wait(self, timeout: Optional[float] = None) -> int:
        code = self._code(timeout)
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def output(self) -> tuple[str, str]:
        """What the command has written to stdout and stderr so far."""
        return tuple(Path(p).read_text(encoding="utf-8", errors="replace") if os.path.exists(p) else ""
                     for p in (self._stdout, self._stderr))

    def communicate(self, timeout: Optional[float] = None) -> tuple[str, str]:
        try:
            self.wait(timeout)
        except subprocess.TimeoutExpired as exc:
            self.kill()
            self.wait()
            out, err = self.output()
            self._folder.cleanup()
            raise subprocess.TimeoutExpired(self.args, timeout, output=out, stderr=err) from exc
        out, err = self.output()
        self._folder.cleanup()
        return out, err


def start_cli(module: str, *args: object, cwd: Optional[Path] = None,
              env: Optional[Mapping[str, str]] = None) -> CliProcess:
    """Start ``python -m module *args`` (see the module docstring) and return its :class:`CliProcess`."""
    return CliProcess(module, [str(a) for a in args], cwd=cwd, env=env)


def run_cli(module: str, *args: object, cwd: Optional[Path] = None, env: Optional[Mapping[str, str]] = None,
            timeout: Optional[float] = 600) -> subprocess.CompletedProcess:
    """Run ``python -m module *args`` to the end: a :class:`subprocess.CompletedProcess` with text stdout
    and stderr. Past ``timeout`` seconds it is killed and :class:`subprocess.TimeoutExpired` raised."""
    proc = start_cli(module, *args, cwd=cwd, env=env)
    out, err = proc.communicate(timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
