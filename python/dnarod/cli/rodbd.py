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


def lac_bd_cmd(
    loop: str = typer.Option("U", "--loop", help="U (underwound) or O (overwound)."),
    anisotropy: float = typer.Option(4.0, "--anisotropy", help="A1/A2 (harmonic split at kT 50 nm)."),
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM", help="Not built yet for the Brownian rod."),
    segment_bp: int = typer.Option(2, "--segment-bp", help="Base pairs per segment (1, 2 or 4; 76 must divide)."),
    duration_us: float = typer.Option(0.1, "--duration-us", help="Thermal time per trajectory in us."),
    burn_in_ns: float = typer.Option(20.0, "--burn-in-ns", help="Dropped start of each trajectory (ns)."),
    relax_ns: float = typer.Option(100.0, "--relax-ns", help="Noise-off relaxation from the BVP solution (ns)."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Thermal time step (default 0.1 x the stability limit)."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories."),
    temperature_K: float = typer.Option(DEFAULT_TEMPERATURE_K, "--temperature-K", help="Temperature (K); 0: relax only."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Same as --temperature-K 0."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Threads (0: all cores); results do not depend on it."),
    out: Path = typer.Option(Path("results/lac_bd"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="Summary JSON (default OUT/lac_bd_summary.json)."),
) -> None:
    """Brownian dynamics of the lac loop clamped at the LacA ends: mean elastic energy and the thermal loads
    on the two repressor hands beside the zero-temperature (relaxed discrete and BVP) ones."""
    from dnarod.rodbd.lacloop import thermal_loop

    with user_errors():
        if ionic_strength_mM is not None:
            fail("--ionic-strength-mM: electrostatics is not built into the Brownian rod yet (issue 12, open)")
        if segment_bp < 1 or 76 % segment_bp:
            fail(f"--segment-bp {segment_bp}: must divide the 76-bp loop")
        t = 0.0 if no_noise else temperature_K
        if t < 0:
            fail(f"--temperature-K must be >= 0, got {t}")
        try:
            s, _ = thermal_loop(loop, anisotropy=anisotropy, segment_bp=segment_bp, duration_ns=duration_us * 1e3,
                                burn_in_ns=burn_in_ns, relax_ns=relax_ns, dt_ns=dt_ns, trajectories=trajectories,
                                temperature_K=t, seed=seed, threads=threads, progress=console.print)
        except RuntimeError as exc:
            fail(str(exc))
    jpath = json_path or out / "lac_bd_summary.json"
    io.write_json(jpath, s)
    if "hand_force_mean_pN" in s:
        for i, name in enumerate(("start", "end")):
            f, e, z = s["hand_force_mean_pN"][i], s["hand_force_stderr_pN"][i], s["hand_force_zero_temperature_pN"][i]
            console.print(f"hand {name}: F = " + ", ".join(f"{a:.2f}±{b:.2f}" for a, b in zip(f, e))
                          + " pN (0 K: " + ", ".join(f"{a:.2f}" for a in z) + ")")
    console.print(f"wrote {jpath}")
