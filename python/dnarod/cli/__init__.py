"""The ``dnarod`` command line: a thin layer over the public API.

Each concept has its own sub-command group in a module of this package (``dnarod wlc ...`` in
:mod:`dnarod.cli.wlc`, ...). Commands parse options, call the API, show progress and write files; they
hold no physics.
"""

from __future__ import annotations

import typer

from dnarod import __version__
from dnarod.cli import jfactor, lac, reproduce, rod, structure, wlc
from dnarod.cli._common import guard_app, install_plain_usage_errors

app = typer.Typer(
    name="dnarod",
    help="DNA loops with continuum and statistical mechanics: worm-like chains, Kirchhoff rods, lac loops.",
    no_args_is_help=True,
    add_completion=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dnarod {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """dnarod: models of DNA loops (units: nm, ns, kT at the stated temperature)."""


def _register() -> None:
    app.add_typer(wlc.app, name="wlc")
    app.add_typer(rod.app, name="rod")
    app.add_typer(structure.app, name="structure")
    app.add_typer(lac.app, name="lac")
    app.add_typer(jfactor.app, name="jfactor")
    app.command("reproduce")(reproduce.reproduce)
    # every command: its paths checked before it computes, errors as one plain line, a results manifest
    # (cli/_common.guard; docs/errors.md)
    guard_app(app)
    install_plain_usage_errors()


_register()


def main() -> None:
    app()
