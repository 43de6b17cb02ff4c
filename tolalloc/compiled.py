"""Compiling CasADi functions and C sources to machine code, leaving nothing behind.

A JIT-compiled function evaluates about five times faster than CasADi's virtual machine. The C
source and the shared object are made in a private temporary directory that is removed as soon
as the library is loaded (the loaded code stays mapped), so no process, worker processes
included, leaves files in the temporary directory; a process killed while it compiles (SIGKILL,
a terminated worker), which cannot clean up, leaves one that the next compilation removes
(:func:`remove_stale_directories`). Without a C compiler, or with ``TOLALLOC_JIT=0``, the
virtual machine (and numpy, for the C sources) is used: the same numbers, slower.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from typing import Any

__all__ = [
    "CHUNK",
    "C_OPTIONS",
    "MappedFunction",
    "PendingLibrary",
    "compile_function",
    "compile_library",
    "jit_enabled",
    "private_directory",
    "remove_stale_directories",
    "start_library",
]


def jit_enabled() -> bool:
    """Whether functions are compiled: a C compiler is found and ``TOLALLOC_JIT`` is not off."""
    if os.environ.get("TOLALLOC_JIT", "1").strip().lower() in ("0", "no", "false", "off"):
        return False
    return shutil.which(os.environ.get("CC", "gcc")) is not None or shutil.which("cc") is not None


_PREFIX = "tolalloc-jit-"
#: A directory of a process that no longer exists is removed once it is this old [s]: a
#: live compilation's directory lasts about a second.
STALE_AFTER = 60.0


def private_directory() -> str:
    """A fresh private temporary directory for compiling, named after this process, after
    removing those that processes stopped without their exit handlers (SIGKILL, SIGTERM, a
    terminated worker) left behind (:func:`remove_stale_directories`)."""
    remove_stale_directories()
    return tempfile.mkdtemp(prefix=f"{_PREFIX}{os.getpid()}-")


def remove_stale_directories() -> None:
    """Remove the compiling directories (``tolalloc-jit-<pid>-*``) in the temporary
    directory whose process no longer exists and that are older than :data:`STALE_AFTER`."""
    import time

    try:
        entries = list(os.scandir(tempfile.gettempdir()))
    except OSError:
        return
    for entry in entries:
        owner = entry.name[len(_PREFIX):].split("-", 1)[0]
        if not entry.name.startswith(_PREFIX) or not owner.isdigit():
            continue
        try:
            if (not entry.is_dir(follow_symlinks=False) or _alive(int(owner))
                    or time.time() - entry.stat(follow_symlinks=False).st_mtime < STALE_AFTER):
                continue
        except OSError:
            continue
        shutil.rmtree(entry.path, ignore_errors=True)


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (ours or another user's)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists, but is not ours
        return True
    return True


def compile_function(function: Any, name: str) -> Any:
    """``function`` compiled to C (the function itself when compiling is off or fails).

    Parameters
    ----------
    function
        A ``casadi.Function`` of SX inputs.
    name
        Name of the compiled function (for CasADi's messages).
    """
    if not jit_enabled():
        return function
    import casadi as ca

    try:
        directory = private_directory()
    except OSError:  # no temporary directory to compile in: the virtual machine serves
        return function
    try:
        inputs = [ca.SX.sym(f"i{k}", function.sparsity_in(k)) for k in range(function.n_in())]
        return ca.Function(
            f"{name}_jit", inputs, function.call(inputs),
            {"jit": True, "compiler": "shell", "jit_cleanup": False, "jit_temp_suffix": True,
             "jit_name": name,
             "jit_options": {"flags": ["-O2"], "verbose": False, "cleanup": False,
                             "directory": directory + os.sep}},
        )
    except Exception:  # no working compiler: the virtual machine gives the same numbers
        return function
    finally:
        shutil.rmtree(directory, ignore_errors=True)


#: Poses per mapped call at most: the speed per pose is flat from 256 up, and larger mapped
#: functions take longer to create.
CHUNK = 1024


class MappedFunction:
    """A CasADi function of one vector, evaluated at many vectors straight into numpy buffers.

    The function is compiled on first use (:func:`compile_function`) and mapped over chunks
    whose sizes are powers of two (64 to :data:`CHUNK`), so that a handful of mapped functions
    serve every call.

    Parameters
    ----------
    function
        A ``casadi.Function`` of one dense input ``(n,)`` and dense outputs ``(w_k,)``.
    name
        Name of the compiled function.
    threads
        Threads that evaluate a chunk's points in parallel (1: serial). The results are the
        same either way: each point is evaluated by the same code.
    """

    def __init__(self, function: Any, name: str, threads: int = 1) -> None:
        self.function = function
        self.name = name
        self.threads = max(1, int(threads))
        self.widths = [int(function.nnz_out(k)) for k in range(function.n_out())]
        self.width = self.widths[0]
        self._compiled: Any = None
        self._maps: dict[int, Any] = {}

    def _map(self, size: int) -> Any:
        if size not in self._maps:
            if self._compiled is None:
                self._compiled = compile_function(self.function, self.name)
            self._maps[size] = (self._compiled.map(size, "thread", self.threads)
                                if self.threads > 1 else self._compiled.map(size))
        return self._maps[size]

    def evaluate(self, points: Any) -> Any:
        """The (first) output at every row of ``points`` ``(N, n)``: an array ``(N, w)``."""
        return self.evaluate_all(points)[0]

    def evaluate_all(self, points: Any) -> list[Any]:
        """Every output at every row of ``points`` ``(N, n)``: arrays ``(N, w_k)``.

        CasADi's column-major ``(n, N)`` input is numpy's C-order ``(N, n)``, so the arrays
        are handed over as raw buffers: no conversion through DM.
        """
        import numpy as np

        points = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        count = points.shape[0]
        outs = [np.empty((count, w)) for w in self.widths]
        if count == 0 or not any(self.widths):
            return outs
        size = min(CHUNK, max(64, 1 << (count - 1).bit_length()))
        buffer, call = self._map(size).buffer()
        full_chunks = count // size
        for index in range(full_chunks):
            # Full chunks are read from and written to the caller's arrays directly.
            block = slice(index * size, (index + 1) * size)
            buffer.set_arg(0, memoryview(points[block].reshape(-1)))
            for k, out in enumerate(outs):
                if out.shape[1]:  # an empty output is left unset (CasADi skips it)
                    buffer.set_res(k, memoryview(out[block].reshape(-1)))  # type: ignore[arg-type]
            call()
        filled = count - full_chunks * size
        if filled:
            inputs = np.empty((size, points.shape[1]))
            results = [np.empty((size, w)) for w in self.widths]
            inputs[:filled] = points[full_chunks * size :]
            inputs[filled:] = points[-1]  # pad the last chunk with a valid point
            buffer.set_arg(0, memoryview(inputs.reshape(-1)))  # type: ignore[arg-type]
            for k, result in enumerate(results):
                if result.shape[1]:
                    buffer.set_res(k, memoryview(result.reshape(-1)))  # type: ignore[arg-type]
            call()
            for out, result in zip(outs, results, strict=True):
                out[full_chunks * size :] = result[:filled]
        return outs



#: Compiler options, tried in turn: optimised for this processor (its vector instructions;
#: the compiled code runs only here), then portable. Never contraction of multiplications and
#: additions into fused operations, nor fast-math: every floating-point operation rounds as
#: the source says.
C_OPTIONS = (
    ("-O3", "-march=native"),
    ("-O2",),
)
#: Longest time a compiler may take before it is stopped (and the numpy rules serve) [s].
COMPILE_SECONDS = 60.0
_C_COMMON = ("-pipe", "-shared", "-fPIC", "-ffp-contract=off", "-fno-fast-math",
             "-fno-math-errno")


class PendingLibrary:
    """A C source being compiled to a shared library in the background: a compiler process
    runs while Python goes on, and a thread loads the library as soon as it is made (trying
    the portable options of :data:`C_OPTIONS` when the first fail).

    The files are made in a private temporary directory (:func:`private_directory`), which the
    thread removes once the library is loaded (or the compiler failed or took longer than
    :data:`COMPILE_SECONDS`, when it is stopped), whether or not anyone asks for the
    library; at exit, a compiler still running is stopped and the directory removed. Made by
    :func:`start_library`; :meth:`result` waits for it.

    Raises
    ------
    OSError
        When the directory or the source cannot be made (the directory is removed).
    """

    def __init__(self, source: str, name: str, compiler: str) -> None:
        import atexit
        import threading

        self.owner = os.getpid()  # a forked child has neither the compiler nor the thread
        self._library: Any = None
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._stopped = False  # no compiler may start (exit)
        self._running = False  # a compiler was started and not yet waited for
        self._process: Any = None
        self.directory = private_directory()
        try:
            c_file = os.path.join(self.directory, f"{name}.c")
            library_path = os.path.join(self.directory, f"{name}.so")
            with open(c_file, "w", encoding="ascii") as stream:
                stream.write(source)
        except OSError:
            shutil.rmtree(self.directory, ignore_errors=True)
            raise
        self._commands = [[compiler, *options, *_C_COMMON, "-o", library_path, c_file, "-lm"]
                          for options in C_OPTIONS]
        atexit.register(self._at_exit)  # before any compiler starts
        threading.Thread(target=self._load, args=(library_path,), daemon=True).start()

    def result(self) -> Any:
        """The loaded library (``ctypes.CDLL``), or None when compiling failed."""
        if os.getpid() != self.owner:
            return None
        self._ready.wait(timeout=2 * COMPILE_SECONDS * len(self._commands))
        return self._library

    def _start(self, command: list[str]) -> bool:
        """Run one compiler command; whether it started. Its own temporary files go to the
        private directory too, and it runs in a session of its own, so that stopping it
        stops its subprocesses."""
        import subprocess

        with self._lock:
            if self._stopped:
                return False
            try:
                self._process = subprocess.Popen(
                    command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL, env={**os.environ, "TMPDIR": self.directory},
                    start_new_session=True)
            except OSError:
                return False
            self._running = True
        return True

    def _finished(self) -> int | None:
        """Wait for the compiler (stopping it after :data:`COMPILE_SECONDS`): its exit code,
        None when it was stopped."""
        import subprocess

        try:
            code = self._process.wait(timeout=COMPILE_SECONDS)
        except subprocess.TimeoutExpired:
            self._stop()
            self._process.wait()
            code = None
        with self._lock:
            self._running = False
        return code

    def _load(self, library_path: str) -> None:
        import ctypes

        try:
            for command in self._commands:
                if self._start(command) and self._finished() == 0:
                    self._library = ctypes.CDLL(library_path)
                    break
        except Exception:  # a failed library: none, the numpy rules serve
            self._library = None
        finally:
            import atexit

            atexit.unregister(self._at_exit)  # nothing is left to clean up at exit
            self._remove()

    def _stop(self) -> None:
        """Stop a running compiler and its subprocesses (its session)."""
        import signal

        with self._lock:
            if self._running and self._process.returncode is None:
                try:
                    os.killpg(self._process.pid, signal.SIGKILL)
                except OSError:  # already gone
                    pass

    def _remove(self) -> None:
        with self._lock:
            shutil.rmtree(self.directory, ignore_errors=True)
        self._ready.set()

    def _at_exit(self) -> None:
        if os.getpid() != self.owner or self._ready.is_set():
            return
        with self._lock:
            self._stopped = True
        self._stop()
        self._ready.wait(timeout=10)
        self._remove()


def start_library(source: str, name: str) -> PendingLibrary | None:
    """Start compiling a C source to a shared library in the background, or None when
    compiling is off (:func:`jit_enabled`).

    Parameters
    ----------
    source
        The C source.
    name
        The library's file name (without extension).
    """
    if not jit_enabled():
        return None
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None:
        return None
    try:
        return PendingLibrary(source, name, compiler)
    except OSError:  # no temporary directory to compile in: the numpy rules serve
        return None


def compile_library(source: str, name: str) -> Any:
    """A C source compiled to a shared library and loaded (``ctypes.CDLL``), or None when
    compiling is off (:func:`jit_enabled`) or fails (see :class:`PendingLibrary`).

    Parameters
    ----------
    source
        The C source.
    name
        The library's file name (without extension).
    """
    pending = start_library(source, name)
    return None if pending is None else pending.result()
