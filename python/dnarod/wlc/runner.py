"""Resumable runs of many independent batches: the machinery behind :func:`dnarod.wlc.looping.first_passage`.

* :class:`AppendLog`: a CSV file to which each finished row is appended (one write, flushed and fsync'ed,
  so an interrupted run loses at most the line being written); every row ends with the run's identity
  (a hash of parameters, seed, format), checked on resume, and a torn last line is cut off before appending.
* :func:`run_batches`: calls a function on every batch, on a local thread pool (the Rust kernels release
  the GIL, so one Python thread per core runs one single-threaded batch at a time) or on a Dask cluster,
  and hands each result to a callback in the calling thread as soon as it is finished.

Nothing here knows what a batch computes: results do not depend on where or in which order batches run
when, as in the BD kernels, each work unit draws from its own random streams.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any, TypeVar

from dnarod.io import write_json

B = TypeVar("B")
R = TypeVar("R")


def _canonical(meta: dict[str, Any]) -> str:
    return json.dumps(meta, sort_keys=True, separators=(",", ":"))


def run_id(meta: dict[str, Any]) -> str:
    """The identity of a run: the first 16 hex digits of the SHA-256 of its ``meta`` (canonical JSON)."""
    return hashlib.sha256(_canonical(meta).encode()).hexdigest()[:16]


def _differences(old: Any, new: Any, path: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            out += _differences(old.get(k), new.get(k), f"{path}.{k}" if path else str(k))
        return out
    return [] if old == new else [f"{path or 'value'} ({old!r} in the file, {new!r} now)"]


class AppendLog:
    """An append-only CSV file of finished rows, each carrying the identity of the run that made it.

    Parameters
    ----------
    path : path
        The CSV file; its parent directory is created.
    header : str
        The CSV header line (with its newline) of the caller's fields, written when the file is created;
        the log adds a last column ``run_id``.
    meta : dict
        JSON-serialisable description of the run (parameters, seed, format version). Its hash
        (:func:`run_id`) ends every row, so that the rows and the run that made them travel together; the
        full description is also written to the sidecar ``<path>.meta.json`` (to say what differs).
    resume : bool
        Keep an existing file when it belongs to this run (else ``ValueError`` naming what differs); without
        it an existing file is replaced.

    Notes
    -----
    On resume, a torn last line (a run killed in the middle of a write) is cut off and its size reported in
    :attr:`repaired_bytes`; a row of another run, or any other line that is not a row, a comment or the
    header, makes :meth:`rows` raise. Rows without a run id (older dnarod) are resumed only when the sidecar
    describes this run.
    """

    def __init__(self, path: str | os.PathLike[str], header: str, meta: dict[str, Any], resume: bool) -> None:
        self.path = Path(path)
        self.header = header.rstrip("\n") + ",run_id\n"
        self.n_fields = len(header.split(","))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.meta_path = self.path.with_suffix(self.path.suffix + ".meta.json")
        self.meta = json.loads(json.dumps(meta))
        self.id = run_id(self.meta)
        self.repaired_bytes = 0
        self._sidecar_ok = False
        if resume and self.path.exists():
            self._check_sidecar()
            self._repair_tail()
            self.rows()   # every row checked before anything is appended
        elif self.path.exists():
            self.path.unlink()
        write_json(self.meta_path, meta)

    def _text(self) -> str:
        try:
            return self.path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"cannot resume {self.path}: not a UTF-8 text file (byte {exc.start}); it is not "
                             "a dnarod run log") from None

    def _check_sidecar(self) -> None:
        if not self.meta_path.exists():
            return
        try:
            old = json.loads(self.meta_path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot resume {self.path}: its metadata {self.meta_path} is not valid JSON "
                             f"({exc}); delete it to check the rows' run ids alone, or start a new output "
                             "file (--overwrite)") from None
        diff = _differences(old, self.meta)
        if diff:
            raise ValueError(f"cannot resume {self.path}: it was written for different parameters (see "
                             f"{self.meta_path}): " + "; ".join(diff[:4]) + ("; ..." if len(diff) > 4 else "")
                             + ": start a new output file (--overwrite)")
        self._sidecar_ok = True

    def _repair_tail(self) -> None:
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
                fh.flush()
                os.fsync(fh.fileno())
            self.repaired_bytes = len(data) - cut

    def rows(self) -> list[tuple[int, list[str]]]:
        """The finished rows of this run as (line number, fields without the run id); comments and the
        header are skipped, and so is an incomplete last line (an interrupted write; a resumed log has cut
        it off already).

        Raises
        ------
        ValueError
            A row of another run (its run id differs), or a row without an id that no sidecar vouches for.
        """
        if not self.path.exists():
            return []
        text = self._text()
        lines = text.split("\n")
        if not text.endswith("\n"):
            lines = lines[:-1]
        head = self.header.split(",")[0]
        out = []
        for k, line in enumerate(lines, start=1):
            if not line or line.startswith("#") or line.startswith(head):
                continue
            fields = line.split(",")
            if len(fields) == self.n_fields + 1:
                if fields[-1].strip() != self.id:
                    raise ValueError(f"cannot resume {self.path}: line {k} was written by another run (run id "
                                     f"{fields[-1].strip()[:20]!r}, this run {self.id}: another seed or other "
                                     "parameters): start a new output file (--overwrite)")
                fields = fields[:-1]
            elif len(fields) == self.n_fields and not self._sidecar_ok:
                raise ValueError(f"cannot resume {self.path}: line {k} carries no run id and the metadata "
                                 f"{self.meta_path} is missing, so the rows cannot be checked against this seed "
                                 "and these parameters: start a new output file (--overwrite)")
            out.append((k, fields))
        return out

    def append(self, lines: Iterable[str]) -> None:
        """Append rows (each a line of the caller's fields, without its newline) in one write, then fsync;
        the log adds the run id to each."""
        new = not self.path.exists()
        # 0o666: the user's umask decides the permissions, as for every other output file
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            data = (self.header if new else "") + "".join(f"{line},{self.id}\n" for line in lines)
            os.write(fd, data.encode())
            os.fsync(fd)
        finally:
            os.close(fd)


def run_batches(fn: Callable[[B], R], batches: Sequence[B], on_result: Callable[[R], None], *, workers: int,
                client: Any = None) -> None:
    """Run ``fn(batch)`` for every batch and call ``on_result`` with each result as it finishes.

    Parameters
    ----------
    fn : callable
        Module-level (so that Dask can ship it to workers).
    batches : sequence
        The arguments of the calls.
    on_result : callable
        Called in the calling thread, in the order in which batches finish.
    workers : int
        Local threads (at most ``2 * workers`` batches are queued at a time).
    client : dask.distributed.Client, optional
        Submit every batch to this cluster instead.

    Notes
    -----
    On an interrupt (or an exception from ``on_result``) no new batch is started; running ones finish.
    """
    if client is not None:
        from dask.distributed import as_completed

        futures = [client.submit(fn, b, pure=False) for b in batches]
        for fut in as_completed(futures):
            on_result(fut.result())
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending = {pool.submit(fn, b) for b in batches[:2 * workers]}
        queued = iter(batches[2 * workers:])
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    on_result(fut.result())
                    nxt = next(queued, None)
                    if nxt is not None:
                        pending.add(pool.submit(fn, nxt))
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
