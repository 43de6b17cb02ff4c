"""Studies: many allocations of one problem with swept values, resumable and in parallel.

A study file (docs/reference.md, "Study files") names a problem file, a mode, how the sweeps
combine (``product`` or ``zip``) and the ``[[sweep]]`` keys with their values. Every
combination is a *case* with a stable id: the first 12 hex digits of the sha256 of the
canonical JSON of its sorted ``[key, value]`` pairs (numbers as floats, so ``20`` and ``20.0``
are one case). The order of the sweeps in the file therefore does not change the ids, and a
re-run recognises its cases.

Output directory (default ``reports/<study name>/``):

``results.jsonl``
    The journal: one JSON object a line per finished case, appended by the parent process only,
    flushed and fsync'ed at once. On start a torn last line (no newline: the run was killed while
    writing it) is truncated away, unreadable lines are dropped and duplicate ids are reduced to
    their first record; finished cases are skipped, the rest run. A run killed at any moment and
    re-run therefore ends with every case exactly once.
``study.json``
    What the journal belongs to (the problem's data, its mode). Resuming into a directory that
    holds results of another problem or mode is refused instead of mixing them.
``results.csv``, ``summary.md``, ``pareto.png``, ``heatmap.png`` (two product sweeps)
    Written atomically (temporary file in the same directory, then ``os.replace``) at the end of
    every run.

Execution: local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`, forkserver
start method, a worker initializer that receives the problem once) or an existing Dask
distributed cluster (``scheduler="tcp://host:port"``). Locally the cases are grouped by their
kinematics (:func:`tolalloc.errormodel.kinematics_key`) and sent in chunks, so that a worker
builds each distinct model's CasADi functions once and reuses them (``error_model`` caches per
process); each finished case streams back to the parent through a queue at once. On Dask every
case is one task; each worker process keeps its own model cache.

A case that fails (infeasible requirements, a swept value that makes the problem invalid, a
solver error, even a crashed worker process) is recorded with its reason and never stops the
study.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .caps import MAX_JOBS_PER_CPU, MAX_STUDY_CASES
from .errors import InfeasibleError, ProblemError
from .fileformat import COMBINES, MODES, SETTINGS, STUDY_FILE, SWEEP
from .files import (
    atomic_write,
    check_output_directory,
    check_replaceable,
    read_input,
    sync_directory,
)
from .names import closest, suggest
from .progress import report

# The keys and choices of a study file, from the declarations the schema is made of.
STUDY_KEYS = STUDY_FILE.names
SWEEP_KEYS = SWEEP.names
SETTINGS_KEYS = SETTINGS.names
STATUSES = ("optimal", "infeasible", "error")
JOURNAL = "results.jsonl"
MANIFEST = "study.json"
#: Every file a run reads or writes in its output directory.
OUTPUT_FILES = (JOURNAL, MANIFEST, ".lock", "results.csv", "summary.md", "pareto.png",
                "heatmap.png")
ID_LENGTH = 12

ProgressCallback = Callable[["StudyProgress"], None]


# --------------------------------------------------------------------------- the study file


@dataclass(frozen=True)
class Sweep:
    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Case:
    """One combination of swept values."""

    id: str
    index: int  #: Position in the study's expansion order.
    values: dict[str, Any]  #: Swept key -> value, in the order of the file's sweeps.


@dataclass
class Study:
    """A validated study: the problem's raw data plus the sweeps."""

    name: str
    source: str  #: The study file.
    problem_source: str  #: The problem file (resolved).
    problem_data: dict[str, Any] = field(repr=False)
    mode: str = "exact"
    combine: str = "product"
    sweeps: tuple[Sweep, ...] = ()
    jobs: int | None = None
    certify: bool = True  #: Prove every case's bound (``[study] certify``); off is faster.

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(s.key for s in self.sweeps)

    def cases(self) -> list[Case]:
        return expand(self.sweeps, self.combine)

    def case_data(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """A deep copy of the problem data with the swept values applied."""
        return apply_values(self.problem_data, values)

    def fingerprint(self) -> str:
        settings: dict[str, Any] = {"problem": self.problem_data, "mode": self.mode}
        if not self.certify:  # (kept out of the hash when on, so older journals still match)
            settings["certify"] = False
        return _sha256(settings)


def _canonical(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    return str(value)  # TOML dates and times


def _sha256(document: Any) -> str:
    text = json.dumps(_canonical(document), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def case_id(values: Mapping[str, Any]) -> str:
    """Stable id of a case: independent of the sweeps' order, ``20`` and ``20.0`` alike."""
    pairs = [[key, values[key]] for key in sorted(values)]
    return _sha256(pairs)[:ID_LENGTH]


def expand(sweeps: Sequence[Sweep], combine: str = "product") -> list[Case]:
    """Every case: the cartesian product (the last sweep varies fastest) or the zip."""
    keys = [s.key for s in sweeps]
    if combine == "zip":
        lengths = {len(s.values) for s in sweeps}
        if len(lengths) > 1:
            raise ProblemError("zip needs sweeps of equal length", key="sweep",
                               found=[len(s.values) for s in sweeps])
        rows: Iterable[tuple[Any, ...]] = zip(*(s.values for s in sweeps), strict=True)
    else:
        rows = itertools.product(*(s.values for s in sweeps))
    cases = []
    for index, row in enumerate(rows):
        values = dict(zip(keys, row, strict=True))
        cases.append(Case(case_id(values), index, values))
    return cases


def apply_values(data: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    from .problem import set_dotted

    edited = copy.deepcopy(dict(data))
    for key, value in values.items():
        set_dotted(edited, key, copy.deepcopy(value))
    return edited


def _unknown(table: Mapping[str, Any], allowed: Sequence[str], prefix: str, file: str) -> None:
    for name in table:
        if name not in allowed:
            raise ProblemError("unknown key", file=file,
                               key=f"{prefix}.{name}" if prefix else str(name), found=name,
                               expected="one of " + ", ".join(allowed),
                               suggestion=suggest(str(name), allowed))


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; every mistake is a :class:`ProblemError` (exit 2)."""
    from .problem import read_toml

    path = Path(path)
    return parse_study(read_toml(path), source=str(path))


def parse_study(data: Mapping[str, Any], *, source: str = "<string>",
                base_dir: str | Path | None = None) -> Study:
    """Validate a parsed study file, read its problem and check every sweep key against it.

    Checked before anything runs: unknown keys (with the nearest valid name), ``mode``,
    ``combine``, empty or repeated values, duplicate sweep keys, sweeps of unequal length for
    ``zip``, the problem file itself, and that each sweep key addresses something in the problem
    (``sweep[I].key``). Whether a swept *value* is valid is each case's own business.
    """
    from .problem import parse_problem, read_toml

    file = source
    _unknown(data, STUDY_KEYS, "", file)
    problem_path = _problem_path(data, file, Path(base_dir) if base_dir is not None
                                 else Path(source).parent)
    problem_data = read_toml(problem_path)
    name = data.get("name", Path(source).stem if source != "<string>" else "study")
    if not isinstance(name, str) or not name.strip():
        raise ProblemError("must be a non-empty string", file=file, key="name", found=name)
    mode = data.get("mode", "exact")
    if mode not in MODES:
        raise ProblemError("unknown mode", file=file, key="mode", found=mode,
                           expected='"exact" or "relaxed"', suggestion=suggest(str(mode), MODES))
    combine = data.get("combine", "product")
    if combine not in COMBINES:
        raise ProblemError("unknown combine", file=file, key="combine", found=combine,
                           expected='"product" or "zip"',
                           suggestion=suggest(str(combine), COMBINES))
    jobs, certify = _parse_settings(data, file)
    sweeps = _parse_sweeps(data, file, combine)
    # The problem itself must be valid, and each key must address something in it.
    try:
        parse_problem(problem_data, source=str(problem_path))
    except ProblemError as error:
        raise error.located(file=str(problem_path)) from None
    for index, sweep in enumerate(sweeps):
        _check_key(problem_data, sweep, index, file, str(problem_path))
    return Study(name=name.strip(), source=source, problem_source=str(problem_path),
                 problem_data=problem_data, mode=mode, combine=combine, sweeps=tuple(sweeps),
                 jobs=jobs, certify=certify)


def _problem_path(data: Mapping[str, Any], file: str, base: Path) -> Path:
    """The study's problem file (relative to the study file; default: the built-in one)."""
    from .problem import builtin_problem_path

    if "problem" not in data:
        return builtin_problem_path()
    raw_problem = data["problem"]
    if not isinstance(raw_problem, str) or not raw_problem.strip():
        raise ProblemError("must be the path of a problem file", file=file, key="problem",
                           found=raw_problem, expected='a path such as "femoral_neck.toml"')
    problem_path = Path(raw_problem)
    if not problem_path.is_absolute():
        problem_path = base / problem_path
    if not problem_path.exists():
        raise ProblemError("the problem file does not exist", file=file, key="problem",
                           found=str(problem_path), expected="a path relative to the study file")
    return problem_path


def _parse_settings(data: Mapping[str, Any], file: str) -> tuple[int | None, bool]:
    """The ``[study]`` table: ``jobs`` (None: not set) and ``certify``."""
    settings = data.get("study", {})
    if not isinstance(settings, Mapping):
        raise ProblemError("must be a table", file=file, key="study", found=settings,
                           expected="a [study] table")
    _unknown(settings, SETTINGS_KEYS, "study", file)
    jobs = settings.get("jobs")
    if jobs is not None:
        check_jobs(jobs, file=file, key="study.jobs")
    certify = settings.get("certify", True)
    if not isinstance(certify, bool):
        raise ProblemError("must be true or false", file=file, key="study.certify",
                           found=certify, expected="true (prove every case) or false (faster)")
    return jobs, certify


def max_jobs() -> int:
    """The most local worker processes a study may start: MAX_JOBS_PER_CPU per CPU."""
    return MAX_JOBS_PER_CPU * (os.cpu_count() or 1)


def check_jobs(jobs: Any, *, file: str | None = None, key: str = "--jobs") -> int:
    """``jobs`` checked: a whole number from 1 to :func:`max_jobs` (more would only exhaust
    the memory: every worker holds its own models).

    Parameters
    ----------
    jobs
        The number of local worker processes asked for.
    file, key
        Where it was given (the study file and ``study.jobs``, or the option ``--jobs``).

    Raises
    ------
    ProblemError
        For anything but a whole number in range.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= max_jobs():
        raise ProblemError("must be a whole number of worker processes", file=file, key=key,
                           found=jobs, expected=f"from 1 to {max_jobs()} ({MAX_JOBS_PER_CPU} "
                           f"per CPU of this machine)")
    return jobs


def _parse_sweeps(data: Mapping[str, Any], file: str, combine: str) -> list[Sweep]:
    """The ``[[sweep]]`` tables: distinct keys, non-empty distinct values, equal lengths for
    ``zip``."""
    raw_sweeps = data.get("sweep")
    if not isinstance(raw_sweeps, list) or not raw_sweeps:
        raise ProblemError("a study needs at least one [[sweep]]", file=file, key="sweep",
                           found=raw_sweeps,
                           expected='[[sweep]] tables with key = "..." and values = [...]')
    sweeps: list[Sweep] = []
    seen: dict[str, int] = {}
    for index, item in enumerate(raw_sweeps):
        sweeps.append(_parse_sweep(item, f"sweep[{index}]", file))
        key = sweeps[-1].key
        if key in seen:
            raise ProblemError(f"the key is swept twice (also in sweep[{seen[key]}])",
                               file=file, key=f"sweep[{index}].key", found=key,
                               expected="each key in one [[sweep]]")
        seen[key] = index
    lengths = [len(s.values) for s in sweeps]
    cases = lengths[0] if combine == "zip" else math.prod(lengths)
    if cases > MAX_STUDY_CASES:
        raise ProblemError(f"the sweeps make {cases:.3g} cases", file=file, key="sweep",
                           found=lengths, expected=f"at most {MAX_STUDY_CASES} cases (split "
                           "the study)")
    if combine == "zip" and len(set(lengths)) > 1:
        longest = max(range(len(lengths)), key=lambda i: lengths[i])
        shortest = min(range(len(lengths)), key=lambda i: lengths[i])
        raise ProblemError(
            f'combine = "zip" needs sweeps of equal length; sweep[{shortest}] has '
            f"{lengths[shortest]} values, sweep[{longest}] has {lengths[longest]}",
            file=file, key=f"sweep[{shortest}].values", found=lengths,
            expected='equally long values arrays, or combine = "product"')
    return sweeps


def _parse_sweep(item: Any, prefix: str, file: str) -> Sweep:
    if not isinstance(item, Mapping):
        raise ProblemError("must be a table", file=file, key=prefix, found=item,
                           expected="a [[sweep]] table with key and values")
    _unknown(item, SWEEP_KEYS, prefix, file)
    key = item.get("key")
    if not isinstance(key, str) or not key.strip() or any(not part for part in key.split(".")):
        raise ProblemError("a sweep needs a key: a dotted path into the problem file",
                           file=file, key=f"{prefix}.key", found=key,
                           expected='e.g. "requirements.axis.limit" or "tolerances.joint.span"')
    values = item.get("values")
    if not isinstance(values, list) or not values:
        raise ProblemError("a sweep needs a non-empty array of values", file=file,
                           key=f"{prefix}.values", found=values,
                           expected="an array such as [0.02, 0.03]")
    for index, value in enumerate(values):
        if not _finite(value):
            raise ProblemError("a swept value must be finite (TOML's nan and inf are not "
                               "values of a problem)", file=file,
                               key=f"{prefix}.values[{index}]", found=value,
                               expected="finite numbers")
    canonical = [json.dumps(_canonical(v), sort_keys=True) for v in values]
    if len(set(canonical)) != len(canonical):
        repeated = next(v for v, c in zip(values, canonical, strict=True)
                        if canonical.count(c) > 1)
        raise ProblemError("a value repeats (each case would run twice)", file=file,
                           key=f"{prefix}.values", found=repeated, expected="distinct values")
    return Sweep(key, tuple(values))


def _finite(value: Any) -> bool:
    """Whether no number inside ``value`` (a scalar, an array or a table) is NaN or infinite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    if isinstance(value, Mapping):
        return all(_finite(v) for v in value.values())
    return True


def _check_key(data: Mapping[str, Any], sweep: Sweep, index: int, file: str,
               problem_file: str) -> None:
    from .problem import parse_problem

    where = f"sweep[{index}].key"
    try:
        edited = apply_values(data, {sweep.key: sweep.values[0]})
    except ProblemError as error:
        reason = "" if "addresses nothing" in error.message else f" ({error.message})"
        raise ProblemError(
            f"{sweep.key!r} addresses nothing in the problem file {problem_file}{reason}",
            file=file, key=where, found=sweep.key,
            expected=error.expected or "a dotted path into the problem file",
            suggestion=_key_suggestion(sweep.key, error.suggestion),
        ) from None
    # A new key inside an existing table is accepted by set_dotted (an optional key such as a
    # parameter's span); a misspelt one shows up as an "unknown key" at exactly that path.
    try:
        parse_problem(edited, source=problem_file)
    except ProblemError as error:
        if error.key == sweep.key and error.message == "unknown key":
            raise ProblemError(
                f"{sweep.key!r} addresses nothing in the problem file {problem_file}",
                file=file, key=where, found=sweep.key, expected=error.expected,
                suggestion=_key_suggestion(sweep.key, error.suggestion),
            ) from None
        # Any other error is about the value: that case fails, the study runs.


def _key_suggestion(key: str, suggestion: str | None) -> str | None:
    """The whole suggested key, from the suggestion for one part of it."""
    if not suggestion:
        return None
    parts = key.split(".")
    part = closest(suggestion, parts)
    if part is not None:
        parts[parts.index(part)] = suggestion
        return ".".join(parts)
    return suggestion


# --------------------------------------------------------------------------- one case


def _jsonable(value: Any) -> Any:
    """Plain JSON: numpy scalars to Python, non-finite numbers to null."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    item = getattr(value, "item", None)
    if callable(item):
        return _jsonable(item())
    return str(value)


def solve_case(data: Mapping[str, Any], source: str, mode: str, case: Case,
               certify: bool = True) -> dict[str, Any]:
    """Run one case (deep copy, swept values, validation, allocation); never raises."""
    start = time.perf_counter()
    record: dict[str, Any] = {
        "case": case.id, "values": dict(case.values), "status": "error", "total_cost": None,
        "parameters": {}, "requirements": [], "error": None,
    }
    try:
        from .allocation import allocate
        from .problem import parse_problem

        problem = parse_problem(apply_values(data, case.values), source=source)
        document = allocate(problem, mode=mode,  # type: ignore[arg-type]
                            certify=certify).to_dict()
        record.update(
            status="optimal" if document.get("status", "optimal") == "optimal" else "error",
            total_cost=document.get("total_cost"),
            parameters=document.get("parameters", {}),
            requirements=document.get("requirements", []),
            certified=document.get("certified"),
        )
        if record["status"] != "optimal":
            record["error"] = f"allocation status {document.get('status')!r}"
    except InfeasibleError as error:
        record.update(status="infeasible", error=str(error),
                      diagnosis=getattr(error, "diagnosis", []))
    except ProblemError as error:
        record.update(status="error", error=f"invalid problem: {error}")
    except Exception as error:  # a solver failure: this case's, never the study's
        record.update(status="error", error=f"{type(error).__name__}: {error}")
    record["seconds"] = round(time.perf_counter() - start, 6)
    return _jsonable(record)


# Worker-process state (local processes): set once by the initializer.
_WORKER: dict[str, Any] = {}


def _init_worker(queue: Any, lifeline: Any, data: dict[str, Any], source: str,
                 mode: str, certify: bool = True, threads: int | None = None) -> None:
    import signal
    import threading

    # Ctrl-C is the parent's to handle: it stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    queue.cancel_join_thread()
    if threads is not None:  # the workers share the CPUs (unless the user said otherwise)
        os.environ.setdefault("TOLALLOC_THREADS", str(threads))
    _WORKER.update(queue=queue, data=data, source=source, mode=mode, certify=certify)

    def watch() -> None:
        # Only the study's process holds the other end: end of file means it is gone (even
        # by kill -9), and nobody will read our results. Leave at once.
        with contextlib.suppress(BaseException):
            lifeline.recv()
        os._exit(0)

    threading.Thread(target=watch, name="tolalloc-lifeline", daemon=True).start()
    with contextlib.suppress(Exception):  # warm the imports; a failure shows per case
        from . import allocation  # noqa: F401


def _run_chunk(cases: list[Case]) -> int:
    queue = _WORKER["queue"]
    for case in cases:
        queue.put(("start", case.id, os.getpid()))
        record = solve_case(_WORKER["data"], _WORKER["source"], _WORKER["mode"], case,
                            _WORKER.get("certify", True))
        queue.put(("done", case.id, record))
    return len(cases)


def _dask_case(payload: tuple[dict[str, Any], str, str, bool], case: Case) -> dict[str, Any]:
    data, source, mode, certify = payload
    return solve_case(data, source, mode, case, certify)


# --------------------------------------------------------------------------- the journal


def read_journal(path: str | Path, *, repair: bool = True) -> dict[str, dict[str, Any]]:
    """Finished cases by id, in journal order.

    A torn last line (no trailing newline) is ignored and, with ``repair``, truncated away;
    unreadable lines are dropped and duplicate ids keep their first record (the journal is then
    rewritten atomically, each case once).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return {}
    end = raw.rfind(b"\n") + 1
    if end < len(raw) and repair:
        with open(path, "r+b") as handle:
            handle.truncate(end)
            handle.flush()
            os.fsync(handle.fileno())
    records: dict[str, dict[str, Any]] = {}
    clean = True
    for line in raw[:end].splitlines():
        if not line.strip():
            clean = False
            continue
        try:
            record = json.loads(line)
        except ValueError:
            clean = False
            continue
        if not isinstance(record, dict) or not isinstance(record.get("case"), str):
            clean = False
            continue
        if record["case"] in records:
            clean = False
            continue
        records[record["case"]] = record
    if not clean and repair:
        atomic_write(path, "".join(_journal_line(r) for r in records.values()))
    return records


def _journal_line(record: Mapping[str, Any]) -> str:
    return json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n"


class Journal:
    """The append-only journal; one writer (the parent), every line fsync'ed."""

    def __init__(self, path: Path) -> None:
        self.path = path
        existed = path.exists()
        self._handle = open(path, "ab")
        if not existed:
            sync_directory(path.parent)

    def append(self, record: Mapping[str, Any]) -> None:
        self._handle.write(_journal_line(record).encode("utf-8"))
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        self._handle.close()


@contextlib.contextmanager
def _directory_lock(directory: Path) -> Iterator[None]:
    """Only one run writes into a directory at a time (released by the kernel on any exit)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    handle = open(directory / ".lock", "a")
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ProblemError("another study run is writing into this directory",
                               file=str(directory),
                               expected="one run per output directory (or another --out)") from None
        yield
    finally:
        handle.close()


# --------------------------------------------------------------------------- running


@dataclass
class StudyProgress:
    total: int  #: Cases in the study.
    done: int  #: Finished (this run and earlier runs).
    failed: int  #: Finished with status infeasible or error.
    skipped: int  #: Finished by an earlier run.
    record: dict[str, Any] | None = None  #: The case just finished (None at the start).


@dataclass
class StudyResult:
    study: Study
    out: Path
    cases: list[Case]
    records: dict[str, dict[str, Any]]  #: By case id, the study's cases only.
    skipped: int
    ran: int
    seconds: float
    files: dict[str, str] = field(default_factory=dict)
    backend: str = "processes"
    jobs: int | None = None

    @property
    def done(self) -> int:
        return sum(1 for c in self.cases if c.id in self.records)

    @property
    def failed(self) -> int:
        return sum(1 for c in self.cases
                   if c.id in self.records and self.records[c.id]["status"] != "optimal")

    def ordered(self) -> list[dict[str, Any]]:
        """The records in the study's case order."""
        return [self.records[c.id] for c in self.cases if c.id in self.records]

    def to_dict(self) -> dict[str, Any]:
        statuses = {s: 0 for s in STATUSES}
        for record in self.ordered():
            statuses[record["status"]] = statuses.get(record["status"], 0) + 1
        optimal = [r for r in self.ordered() if r["status"] == "optimal"
                   and r.get("total_cost") is not None]
        cheapest = min(optimal, key=lambda r: r["total_cost"]) if optimal else None
        return {
            "cases": len(self.cases),
            "done": self.done,
            "failed": self.failed,
            "out": str(self.out),
            "study": self.study.name,
            "problem": self.study.problem_source,
            "mode": self.study.mode,
            "combine": self.study.combine,
            "keys": list(self.study.keys),
            "statuses": statuses,
            "skipped": self.skipped,
            "ran": self.ran,
            "seconds": round(self.seconds, 3),
            "backend": self.backend,
            "jobs": self.jobs,
            "cheapest": None if cheapest is None else {
                "case": cheapest["case"], "values": cheapest["values"],
                "total_cost": cheapest["total_cost"]},
            "files": dict(self.files),
            "results": [{"case": r["case"], "values": r["values"], "status": r["status"],
                         "total_cost": r.get("total_cost"), "certified": r.get("certified"),
                         "error": r.get("error")} for r in self.ordered()],
        }


def default_out(study: Study) -> Path:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", study.name).strip("._") or "study"
    return Path("reports") / slug


def run_study(
    study: Study | str | Path,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    out: str | Path | None = None,
    progress: ProgressCallback | None = None,
    fresh: bool = False,
) -> StudyResult:
    """Run every case not yet in ``out/results.jsonl``, then write the result files.

    Parameters
    ----------
    study
        The study, or the path of its file.
    jobs
        Local worker processes, from 1 to :func:`max_jobs` (default: the study's ``[study]
        jobs``, else ``os.cpu_count()``); ignored with ``scheduler``.
    scheduler
        The address of an existing Dask distributed scheduler (``tcp://host:8786``): the
        cluster's workers then run the cases.
    out
        The output directory (default: :func:`default_out`).
    progress
        Called in the calling process at the start and after each finished case.
    fresh
        Discard the results already in ``out`` (of this study or another) and run every
        case again, instead of resuming.

    Raises
    ------
    ProblemError
        Before anything is created in ``out``: a wrong output directory, a wrong ``jobs``, a
        malformed or unreachable scheduler; and, before anything runs, results in ``out`` of
        another problem or mode (naming what differs) unless ``fresh``.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    jobs = check_jobs(jobs) if jobs is not None else (study.jobs or os.cpu_count() or 1)
    directory = check_output_directory(out if out is not None else default_out(study),
                                       option="--out")
    check_replaceable(directory, OUTPUT_FILES, option="--out")
    client = _connect(scheduler) if scheduler else None  # before anything is created
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with _directory_lock(directory):
            _check_manifest(study, directory, fresh)
            return _run_cases(study, directory, jobs, client, progress)
    finally:
        if client is not None:
            client.close()


def _run_cases(study: Study, directory: Path, jobs: int, client: Any,
               progress: ProgressCallback | None) -> StudyResult:
    """The pending cases of ``study`` into the journal of ``directory``, then the outputs."""
    cases = study.cases()
    clock = time.perf_counter()
    journal_path = directory / JOURNAL
    finished = read_journal(journal_path)
    wanted = {c.id for c in cases}
    records = {k: v for k, v in finished.items() if k in wanted}
    pending = [c for c in cases if c.id not in records]
    skipped = len(records)
    state = StudyProgress(total=len(cases), done=skipped,
                          failed=sum(1 for r in records.values() if r["status"] != "optimal"),
                          skipped=skipped)

    def tell() -> None:
        report("study", cases=f"{state.done}/{state.total}", failed=state.failed)
        if progress:
            progress(state)

    tell()
    journal = Journal(journal_path)
    try:
        def finish(record: dict[str, Any]) -> None:
            if record["case"] in records:  # never twice
                return
            journal.append(record)
            records[record["case"]] = record
            state.done += 1
            state.failed += record["status"] != "optimal"
            state.record = record
            tell()

        if pending and client is not None:
            _run_dask(study, pending, client, finish)
        elif pending:
            _run_local(study, pending, min(jobs, len(pending)), finish)
    finally:
        journal.close()
    result = StudyResult(study=study, out=directory, cases=cases, records=records,
                         skipped=skipped, ran=len(records) - skipped,
                         seconds=time.perf_counter() - clock,
                         backend="dask" if client is not None else "processes",
                         jobs=None if client is not None else jobs)
    result.files = write_outputs(result)
    result.seconds = time.perf_counter() - clock
    return result


def _manifest(study: Study) -> dict[str, Any]:
    """What ``study.json`` records: what the journal's results depend on, and where from."""
    return {"study": study.name, "source": study.source, "problem": study.problem_source,
            "mode": study.mode, "certify": study.certify, "fingerprint": study.fingerprint(),
            "problem_sha256": _sha256(study.problem_data),
            "problem_data": _canonical(study.problem_data), "keys": list(study.keys)}


def _check_manifest(study: Study, directory: Path, fresh: bool) -> None:
    """Refuse to resume results of another problem or mode (saying what differs), unless
    ``fresh``, which discards them; then record this study's manifest."""
    path, journal = directory / MANIFEST, directory / JOURNAL
    manifest = _manifest(study)
    if fresh:
        if journal.exists():
            atomic_write(journal, "")
    elif path.exists() and journal.exists() and journal.stat().st_size > 0:
        try:
            previous = json.loads(read_input(path))
        except (ProblemError, ValueError):
            previous = {}
        if not isinstance(previous, dict):
            previous = {}
        if previous.get("fingerprint") not in (None, manifest["fingerprint"]):
            raise ProblemError(
                f"{journal} holds results of another study: "
                + "; ".join(manifest_differences(previous, manifest))
                + "; resuming would mix them", key="--out",
                expected="--fresh to discard them and run every case again, or another --out")
    atomic_write(path, json.dumps(manifest, indent=2) + "\n")


def manifest_differences(previous: Mapping[str, Any], current: Mapping[str, Any],
                         most: int = 3) -> list[str]:
    """What differs between two ``study.json`` manifests, for a reader.

    Parameters
    ----------
    previous, current
        The manifest in the directory and the one of this run.
    most
        Most keys of the problem named; the others are counted.

    Returns
    -------
    list of str
        ``mode was 'exact', now 'relaxed'``, ``the problem's parameters.la.value was 100.0,
        now 120.0``, ...; a manifest written before the problem's content was recorded gives
        only that the content differs.
    """
    out = [f"{name} was {previous.get(name)!r}, now {current.get(name)!r}"
           for name in ("mode", "certify") if name in previous
           and previous.get(name) != current.get(name)]
    if previous.get("certify") is None and current.get("certify") is False:
        out.append("certify was on, now off")
    before = previous.get("problem_data")
    if isinstance(before, Mapping):
        changes = _differences(before, current["problem_data"], "")
        out += [f"the problem's {key} was {_brief(old)}, now {_brief(new)}"
                for key, old, new in changes[:most]]
        if len(changes) > most:
            out.append(f"and {len(changes) - most} more keys of the problem")
    elif previous.get("fingerprint") != current.get("fingerprint") and not out:
        out.append(f"the problem's content differs (of {previous.get('problem')})")
    return out or ["the problem's content differs"]


def _differences(old: Any, new: Any, key: str) -> list[tuple[str, Any, Any]]:
    """Key paths (``parameters.la.value``, ``requirements[1].limit``) where two documents
    differ, with both values (None where a key is missing)."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out = []
        for name in [*old, *(k for k in new if k not in old)]:
            path = f"{key}.{name}" if key else str(name)
            out += _differences(old.get(name), new.get(name), path)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for i, (a, b) in enumerate(zip(old, new, strict=True))
                for d in _differences(a, b, f"{key}[{i}]")]
    return [] if _canonical(old) == _canonical(new) else [(key, old, new)]


def _brief(value: Any) -> str:
    text = "absent" if value is None else json.dumps(value, sort_keys=True)
    return text if len(text) <= 40 else text[:37] + "..."


def _chunks(study: Study, cases: Sequence[Case], jobs: int) -> list[list[Case]]:
    """Cases grouped by kinematics (and within a group ordered by the values other than limits),
    each group cut into about 4 chunks per worker share.

    A worker builds a group's model once whichever of its chunks it runs, so the chunks can be
    small enough to balance the load; only cases of different kinematics are kept apart.
    """
    from .errormodel import kinematics_key
    from .problem import parse_problem

    groups: dict[Any, list[Case]] = {}
    if all(_kinematics_neutral(key) for key in study.keys):
        groups[None] = list(cases)  # one model serves every case: no need to parse them
    for case in cases if not groups else ():
        try:
            key: Any = kinematics_key(parse_problem(study.case_data(case.values),
                                                    source=study.problem_source))
        except Exception:  # an invalid case fails in its worker, quickly
            key = ("invalid",)
        try:
            hash(key)
        except TypeError:
            key = repr(key)
        groups.setdefault(key, []).append(case)
    chunks: list[list[Case]] = []
    total = len(cases)
    # Cases that differ only in their limits ask the same tolerances of the same model: kept
    # next to each other they land in one worker, which then reuses the searches and proofs
    # it made for the earlier ones (see tolalloc.analysis and tolalloc.certification).
    others = [k for k in study.keys if not k.startswith("requirements.")]

    def neighbours(case: Case) -> list[str]:
        return [json.dumps(_jsonable(case.values[k]), sort_keys=True) for k in others]

    for group in sorted(groups.values(), key=len, reverse=True):
        group = sorted(group, key=neighbours)
        count = min(len(group), max(1, math.ceil(4 * jobs * len(group) / total)))
        size = math.ceil(len(group) / count)
        # Runs of neighbours stay whole when they are no larger than twice a chunk, and
        # smaller runs are packed together up to a chunk.
        runs = [list(run) for _, run in itertools.groupby(group, key=neighbours)]
        current: list[Case] = []
        for run in runs:
            if len(run) > 2 * size:
                chunks += [run[i:i + size] for i in range(0, len(run), size)]
                continue
            if current and len(current) + len(run) > size:
                chunks.append(current)
                current = []
            current += run
        if current:
            chunks.append(current)
    # The last chunks halved, so that the workers finish at about the same time.
    if len(chunks) > jobs:
        tail = [part for chunk in chunks[-jobs:]
                for part in (chunk[:len(chunk) // 2], chunk[len(chunk) // 2:]) if part]
        chunks = chunks[:-jobs] + tail
    return chunks


def _kinematics_neutral(key: str) -> bool:
    """Whether a swept key cannot change :func:`tolalloc.errormodel.kinematics_key`."""
    parts = key.split(".")
    if parts[0] in ("requirements", "tolerances", "workspace", "problem"):
        return True
    return (parts[0] == "parameters" and len(parts) == 3
            and parts[2] in ("value", "range", "size", "span", "weight"))


def _run_local(study: Study, pending: Sequence[Case], jobs: int,
               finish: Callable[[dict[str, Any]], None]) -> None:
    import multiprocessing
    import queue as queue_module
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload(["tolalloc.studies", "tolalloc.allocation"])
    remaining = list(pending)
    attempts = 0
    while remaining:
        attempts += 1
        by_id = {c.id: c for c in remaining}
        messages = context.Queue()
        lifeline, keep_alive = context.Pipe(duplex=False)  # workers get the reading end
        running: dict[str, int] = {}  # case id -> worker pid
        workers = min(jobs, len(remaining))
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                   initializer=_init_worker,
                                   initargs=(messages, lifeline, study.problem_data,
                                             study.problem_source, study.mode, study.certify,
                                             max(1, (os.cpu_count() or 1) // workers)))
        broken = False
        try:
            futures = [pool.submit(_run_chunk, chunk)
                       for chunk in _chunks(study, remaining, jobs)]
            quiet_since: float | None = None
            while by_id:
                try:
                    message = messages.get(timeout=0.2)
                except queue_module.Empty:
                    failed = [f for f in futures if f.done() and f.exception() is not None]
                    if failed:
                        error = failed[0].exception()
                        if isinstance(error, BrokenProcessPool):
                            broken = True
                            break
                        raise error from None  # type: ignore[misc]
                    if all(f.done() for f in futures):
                        # Every chunk returned; wait a little for messages still in flight.
                        quiet_since = quiet_since or time.monotonic()
                        if time.monotonic() - quiet_since > 5.0:
                            break
                    continue
                quiet_since = None
                if message[0] == "start":
                    running[message[1]] = message[2]
                elif message[0] == "done":
                    running.pop(message[1], None)
                    if by_id.pop(message[1], None) is not None:
                        finish(message[2])
        except BaseException:
            _stop(pool)
            raise
        if broken:
            # A worker process died (crash, out of memory): take what arrived, record the
            # cases that were running as errors, and run the rest in a new pool.
            with contextlib.suppress(Exception):
                while True:
                    message = messages.get(timeout=0.5)
                    if message[0] == "done" and by_id.pop(message[1], None) is not None:
                        running.pop(message[1], None)
                        finish(message[2])
            for running_id in list(running):
                case = by_id.pop(running_id, None)
                if case is not None:
                    finish(_failure(case, "the worker process died while solving this case"))
            _stop(pool)
        else:
            pool.shutdown(wait=True)
        messages.close()
        messages.join_thread()
        lifeline.close()
        keep_alive.close()
        remaining = list(by_id.values())
        if remaining and attempts >= 3:
            for case in remaining:
                finish(_failure(case, "no result came back from the worker processes"))
            remaining = []


def _stop(pool: Any) -> None:
    """Stop a pool now: cancel what has not started, terminate our worker processes."""
    processes = list(getattr(pool, "_processes", {}).values() or [])
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(5)
    if manager is not None:
        # Python 3.11's exit handler wakes the pool's manager thread through a pipe that
        # thread closes without a lock (EBADF traceback at exit): let it finish first.
        manager.join(10)


#: Protocols of a Dask scheduler address (``inproc`` is an in-process cluster's).
DASK_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
#: How long to wait for a Dask scheduler to answer. [s]
CONNECT_SECONDS = 5.0
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?"
_HOST = re.compile(rf"{_LABEL}(\.{_LABEL})*")


def check_scheduler_address(address: str) -> str:
    """A Dask scheduler address checked for its form, without connecting.

    Parameters
    ----------
    address
        ``PROTOCOL://HOST:PORT`` (protocol one of :data:`DASK_PROTOCOLS`), or ``HOST:PORT``
        (tcp); the host a name, an IPv4 address or a bracketed IPv6 address, the port from 1
        to 65535. ``inproc://...`` (an in-process cluster) is taken as it is.

    Returns
    -------
    str
        The address, stripped.

    Raises
    ------
    ProblemError
        For a malformed address (exit 2), naming what is wrong, before Dask sees it (Dask
        would wait for its timeout and print its own traceback).
    """
    import ipaddress

    def fail(message: str) -> ProblemError:
        return ProblemError(message, key="--scheduler", found=address,
                            expected="a scheduler address such as tcp://host:8786")

    text = address.strip()
    protocol, separator, location = text.partition("://")
    if not separator:
        protocol, location = "tcp", text
    if protocol not in DASK_PROTOCOLS:
        raise fail(f"unknown protocol {protocol!r} (Dask speaks {', '.join(DASK_PROTOCOLS)})")
    if protocol == "inproc":
        return text
    host, colon, port = location.rpartition(":")
    if not colon or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise fail("no port number from 1 to 65535 after the host")
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise fail(f"{host} is not an IPv6 address") from None
    elif re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise fail(f"{host} is not an IPv4 address") from None
    elif not _HOST.fullmatch(host):
        raise fail(f"{host!r} is not a host name")
    return text


def _connect(scheduler: str) -> Any:
    """A Dask client of the scheduler: its address checked first, then a short connection
    attempt (Dask's own messages silenced: the error says what went wrong)."""
    import logging

    address = check_scheduler_address(scheduler)
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - optional dependency
        raise ProblemError("--scheduler needs dask.distributed", key="--scheduler",
                           found=scheduler, expected="pip install 'tolalloc[dask]'") from None
    quiet = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")]
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.CRITICAL)
    try:
        return Client(address, timeout=CONNECT_SECONDS, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise ProblemError(f"cannot connect to the Dask scheduler within {CONNECT_SECONDS:g} s "
                           f"({error})", key="--scheduler", found=scheduler,
                           expected="the address of a running scheduler, e.g. tcp://host:8786"
                           ) from None
    finally:
        for logger, level in zip(quiet, levels, strict=True):
            logger.setLevel(level)


def _run_dask(study: Study, pending: Sequence[Case], client: Any,
              finish: Callable[[dict[str, Any]], None]) -> None:
    from distributed import as_completed

    [payload] = client.scatter([(study.problem_data, study.problem_source, study.mode,
                                 study.certify)], broadcast=True, hash=False)
    futures = []
    cases_by_key: dict[str, Case] = {}
    for case in pending:
        future = client.submit(_dask_case, payload, case, pure=False,
                               key=f"tolalloc-case-{case.id}-{uuid.uuid4().hex[:8]}")
        futures.append(future)
        cases_by_key[str(future.key)] = case
    for future in as_completed(futures, loop=client.loop):
        case = cases_by_key[str(future.key)]
        try:
            record = future.result()
        except Exception as error:  # a worker died repeatedly, or the task was lost
            record = _failure(case, f"dask: {type(error).__name__}: {error}")
        finish(record)
        future.release()


def _failure(case: Case, message: str) -> dict[str, Any]:
    return _jsonable({"case": case.id, "values": dict(case.values), "status": "error",
                      "total_cost": None, "parameters": {}, "requirements": [],
                      "error": message, "seconds": None})


# --------------------------------------------------------------------------- results


def requirement_label(requirement: Mapping[str, Any]) -> str:
    label = f"{requirement.get('output')}.{requirement.get('component')}"
    if requirement.get("method", "worst-case") != "worst-case":
        label += f"[{requirement['method']}]"
    return label


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, list | dict):
        return json.dumps(value)
    return value


def results_csv(result: StudyResult) -> str:
    """One row per case in the study's order: values, status, cost, choices, worst cases."""
    rows = result.ordered()
    parameters: list[str] = []
    requirements: list[str] = []
    for record in rows:
        for name in record.get("parameters") or {}:
            if name not in parameters:
                parameters.append(name)
        for requirement in record.get("requirements") or []:
            label = requirement_label(requirement)
            if label not in requirements:
                requirements.append(label)
    keys = list(result.study.keys)
    header = ["case", *keys, "status", "total_cost"]
    for name in parameters:
        header += [f"{name}.choice", f"{name}.tolerance"]
    header += [f"{label}.worst_case" for label in requirements]
    header += ["error"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for record in rows:
        line = [record["case"], *(_cell(record["values"].get(k)) for k in keys),
                record["status"], _cell(record.get("total_cost"))]
        params = record.get("parameters") or {}
        for name in parameters:
            entry = params.get(name) or {}
            line += [_cell(entry.get("choice")), _cell(entry.get("tolerance"))]
        worst = {requirement_label(r): r.get("worst_case")
                 for r in record.get("requirements") or []}
        line += [_cell(worst.get(label)) for label in requirements]
        line += [_cell(record.get("error"))]
        writer.writerow(line)
    return buffer.getvalue()


def _md(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, list | dict) else str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def summary_markdown(result: StudyResult, figures: Sequence[str]) -> str:
    study = result.study
    document = result.to_dict()
    lines = [
        f"# Study: {study.name}",
        "",
        f"- study file: `{study.source}`",
        f"- problem: `{study.problem_source}`",
        f"- mode: {study.mode}; combine: {study.combine}; swept: "
        + ", ".join(f"`{k}`" for k in study.keys),
        f"- cases: {document['cases']}; done: {document['done']}; failed: {document['failed']} "
        + "(" + ", ".join(f"{k} {v}" for k, v in document["statuses"].items()) + ")",
        "- files: [results.csv](results.csv), [results.jsonl](results.jsonl) (one JSON line "
        "per case)",
        "",
    ]
    if document["cheapest"]:
        cheapest = document["cheapest"]
        lines += [f"Cheapest optimal case: `{cheapest['case']}` "
                  + ", ".join(f"{k} = {_md(v)}" for k, v in cheapest["values"].items())
                  + f": total cost {cheapest['total_cost']:.6g}.", ""]
    if figures:
        lines += ["## Figures", ""]
        for name in figures:
            lines += [f"![{name}]({name})", ""]
    failures = [r for r in result.ordered() if r["status"] != "optimal"]
    if failures:
        lines += ["## Failed cases", "", "| case | " + " | ".join(study.keys)
                  + " | status | reason |",
                  "|---|" + "---|" * len(study.keys) + "---|---|"]
        for record in failures:
            lines.append(f"| `{record['case']}` | "
                         + " | ".join(_md(record["values"].get(k)) for k in study.keys)
                         + f" | {record['status']} | {_md(record.get('error') or '')} |")
        lines.append("")
    lines += ["## Cases", "", "| case | " + " | ".join(study.keys) + " | status | total cost |",
              "|---|" + "---|" * len(study.keys) + "---|---:|"]
    for record in result.ordered():
        cost = record.get("total_cost")
        lines.append(f"| `{record['case']}` | "
                     + " | ".join(_md(record["values"].get(k)) for k in study.keys)
                     + f" | {record['status']} | {'-' if cost is None else f'{cost:.6g}'} |")
    missing = len(result.cases) - result.done
    if missing:
        lines += ["", f"{missing} case(s) not finished yet: run the study again to complete it."]
    return "\n".join(lines) + "\n"


def write_outputs(result: StudyResult) -> dict[str, str]:
    """results.csv, the figures and summary.md, each written atomically."""
    directory = result.out
    files = {"journal": str(directory / JOURNAL)}
    atomic_write(directory / "results.csv", results_csv(result))
    files["csv"] = str(directory / "results.csv")
    figures: list[str] = []
    rows = result.ordered()
    if rows:
        from .figures import png_bytes, study_heatmap_figure, study_pareto_figure

        keys = list(result.study.keys)
        png = png_bytes(study_pareto_figure(rows, keys, title=result.study.name))
        atomic_write(directory / "pareto.png", png)
        figures.append("pareto.png")
        if len(keys) == 2 and result.study.combine == "product":
            png = png_bytes(study_heatmap_figure(rows, keys, title=result.study.name))
            atomic_write(directory / "heatmap.png", png)
            figures.append("heatmap.png")
    for name in figures:
        files[Path(name).stem] = str(directory / name)
    atomic_write(directory / "summary.md", summary_markdown(result, figures))
    files["summary"] = str(directory / "summary.md")
    return files
