"""Helpers shared by the CLI commands: list options, progress bars and error reporting."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

console = Console(stderr=True)


def float_list(name: str, values: Sequence[str] | None) -> list[float]:
    """Parse repeated and/or comma-separated numbers ("1,2 --x 3") into floats."""
    out: list[float] = []
    for item in values or ():
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                out.append(float(part))
            except ValueError:
                raise typer.BadParameter(f"{name} must be numbers, got {part!r}") from None
    return out


@contextlib.contextmanager
def progress_bar(enabled: bool = True) -> Iterator[Callable[[str, int], Callable[[int, int], None]]]:
    """Yield ``task(description, total)`` returning a ``callback(done, total)`` that updates a Rich bar."""
    prog = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("eta"), TimeRemainingColumn(), console=console, disable=not enabled, transient=False)
    with prog:
        def task(description: str, total: int) -> Callable[[int, int], None]:
            tid = prog.add_task(description, total=total)

            def update(done: int, tot: int) -> None:
                prog.update(tid, completed=done, total=tot)

            return update

        yield task


def fail(message: str) -> None:
    """Print a one-line error (no traceback) and exit with status 2."""
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(2)


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn ValueError/TypeError from input validation into a clean CLI error."""
    try:
        yield
    except (ValueError, TypeError) as exc:
        fail(str(exc))
