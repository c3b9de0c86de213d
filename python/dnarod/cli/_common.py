"""Helpers shared by the CLI commands: list options, progress bars, error reporting and the guard every
command runs under (docs/errors.md).

:func:`guard` wraps each registered command (``dnarod.cli._register``): before the command computes anything
it checks the paths the command will write (``--out``, ``--json``, ``--trajectory``, ``--snapshot``...) and
read (``config``, ``structure``, ``--join``...), refuses to replace the results of an earlier resumable run
without ``--resume`` or ``--overwrite``, cleans the temporaries of killed runs and marks the output directory
with a manifest (``dnarod_run.json``: ``running`` while it writes, ``complete`` with its files at the end).
Errors of the user's input and of the solvers become one plain line, ``error: ...``, and exit status 2.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import os
import re
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import click
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

# markup off: a value, key or path with "[...]" in it is printed as it is (Rich would eat or choke on it)
console = Console(stderr=True, markup=False, highlight=False, emoji=False)

MANIFEST = "dnarod_run.json"
"""The manifest of a results directory: which run wrote it, whether that run finished, and its files."""


def float_list(name: str, values: Sequence[str] | None, *, positive: bool = False, unit: str = "") -> list[float]:
    """Parse repeated and/or comma-separated numbers ("1,2 --x 3") into floats.

    The list must hold at least one value; with ``positive``, only finite numbers > 0 (otherwise the API
    checks the range, with the parameter's own name, before any work starts).
    """
    out: list[float] = []
    u = f" {unit}" if unit else ""
    for item in values or ():
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                x = float(part)
            except ValueError:
                fail(f"{name} must be numbers, got {part!r}")
            if positive and not (x > 0 and x != float("inf")):
                fail(f"{name} values must be finite numbers > 0{u}, got {part}")
            out.append(x)
    if not out:
        fail(f"{name} needs at least one value, got {' '.join(map(repr, values or ())) or 'none'}")
    return out


@contextlib.contextmanager
def progress_bar(enabled: bool = True) -> Iterator[Callable[[str, int], Callable[[int, int], None]]]:
    """Yield ``task(description, total)`` returning a ``callback(done, total)`` that updates a Rich bar."""
    prog = Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), console=console,
                    disable=not enabled, transient=False)
    with prog:
        def task(description: str, total: int) -> Callable[[int, int], None]:
            tid = prog.add_task(description, total=total)

            def update(done: int, tot: int) -> None:
                prog.update(tid, completed=done, total=tot)

            return update

        try:
            yield task
        except BaseException:
            # a run refused before it started leaves no empty bar above its one-line error
            for t in prog.tasks:
                if not t.completed:
                    prog.update(t.id, visible=False)
            raise


_EMPTY_DIAGNOSTICS = re.compile(r"\s*\[mesh nodes 0; residual history \(last \d+\): ; last step nan; damping \[\]\]")


def _one_line(message: str) -> str:
    # a ConvergenceError raised by a continuation driver (not a Newton solve) carries an empty diagnostics
    # block: it says nothing, so it is dropped
    return " ".join(_EMPTY_DIAGNOSTICS.sub("", str(message)).split()) or "(no message)"


def note(message: str) -> None:
    """Print a plain one-line note to stderr."""
    typer.echo(f"note: {_one_line(message)}", err=True)


def fail(message: str) -> None:
    """Print a one-line plain-text error (no traceback, no markup) and exit with status 2."""
    typer.echo(f"error: {_one_line(message)}", err=True)
    raise typer.Exit(2)


def _plain_usage_error(exc: click.ClickException) -> None:
    """Click's usage errors (a bad option value, an unknown option) as the same one plain line."""
    if exc.__class__.__name__ == "NoArgsIsHelpError":   # `dnarod wlc` alone: the help was shown
        return
    ctx = getattr(exc, "ctx", None)
    hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    typer.echo(f"error: {_one_line(exc.format_message())}{hint}", err=True)


def install_plain_usage_errors() -> None:
    """Print Click/Typer usage errors as one plain line instead of Rich's framed panel (which also runs
    them through markup). Typer looks the formatter up in ``typer.rich_utils`` when an error happens."""
    try:
        from typer import rich_utils
    except ImportError:  # Typer without Rich prints plain errors already
        return
    rich_utils.rich_format_error = _plain_usage_error


def _solver_errors() -> tuple[type[BaseException], ...]:
    # RuntimeError covers the solvers' ConvergenceError / IntegrationError and the continuation stops
    return (ValueError, TypeError, OverflowError, ArithmeticError, RuntimeError, KeyError, IndexError)


_EXITS = tuple({typer.Exit, click.exceptions.Exit})
_PASS_THROUGH = tuple({*_EXITS, typer.Abort, click.exceptions.Abort, click.ClickException})


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn errors of input validation (ValueError/TypeError) and of the solvers (ConvergenceError,
    IntegrationError, OverflowError, ...) into a clean one-line CLI error with exit status 2.

    ``DNAROD_TRACEBACK=1`` re-raises them (for debugging dnarod itself).
    """
    try:
        yield
    except _PASS_THROUGH:
        raise
    except MemoryError:
        if os.environ.get("DNAROD_TRACEBACK"):
            raise
        fail("out of memory: the run is larger than this machine holds; reduce the sizes (samples, bins, "
             "chain length, trajectories)")
    except OSError as exc:
        if os.environ.get("DNAROD_TRACEBACK"):
            raise
        fname = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        fail(f"{fname}{exc.strerror or exc}")
    except _solver_errors() as exc:
        if os.environ.get("DNAROD_TRACEBACK"):
            raise
        msg = str(exc)
        if isinstance(exc, KeyError) and exc.args:
            msg = f"missing key {exc.args[0]!r}"
        kind = type(exc).__name__
        known = isinstance(exc, (ValueError, TypeError)) or kind.endswith("Error") and kind not in (
            "KeyError", "IndexError", "ZeroDivisionError", "RuntimeError", "OverflowError")
        fail(msg if known else f"{msg} ({kind})")


# --- the output preflight ---------------------------------------------------------------------------------
OUT_DIR_PARAMS = {"out": "--out"}
OUT_FILE_PARAMS = {"json_path": "--json", "trajectory": "--trajectory", "snapshot": "--snapshot"}
IN_FILE_PARAMS = {"config": "CONFIG", "structure": "STRUCTURE", "solution": "SOLUTION", "join": "--join",
                  "protein": "--protein", "phosphate_pdb": "--phosphate-pdb",
                  "protein_pdb": "--protein-pdb", "cap_pdb": "--cap-pdb", "loads_json": "--loads-json"}
OUT_IS_FILE = {"structure build"}
"""Commands whose ``--out`` is a file, not a directory."""
FILE_SUFFIXES = {".pdb", ".cif", ".mmcif", ".json", ".h5", ".hdf5", ".h5md", ".csv", ".png", ".xyz", ".toml",
                 ".txt", ".gro", ".dcd", ".xml", ".npz"}
"""An ``--out`` with one of these suffixes (and not an existing directory) is taken as a file: a command of
another room may write a single file there, and the guard must not create a directory of that name."""
SUFFIXES = {"snapshot": (".pdb", ".xyz"), "trajectory": (".h5", ".h5md", ".hdf5")}


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _writable_place(flag: str, p: Path) -> None:
    """``p`` can be created: its nearest existing ancestor is a directory we may write into."""
    anc = _nearest_existing(p.parent)
    if not anc.is_dir():
        fail(f"{flag} {p}: {anc} is a file, so {p} cannot be created under it")
    if not os.access(anc, os.W_OK | os.X_OK):
        fail(f"{flag} {p}: the directory {anc} is not writable")


def check_output_dir(flag: str, path: Path) -> None:
    """An output directory: absent (its parent creatable and writable) or an existing writable directory."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        fail(f"{flag} {p} is a file, not a directory: give a directory for the output files")
    _writable_place(flag, p / "x")


def check_output_file(flag: str, path: Path, suffixes: Sequence[str] = ()) -> None:
    """An output file: not a directory, its directory creatable and writable, its suffix one of ``suffixes``."""
    p = Path(path)
    if p.is_dir():
        fail(f"{flag} {p} is a directory: give a file name")
    if suffixes and p.suffix.lower() not in suffixes:
        fail(f"{flag} {p}: the file type {p.suffix or '(none)'!s} is not written; use one of {', '.join(suffixes)}")
    _writable_place(flag, p)


def check_input_file(flag: str, path: Path) -> None:
    """An input file: it exists, is a file (not a directory) and is readable."""
    p = Path(path)
    if not p.exists():
        fail(f"{flag} {p} does not exist")
    if p.is_dir():
        fail(f"{flag} {p} is a directory, not a file")
    if not os.access(p, os.R_OK):
        fail(f"{flag} {p} is not readable")


_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ucx|ws|wss)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address ``[tcp://]host:port`` (port 1..65535); returns it with its protocol."""
    m = _ADDRESS.match(address.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        fail(f"--scheduler {address!r} is not a scheduler address: give tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")
    return address.strip() if m.group(1) else f"tcp://{address.strip()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _read_manifest(out: Path) -> dict[str, Any] | None:
    m = out / MANIFEST
    if not m.is_file():
        return None
    try:
        d = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"status": "unreadable"}
    return d if isinstance(d, dict) else {"status": "unreadable"}


def _results_present(out: Path) -> list[str]:
    if not out.is_dir():
        return []
    return sorted(f.name for f in out.iterdir() if f.is_file() and not f.name.startswith(".") and f.name != MANIFEST)


class RunGuard:
    """The preflight and the manifest of one command run (see the module docstring)."""

    def __init__(self, name: str, params: dict[str, Any]) -> None:
        self.name = name
        self.params = params
        self.out: Path | None = None
        self.started = time.time()

    def preflight(self) -> None:
        p = self.params
        for key, flag in IN_FILE_PARAMS.items():
            if p.get(key) is not None and isinstance(p[key], (str, Path)):
                check_input_file(flag, Path(p[key]))
        for key, flag in OUT_FILE_PARAMS.items():
            # a flag of the same name may be a switch in another command (`lac bd --trajectory/--no-trajectory`)
            if isinstance(p.get(key), (str, os.PathLike)):
                check_output_file(flag, Path(p[key]), SUFFIXES.get(key, ()))
        if p.get("out") is not None:
            o = Path(p["out"])
            if self.name in OUT_IS_FILE or (not o.is_dir() and o.suffix.lower() in FILE_SUFFIXES):
                check_output_file("--out", Path(p["out"]))
            else:
                check_output_dir("--out", Path(p["out"]))
                self.out = Path(p["out"])
        if p.get("scheduler"):
            p["scheduler"] = check_scheduler(str(p["scheduler"]))
        if self.out is not None:
            self._check_earlier_run()

    def _check_earlier_run(self) -> None:
        out = self.out
        assert out is not None
        man = _read_manifest(out)
        if man is not None and man.get("status") == "running":
            pid, host = man.get("pid"), man.get("host")
            if host == socket.gethostname() and isinstance(pid, int) and pid != os.getpid() and _pid_alive(pid):
                fail(f"--out {out}: another dnarod run (pid {pid}, {man.get('command', '?')}) is writing there; "
                     "wait for it or choose another directory")
            note(f"{out} holds an interrupted run ({man.get('command', '?')}, started {man.get('started', '?')}); "
                 "its files may mix old and new results until this run replaces them")
        if "resume" in self.params and not self.params.get("resume") and not self.params.get("overwrite"):
            present = _results_present(out)
            if present:
                shown = ", ".join(present[:3]) + (", ..." if len(present) > 3 else "")
                how = "--overwrite to replace it" if "overwrite" in self.params else "another --out for a new run"
                fail(f"--out {out} already holds results of an earlier run ({shown}): pass --resume to continue "
                     f"it or {how}")
        from dnarod.io import clean_stale_temporaries

        removed = clean_stale_temporaries(out) if out.is_dir() else []
        if removed:
            note(f"removed {len(removed)} stale temporary file(s) of an interrupted run in {out}")

    def _write_manifest(self, status: str, files: dict[str, int] | None = None) -> None:
        if self.out is None:
            return
        from dnarod import __version__
        from dnarod.io import write_json

        data: dict[str, Any] = {
            "format": "dnarod-run-1", "command": f"dnarod {self.name}", "argv": sys.argv[1:],
            "version": __version__, "status": status, "pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(self.started))}
        if files is not None:
            data["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
            data["files"] = files
        write_json(self.out / MANIFEST, data)

    def begin(self) -> None:
        # only a directory that exists (or that the run creates) is marked; the manifest is written first,
        # so a killed run leaves "running" behind
        if self.out is not None:
            self._write_manifest("running")

    def finish(self) -> None:
        if self.out is None or not self.out.is_dir():
            return
        files = {}
        for f in sorted(self.out.rglob("*")):
            if f.is_file() and not f.name.startswith(".") and f.name != MANIFEST:
                st = f.stat()
                if st.st_mtime >= self.started - 1.0:
                    files[str(f.relative_to(self.out))] = st.st_size
        self._write_manifest("complete", files)

    def abandon(self) -> None:
        """The run failed cleanly (exit 2): drop the manifest when nothing was written."""
        if self.out is None:
            return
        m = self.out / MANIFEST
        if m.is_file() and not _results_present(self.out):
            with contextlib.suppress(OSError):
                m.unlink()
            with contextlib.suppress(OSError):
                self.out.rmdir()   # only when the run created it and left it empty
        elif m.is_file():
            self._write_manifest("failed")


def guard(callback: Callable[..., Any], name: str) -> Callable[..., Any]:
    """Wrap a command: preflight of its paths before any work, errors as one plain line, the manifest."""
    sig = inspect.signature(callback)

    @functools.wraps(callback)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        bound = sig.bind_partial(*args, **kwargs)
        bound.apply_defaults()
        params = dict(bound.arguments)
        rg = RunGuard(name, params)
        with user_errors():
            rg.preflight()
        if "scheduler" in params and "scheduler" in kwargs:
            kwargs["scheduler"] = params["scheduler"]
        existed = rg.out is not None and rg.out.is_dir()
        if rg.out is not None:
            rg.out.mkdir(parents=True, exist_ok=True)
        with user_errors():
            rg.begin()
        try:
            with user_errors():
                result = callback(*args, **kwargs)
        except _EXITS as exc:
            if exc.exit_code == 0:
                rg.finish()
            elif exc.exit_code == 2:
                rg.abandon()
                if not existed and rg.out is not None:
                    with contextlib.suppress(OSError):
                        rg.out.rmdir()
            raise
        rg.finish()
        return result

    return wrapper


def guard_app(app: typer.Typer, prefix: str = "") -> None:
    """Apply :func:`guard` to every command of ``app`` and of its sub-groups (idempotent)."""
    for info in app.registered_commands:
        cb = info.callback
        if cb is None or getattr(cb, "_dnarod_guarded", False):
            continue
        cname = info.name or cb.__name__.replace("_", "-")
        g = guard(cb, f"{prefix}{cname}".strip())
        g._dnarod_guarded = True  # type: ignore[attr-defined]
        info.callback = g
    for grp in app.registered_groups:
        if grp.typer_instance is not None:
            guard_app(grp.typer_instance, f"{prefix}{grp.name} ")
