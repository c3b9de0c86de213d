"""``dnarod rod bd``: Brownian dynamics of the free Kirchhoff rod (issue 12; free ends only so far)."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from dnarod import io
from dnarod.cli._common import console, fail, user_errors
from dnarod.rod.model import split_bending_rigidity
from dnarod.units import (DEFAULT_TEMPERATURE_K, DNA_PERSISTENCE_LENGTH_NM, DNA_RISE_NM, intrinsic_twist_rad_per_nm,
                          kT_pN_nm)


def rod_bd_cmd(
    length_bp: int = typer.Option(200, "--length-bp", help="Rod length in base pairs."),
    segment_bp: int = typer.Option(10, "--segment-bp", help="Base pairs per segment."),
    bc: str = typer.Option("free", "--bc", help="Boundary conditions (only 'free' is built)."),
    anisotropy: float = typer.Option(1.0, "--anisotropy", help="mu = A1/A2 (A1 about d1)."),
    mean: str = typer.Option("harmonic", "--mean", help="Which mean of A1, A2 stays kT l_p: harmonic (keeps the "
                             "tangent persistence of a fast-twisting rod) or arithmetic."),
    duration_us: float = typer.Option(1.0, "--duration-us", help="Simulated time per trajectory in us."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Time step (default 0.05 x the stability limit)."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories (exact equilibrium starts)."),
    record_every: int = typer.Option(20, "--record-every", help="Steps between records."),
    temperature_K: float = typer.Option(DEFAULT_TEMPERATURE_K, "--temperature-K", help="Temperature in K."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Threads (0: all cores); results do not depend on it."),
    out: Path = typer.Option(Path("results/rod_bd"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="Summary JSON (default OUT/rod_bd_summary.json)."),
) -> None:
    """Free-rod Brownian dynamics: equipartition, twist variance and diffusion against the exact values.

    The B-DNA twist enters modulo one turn per segment (the strain measure holds |omega_0 ds| < pi), which
    is the same rod for isotropic bending. A1, A2 from ``dnarod.rod.model.split_bending_rigidity`` (A = kT l_p).
    """
    from dnarod.rodbd import RodModel
    from dnarod.rodbd.dynamics import simulate, summary
    from dnarod.rodbd.theory import equilibrium_states

    with user_errors():
        if bc != "free":
            fail(f"--bc {bc!r}: only 'free' is implemented so far (clamped and ring are issue 12's next steps)")
        if segment_bp < 1 or length_bp < 2 * segment_bp:
            fail(f"--length-bp {length_bp} must hold at least two segments of --segment-bp {segment_bp}")
        if not anisotropy > 0:
            fail(f"--anisotropy must be > 0, got {anisotropy}")
        ds = segment_bp * DNA_RISE_NM
        w0 = intrinsic_twist_rad_per_nm()
        turn = 2 * math.pi / ds
        w = w0 - turn * round(w0 / turn)
        A1, A2 = split_bending_rigidity(kT_pN_nm(temperature_K) * DNA_PERSISTENCE_LENGTH_NM, anisotropy, mean)
        model = RodModel(n_segments=length_bp // segment_bp, ds_nm=ds, A1_pN_nm2=A1, A2_pN_nm2=A2,
                         kappa0_per_nm=(0.0, 0.0, w), temperature_K=temperature_K)
        start = equilibrium_states(model, trajectories, seed=seed)
        try:
            res = simulate(model, duration_us * 1e3, dt_ns=dt_ns, record_every=record_every, trajectories=trajectories,
                           seed=seed, threads=threads, start=start)
        except RuntimeError as exc:
            fail(str(exc))
        s = {**summary(res), "anisotropy": float(anisotropy), "bending_split": mean}
    jpath = json_path or out / "rod_bd_summary.json"
    io.write_json(jpath, s)
    for k, e in s["equipartition"].items():
        console.print(f"{k}: <d kappa^2> = {e['measured']:.5g} ± {e['stderr']:.2g} nm^-2 "
                      f"(exact {e['expected_exact']:.5g}, kT/(K ds) {e['expected']:.5g})")
    console.print(f"wrote {jpath}")


def register_rod_bd(app: typer.Typer) -> None:
    """Adds ``bd`` to the ``dnarod rod`` group."""
    app.command("bd")(rod_bd_cmd)
