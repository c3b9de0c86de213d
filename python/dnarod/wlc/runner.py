"""Resumable runs of many independent batches: the machinery behind :func:`dnarod.wlc.looping.first_passage`.

* :class:`AppendLog`: a CSV file to which each finished row is appended (one write, flushed and fsync'ed,
  so an interrupted run loses at most the line being written) with a JSON sidecar ``<file>.meta.json``
  that describes the run; resuming checks the sidecar and reads the finished rows back.
* :func:`run_batches`: calls a function on every batch, on a local thread pool (the Rust kernels release
  the GIL, so one Python thread per core runs one single-threaded batch at a time) or on a Dask cluster,
  and hands each result to a callback in the calling thread as soon as it is finished.

Nothing here knows what a batch computes: results do not depend on where or in which order batches run
when, as in the BD kernels, each work unit draws from its own random streams.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any, TypeVar

from dnarod.io import write_json

B = TypeVar("B")
R = TypeVar("R")


class AppendLog:
    """An append-only CSV file of finished rows with a sidecar describing the run.

    Parameters
    ----------
    path : path
        The CSV file; its parent directory is created.
    header : str
        The CSV header line (with its newline), written when the file is created.
    meta : dict
        JSON-serialisable description of the run, written to ``<path>.meta.json``.
    resume : bool
        Keep an existing file when its sidecar describes the same run (else ``ValueError``); without it an
        existing file is replaced.
    """

    def __init__(self, path: str | os.PathLike[str], header: str, meta: dict[str, Any], resume: bool) -> None:
        self.path = Path(path)
        self.header = header
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.meta_path = self.path.with_suffix(self.path.suffix + ".meta.json")
        if resume and self.path.exists():
            if self.meta_path.exists():
                old = json.loads(self.meta_path.read_text())
                if old != json.loads(json.dumps(meta)):
                    raise ValueError(f"cannot resume {self.path}: it was written for different parameters "
                                     f"(see {self.meta_path}); start a new output file")
        elif self.path.exists():
            self.path.unlink()
        write_json(self.meta_path, meta)

    def rows(self) -> list[list[str]]:
        """The finished rows, split into fields; comments, the header and an incomplete last line (an
        interrupted write) are skipped."""
        if not self.path.exists():
            return []
        text = self.path.read_text()
        lines = text.split("\n")
        if not text.endswith("\n"):
            lines = lines[:-1]
        head = self.header.split(",")[0]
        return [line.split(",") for line in lines if line and not line.startswith("#") and not line.startswith(head)]

    def append(self, lines: Iterable[str]) -> None:
        """Append rows (each a line without its newline) in one write, then fsync."""
        new = not self.path.exists()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            data = (self.header if new else "") + "".join(f"{line}\n" for line in lines)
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
