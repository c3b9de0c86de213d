"""Typer options shared by the CLI commands, each defined once.

Every option is an ``Annotated`` type: the command names its parameter with it and gives the default, so the
flag and its help text are the same everywhere while each command keeps its own default::

    def cmd(temperature_K: options.TemperatureK = DEFAULT_TEMPERATURE_K, ...): ...

Where a command needs a different help text for a shared flag (a restriction, say), the ``*_option``
factory builds the same option with that text. :func:`electrostatics` turns the three electrostatics options
into the model the API takes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from dnarod.units import DEFAULT_TEMPERATURE_K

if TYPE_CHECKING:  # the model is imported when it is built: ``dnarod --help`` stays fast
    from dnarod.electrostatics import DebyeHuckel

# --- worm-like chain ------------------------------------------------------------------------------------
LpNm = Annotated[float, typer.Option("--lp-nm", help="Persistence length l_p in nm.")]
SegmentNm = Annotated[float, typer.Option("--segment-nm", help="Segment (bond) length b in nm (must divide l).")]
Law = Annotated[str, typer.Option("--law", help="Joint energy: quadratic (eq. 4.2) | kratky-porod.")]
Stiffness = Annotated[float | None, typer.Option(
    "--stiffness", help="Joint stiffness g in kT (default: corrected so <cos> = exp(-b/l_p)).")]

# --- solvent and Brownian dynamics -------------------------------------------------------------------------
TemperatureK = Annotated[float, typer.Option("--temperature-K", help="Temperature in K.")]
ViscosityMPaS = Annotated[float, typer.Option("--viscosity-mPa-s", help="Solvent viscosity in mPa s.")]
DtNs = Annotated[float | None, typer.Option("--dt-ns", help="Time step in ns (default 1 ns x (b/10 nm)^2).")]
Scheme = Annotated[str, typer.Option("--scheme", help="leimkuhler-matthews | midpoint (Hinch).")]
RodHydrodynamics = Annotated[str, typer.Option("--hydrodynamics", help="none (local drag, default) or rpy "
                                              "(Rotne-Prager-Yamakawa interactions between the nodes; docs/rod_bd.md).")]
RodBeadRadiusNm = Annotated[float | None, typer.Option("--bead-radius-nm", help="RPY bead radius (nm; default the DNA "
                                                       "hydrodynamic radius 1.2 nm).")]

# --- electrostatics -----------------------------------------------------------------------------------------
IONIC_STRENGTH_HELP = "Screened segment-segment electrostatics at this ionic strength (mM)."


def ionic_strength_option(help: str = IONIC_STRENGTH_HELP) -> Any:
    """The ``--ionic-strength-mM`` option (float or None = no electrostatics) with the given help text."""
    return Annotated[float | None, typer.Option("--ionic-strength-mM", help=help)]


IonicStrengthMM = ionic_strength_option()
ChargeModel = Annotated[str, typer.Option(
    "--charge-model", help="DNA charge: manning | bare | stigter | user (with --charge-e-per-nm).")]
ChargeEPerNm = Annotated[float | None, typer.Option(
    "--charge-e-per-nm", help="Charge density (e/nm) for --charge-model user.")]

# --- running ---------------------------------------------------------------------------------------------
Threads = Annotated[int, typer.Option("--threads", help="Worker threads (0 = all cores).")]
Progress = Annotated[bool, typer.Option("--progress/--no-progress", help="Show progress bars.")]


def out_option(help: str = "Output directory.") -> Any:
    """The ``--out`` directory option with the given help text (which files land there)."""
    return Annotated[Path, typer.Option("--out", help=help)]


OutDir = out_option()


def json_option(default_name: str) -> Any:
    """The ``--json`` summary-file option; ``default_name`` is the file written in OUT when it is omitted."""
    return Annotated[Path | None, typer.Option("--json", help=f"JSON summary (default OUT/{default_name}).")]


def electrostatics(ionic_strength_mM: float | None, charge_model: str = "manning",
                   charge_e_per_nm: float | None = None,
                   temperature_K: float = DEFAULT_TEMPERATURE_K) -> DebyeHuckel | None:
    """The screened interaction chosen by the electrostatics options, or None when ``--ionic-strength-mM``
    is omitted.

    Parameters
    ----------
    ionic_strength_mM : float or None
        Ionic strength in mM (>= 0); None for no electrostatics.
    charge_model : str
        manning | bare | stigter | user; only "manning" (the default) is accepted without an ionic strength.
    charge_e_per_nm : float or None
        Line charge density in e/nm for the "user" model.
    temperature_K : float
        Temperature in K (Bjerrum and Debye lengths; 298.15 K by default).

    Raises
    ------
    ValueError
        A charge option given without ``--ionic-strength-mM`` (it would silently do nothing), or an invalid
        value (from ``DebyeHuckel``).
    """
    if ionic_strength_mM is None:
        if charge_model != "manning" or charge_e_per_nm is not None:
            raise ValueError("--charge-model/--charge-e-per-nm need --ionic-strength-mM (mM, >= 0)")
        return None
    from dnarod.electrostatics import DebyeHuckel

    return DebyeHuckel(ionic_strength_mM, temperature_K, charge_model, charge_e_per_nm)


def check_chain(chain: Any, flag: str = "--length-lp") -> Any:
    """Refuse a chain of one segment (no joint: <cos theta> and the bending statistics are undefined)."""
    if chain.n_segments < 2:
        raise ValueError(f"{flag} {chain.length_lp:g} ({chain.length_nm:g} nm) is {chain.n_segments} segment of "
                         f"--segment-nm {chain.segment_nm:g} nm: a chain needs at least 2 segments (one joint); "
                         "use a longer chain or shorter segments")
    return chain
