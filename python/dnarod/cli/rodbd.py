"""``dnarod rod bd`` and ``dnarod lac bd``: Brownian dynamics of the Kirchhoff rod (issue 12)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from dnarod import io
from dnarod.cli import options as opt
from dnarod.cli._common import console, fail, user_errors
from dnarod.rod.model import split_bending_rigidity
from dnarod.units import (DEFAULT_TEMPERATURE_K, DNA_PERSISTENCE_LENGTH_NM, DNA_RISE_NM, intrinsic_twist_rad_per_nm,
                          kT_pN_nm)


def rod_bd_cmd(
    length_bp: int = typer.Option(200, "--length-bp", help="Rod length in base pairs."),
    segment_bp: int = typer.Option(10, "--segment-bp", help="Base pairs per segment."),
    bc: str = typer.Option("free", "--bc", help="free, clamped (start clamped, end free) or ring (fixed Lk); "
                           "with --temperature-K 0 each relaxes to its nearest equilibrium."),
    delta_lk: float = typer.Option(0.0, "--delta-lk", help="Ring: excess link over the relaxed twist (turns)."),
    force_pN: float = typer.Option(0.0, "--force-pN", help="Clamped: stretching force on the free end along the clamp's d3 (z)."),
    torque_pN_nm: float = typer.Option(0.0, "--torque-pN-nm", help="Clamped: torque on the free end about z (tweezers)."),
    anisotropy: float = typer.Option(1.0, "--anisotropy", help="mu = A1/A2 (A1 about d1)."),
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM", help="Debye-Hueckel self-interaction at "
                                                   "this ionic strength (mM; Manning charge; free and clamped). Default: none."),
    mean: str = typer.Option("harmonic", "--mean", help="Which mean of A1, A2 stays kT l_p: harmonic (keeps the "
                             "tangent persistence of a fast-twisting rod) or arithmetic."),
    duration_us: float | None = typer.Option(None, "--duration-us", help="Simulated time per trajectory in us "
                                             "(default 1; free/clamped at 0 K: 30 x the slowest bending mode's "
                                             "decay time, dnarod.rodbd.relax.relaxation_time_ns)."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Time step (default 0.05 x the stability limit; "
                                       "implicit: 30 x; split: 300 x; 0 K: implicit first trial 0.1 x, explicit 0.5 x)."),
    integrator: str | None = typer.Option(None, "--integrator", help="explicit, implicit (large steps, accurate to "
                                          "~30-100 x the explicit limit) or split (to ~1000 x; ~3 x an implicit "
                                          "step's cost); the large steps for free and clamped rods (docs/rod_bd.md). "
                                          "Default explicit; free/clamped at 0 K: implicit with error-controlled steps."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories (exact equilibrium starts; "
                                     "free/clamped at 0 K: one relaxation, from one exact state of --seed)."),
    record_every: int | None = typer.Option(None, "--record-every", help="Steps between records (thermal runs; "
                                            "default 20)."),
    temperature_K: float = typer.Option(DEFAULT_TEMPERATURE_K, "--temperature-K", help="Temperature in K; 0: noise "
                                        "off, relaxation to the nearest equilibrium (free/clamped: from an exact "
                                        "298.15-K state of --seed, with the exact 0-K values beside; energies in kT "
                                        "at 298.15 K)."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Same as --temperature-K 0."),
    atol_nm: float | None = typer.Option(None, "--atol-nm", help="Free/clamped at 0 K, implicit: local error per "
                                         "step of the step-size control (nm; default 0.01): the end state is "
                                         "within about this of the minimum."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Threads (0: all cores); results do not depend on it."),
    out: Path = typer.Option(Path("results/rod_bd"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="Summary JSON (default OUT/rod_bd_summary.json)."),
    trajectory: bool = typer.Option(False, "--trajectory/--no-trajectory", help="Free/clamped: write trajectory 0 as "
                                    "H5MD (OUT/rod_bd_trajectory.h5, segment quaternions under /observables) and "
                                    "a PDB of its last nodes."),
    rebuild_frame: int | None = typer.Option(None, "--rebuild-frame", help="Free/clamped: all-atom PDB of record K "
                                             "of trajectory 0 (OUT/rod_bd_frame_K.pdb; negative counts from the end)."),
    checkpoint_ns: float | None = typer.Option(None, "--checkpoint-ns", help="Free/clamped: run in pieces of this "
                                               "many ns, writing OUT/rod_bd_checkpoint.npz after each (progress, --resume)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/rod_bd_checkpoint.npz (same options)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the results of an earlier run in OUT."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Free/clamped/thermal ring: Dask scheduler address "
                                         "to spread the trajectories over (same numbers as the local run)."),
    hydrodynamics: opt.RodHydrodynamics = "none",
    bead_radius_nm: opt.RodBeadRadiusNm = None,
) -> None:
    """Brownian rod: equipartition, twist variance, tangent persistence and diffusion against the exact values
    (free; clamped: start clamped, end free, with the mean clamp loads; ring: 0 K relaxation of a twisted ring).
    At 0 K (--temperature-K 0 or --no-noise) free and clamped rods relax from a perturbed start
    (``dnarod.rodbd.relax``): energies, and for clamped rods the end loads, end position and twist angle, beside
    their exact values.

    The B-DNA twist enters modulo one turn per segment (the strain measure holds |omega_0 ds| < pi), which
    is the same rod for isotropic bending. A1, A2 from ``dnarod.rod.model.split_bending_rigidity`` (A = kT l_p).
    """
    from dnarod.rodbd import Clamp, RodModel
    from dnarod.rodbd.dynamics import simulate_chunks, simulate_ensemble, summary
    from dnarod.rodbd.theory import clamped_equilibrium_states, equilibrium_states

    with user_errors():
        if bc not in ("free", "clamped", "ring"):
            fail(f"--bc {bc!r}: must be free, clamped or ring")
        if no_noise and temperature_K not in (0.0, DEFAULT_TEMPERATURE_K):
            fail(f"--no-noise with --temperature-K {temperature_K}: give one of them (--no-noise = --temperature-K 0)")
        temperature_K = 0.0 if no_noise else temperature_K
        if record_every is not None and temperature_K == 0:
            fail(f"--record-every {record_every}: thermal runs only; the 0 K relaxation records its end state")
        record_every = 20 if record_every is None else record_every
        if atol_nm is not None and not (temperature_K == 0 and bc != "ring"):
            fail("--atol-nm: the 0 K relaxation of free and clamped rods only (--temperature-K 0)")
        if not temperature_K >= 0:
            fail(f"--temperature-K must be >= 0 K (0: noise off, relaxation), got {temperature_K}")
        if integrator is None:
            integrator = "implicit" if temperature_K == 0 and bc != "ring" else "explicit"
        if duration_us is None and not (temperature_K == 0 and bc != "ring"):
            duration_us = 1.0
        if integrator not in ("explicit", "implicit", "split"):
            fail(f"--integrator {integrator!r}: must be explicit, implicit or split")
        if integrator == "split" and temperature_K == 0:
            fail("--integrator split: thermal runs only; the 0 K relaxation takes implicit (error-controlled) or "
                 "explicit steps")
        if bc == "ring":
            if integrator != "explicit":
                fail(f"--integrator {integrator}: open rods only (--bc free or clamped); the ring runs explicit")
            if ionic_strength_mM is not None and not ionic_strength_mM >= 0:
                fail(f"--ionic-strength-mM must be >= 0 mM, got {ionic_strength_mM}")
            if temperature_K < 0:
                fail(f"--temperature-K must be >= 0, got {temperature_K}")
            hydro = {"hydrodynamics": hydrodynamics, "bead_radius_nm": bead_radius_nm}
            if temperature_K > 0:
                s = _ring_thermal(length_bp, segment_bp, delta_lk, anisotropy, mean, duration_us, dt_ns, seed,
                                  temperature_K, trajectories, record_every, threads, ionic_strength_mM, hydro,
                                  scheduler)
                jpath = json_path or out / "rod_bd_summary.json"
                io.write_json(jpath, s)
                console.print(f"thermal ring dLk = {delta_lk:g}: <E> - E_circle = {s['energy_above_circle_mean_kT']:.3f} ± "
                              f"{s['energy_above_circle_stderr_kT']:.3f} kT (harmonic {s['energy_above_circle_harmonic_kT']:g}), "
                              f"Lk drift {s['link_drift_max_turns']:.2g} turn")
                console.print(f"wrote {jpath}")
                return
            if scheduler:
                fail("--scheduler: the 0 K ring relaxation is one trajectory and runs here (thermal rings, "
                     "--temperature-K > 0, spread over Dask)")
            s = _ring_relax(length_bp, segment_bp, delta_lk, anisotropy, mean, duration_us, dt_ns, seed,
                            ionic_strength_mM, hydro)
            jpath = json_path or out / "rod_bd_summary.json"
            io.write_json(jpath, s)
            console.print(f"ring dLk = {delta_lk:g}: E = {s['energy_final_kT']:.4g} kT, Wr = {s['writhe_turns']:.3f}, "
                          f"Tw = {s['excess_twist_turns']:.3f} (Michell-Zajac sqrt(3) A/C = {s['michell_twist_turns']:.4g})")
            console.print(f"wrote {jpath}")
            return
        t_model = temperature_K if temperature_K > 0 else DEFAULT_TEMPERATURE_K  # 0 K: the energy unit's
        if segment_bp < 1 or length_bp < 2 * segment_bp:
            fail(f"--length-bp {length_bp} must hold at least two segments of --segment-bp {segment_bp}")
        if not anisotropy > 0:
            fail(f"--anisotropy must be > 0, got {anisotropy}")
        ds = segment_bp * DNA_RISE_NM
        w0 = intrinsic_twist_rad_per_nm()
        turn = 2 * math.pi / ds
        w = w0 - turn * round(w0 / turn)
        A1, A2 = split_bending_rigidity(kT_pN_nm(t_model) * DNA_PERSISTENCE_LENGTH_NM, anisotropy, mean)
        clamp = Clamp((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) if bc == "clamped" else None
        if (force_pN or torque_pN_nm) and clamp is None:
            fail("--force-pN / --torque-pN-nm need --bc clamped (the load sits on the free end)")
        dh = None
        if ionic_strength_mM is not None:
            from dnarod.electrostatics import DebyeHuckel

            if not ionic_strength_mM >= 0:
                fail(f"--ionic-strength-mM must be >= 0 mM, got {ionic_strength_mM}")
            dh = DebyeHuckel(ionic_strength_mM, temperature_K=t_model)
        model = RodModel(n_segments=length_bp // segment_bp, ds_nm=ds, A1_pN_nm2=A1, A2_pN_nm2=A2, electrostatics=dh,
                         kappa0_per_nm=(0.0, 0.0, w), temperature_K=t_model, clamp_start=clamp,
                         end_force_pN=(0.0, 0.0, force_pN), end_torque_pN_nm=(0.0, 0.0, torque_pN_nm),
                         hydrodynamics=hydrodynamics, bead_radius_nm=bead_radius_nm)
        if temperature_K == 0:
            off = [name for name, on in (("--checkpoint-ns", checkpoint_ns is not None), ("--resume", resume),
                                         ("--scheduler", bool(scheduler)), ("--trajectory", trajectory),
                                         ("--rebuild-frame", rebuild_frame is not None)) if on]
            if off:
                fail(f"{', '.join(off)}: thermal runs only; the 0 K relaxation is one short deterministic run")
            if hydrodynamics != "none":
                fail(f"--hydrodynamics {hydrodynamics}: the 0 K relaxation runs freely draining (its minimum does "
                     "not depend on the mobility); leave --hydrodynamics none")
            _rod_relax(model, duration_us, dt_ns, atol_nm, integrator, seed, threads, anisotropy, mean,
                       json_path or out / "rod_bd_summary.json")
            return
        start = (clamped_equilibrium_states if clamp else equilibrium_states)(model, trajectories, seed=seed)
        ck = out / "rod_bd_checkpoint.npz"
        key = (f"{length_bp} {segment_bp} {bc} {force_pN} {torque_pN_nm} {anisotropy} {mean} {ionic_strength_mM} "
               f"{duration_us} {dt_ns} {trajectories} {record_every} {temperature_K} {seed} {checkpoint_ns}")
        done = _resume_point(ck, key + _key_options(hydrodynamics, bead_radius_nm, integrator), resume)
        if checkpoint_ns is not None and not checkpoint_ns > 0:
            fail(f"--checkpoint-ns must be > 0 ns, got {checkpoint_ns}")

        def save(k: int, total: int, r: Any) -> None:
            _save_checkpoint(ck, key, r, k)
            console.print(f"  piece {k}/{total}: {r.times_ns[-1]:.1f} ns per trajectory (checkpoint {ck})")

        kw = dict(dt_ns=dt_ns, record_every=record_every, trajectories=trajectories, seed=seed, threads=threads,
                  integrator=integrator)
        client = _client(scheduler)
        try:
            if checkpoint_ns is None and done is None:
                res = simulate_ensemble(model, duration_us * 1e3, start=start, client=client, **kw)
            else:
                res = simulate_chunks(model, duration_us * 1e3, checkpoint_ns or duration_us * 1e3, start=start,
                                      done=done, on_chunk=save, client=client, **kw)
        except RuntimeError as exc:
            fail(str(exc))
        finally:
            if client is not None:
                client.close()
        s = {**summary(res), "anisotropy": float(anisotropy), "bending_split": mean, "integrator": integrator}
        s["files"] = _outputs(res, out, "rod_bd", trajectory, rebuild_frame)
        if clamp is not None:
            z = res.positions[:, :, -1, 2]
            s.update({"end_force_pN": force_pN, "end_torque_pN_nm": torque_pN_nm,
                      "end_z_mean_nm": float(z.mean()), "end_z_stderr_nm": float(z.mean(axis=1).std(ddof=1) / math.sqrt(len(z)))
                      if len(z) > 1 else None})
    jpath = json_path or out / "rod_bd_summary.json"
    io.write_json(jpath, s)
    for k, e in s["equipartition"].items():
        console.print(f"{k}: <d kappa^2> = {e['measured']:.5g} ± {e['stderr']:.2g} nm^-2 "
                      f"(exact {e['expected_exact']:.5g}, kT/(K ds) {e['expected']:.5g})")
    console.print(f"wrote {jpath}")


def _rod_relax(model: Any, duration_us: float | None, dt_ns: float | None, atol_nm: float | None, integrator: str,
               seed: int, threads: int,
              anisotropy: float, mean: str, jpath: Path) -> None:
    """``rod bd --bc free|clamped --temperature-K 0``: :func:`dnarod.rodbd.relax.relax_rod` and its JSON."""
    from dnarod.rodbd.relax import relax_rod

    try:
        s, _ = relax_rod(model, None if duration_us is None else duration_us * 1e3, seed=seed, integrator=integrator, dt_ns=dt_ns,
                         atol_nm=atol_nm, threads=threads)
    except RuntimeError as exc:
        fail(str(exc))
    s.update({"anisotropy": float(anisotropy), "bending_split": mean})
    io.write_json(jpath, s)
    exact = "" if s["energy_exact_kT"] is None else f" (exact {s['energy_exact_kT']:.6g})"
    console.print(f"{s['bc']} rod, 0 K: E {s['energy_initial_kT']:.4g} -> {s['energy_final_kT']:.6g} kT{exact} in "
                  f"{s['duration_us']:g} us, {s['steps_accepted']} steps ({s['steps_rejected']} rejected)")
    if s["bc"] == "clamped" and s["twist_angle_exact_rad"] is not None:
        console.print(f"end z = {s['end_position_nm'][2]:.6g} nm (exact {s['end_position_exact_nm'][2]:.6g}), twist "
                      f"{s['twist_angle_rad']:.6g} rad (exact {s['twist_angle_exact_rad']:.6g}), clamp force z "
                      f"{s['clamp_force_pN'][2]:.6g} pN, torque z {s['clamp_torque_pN_nm'][2]:.6g} pN nm")
    if s["energy_change_last_percent_kT"] is not None and abs(s["energy_change_last_percent_kT"]) > 1e-6:
        console.print(f"note: E changed by {s['energy_change_last_percent_kT']:.3g} kT over the last 1 % of the run: "
                      "still relaxing (a longer --duration-us gets closer) or at the step control's tolerance "
                      "(implicit: a smaller --atol-nm gets closer)")
    console.print(f"wrote {jpath}")


def _ring_model(length_bp: int, segment_bp: int, delta_lk: float, anisotropy: float, mean: str,
                temperature_K: float, ionic_strength_mM: float | None, hydro: dict | None = None):
    """The ring of ``--bc ring``: Lk = 1 turn of frame rotation and the intrinsic twist that leaves ``delta_lk``
    turns in excess, bending rigidities split about kT l_p, optional Debye-Hueckel self-interaction and RPY
    hydrodynamics (``hydro``: the ``RodModel`` keywords ``hydrodynamics``, ``bead_radius_nm``)."""
    from dnarod.rodbd import RodModel

    n = length_bp // segment_bp
    if n < 3:
        fail(f"--bc ring needs at least 3 segments, got {n}")
    ds = segment_bp * DNA_RISE_NM
    w0 = 2 * math.pi * (1.0 - delta_lk) / (n * ds)
    A1, A2 = split_bending_rigidity(kT_pN_nm(temperature_K) * DNA_PERSISTENCE_LENGTH_NM, anisotropy, mean)
    dh = None
    if ionic_strength_mM is not None:
        from dnarod.electrostatics import DebyeHuckel

        dh = DebyeHuckel(ionic_strength_mM, temperature_K=temperature_K)
    return RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A1, A2_pN_nm2=A2, kappa0_per_nm=(0.0, 0.0, w0), ring=True,
                    temperature_K=temperature_K, electrostatics=dh, **(hydro or {}))


def _ring_relax(length_bp: int, segment_bp: int, delta_lk: float, anisotropy: float, mean: str, duration_us: float,
                dt_ns: float | None, seed: int, ionic_strength_mM: float | None = None, hydro: dict | None = None) -> dict:
    """Zero-temperature relaxation of a ring with excess link delta_lk from a slightly non-planar circle."""
    from dnarod.geometry import writhe_turns
    from dnarod.rodbd.dynamics import simulate
    from dnarod.rodbd.loops import ring_state
    from dnarod.rodbd.model import energy, strains

    model = _ring_model(length_bp, segment_bp, delta_lk, anisotropy, mean, DEFAULT_TEMPERATURE_K, ionic_strength_mM,
                        hydro)
    n, ds, A1, A2 = model.n_segments, model.ds_nm, model.A1_pN_nm2, model.A2_pN_nm2
    x, q = ring_state(model, 1, out_of_plane_nm=0.05, seed=seed)
    dt = 0.5 * model.stability_limit_ns() if dt_ns is None else dt_ns
    try:
        r = simulate(model, duration_us * 1e3, dt_ns=dt, record_every=max(1, int(duration_us * 1e3 / dt) // 10),
                     start=(x, q), noise=False)
    except RuntimeError as exc:
        fail(str(exc))
    qf = r.frames[0, -1]
    wr = writhe_turns(r.positions[0, -1, :-1], closed=True)
    tw = float((strains(model, qf)[:, 2] - model.kappa0[:, 2]).sum() * ds / (2 * math.pi))
    return {"bc": "ring", "length_bp": n * segment_bp, "segment_nm": ds, "delta_lk_turns": delta_lk, "dt_ns": dt,
            "duration_us": float(r.times_ns[-1]) / 1e3, "temperature_K": 0.0, "A1_pN_nm2": A1, "A2_pN_nm2": A2,
            "C_pN_nm2": model.C_pN_nm2, "energy_start_kT": float(energy(model, q) / model.kT),
            "energy_final_kT": float(r.energy_pN_nm[0, -1] / model.kT), "writhe_turns": float(wr),
            "excess_twist_turns": tw, "michell_twist_turns": float(math.sqrt(3.0) * A1 / model.C_pN_nm2),
            "writhed": bool(abs(wr) > 0.1), **_hydro_keys(model)}


def _hydro_keys(model: Any) -> dict:
    """The summary keys of the node hydrodynamics (``none``: the local drag)."""
    keys: dict = {"hydrodynamics": model.hydrodynamics}
    if model.hydrodynamics != "none":
        keys["bead_radius_nm"] = float(model.bead_radius_nm)
    return keys


def _ring_thermal(length_bp: int, segment_bp: int, delta_lk: float, anisotropy: float, mean: str, duration_us: float,
                  dt_ns: float | None, seed: int, temperature_K: float, trajectories: int, record_every: int,
                  threads: int, ionic_strength_mM: float | None = None, hydro: dict | None = None,
                  scheduler: str | None = None) -> dict:
    """Thermal ring (cyclic Fixman metric) of Lk = 1 turn with delta_lk turns of excess link, from the flat
    circle: mean energy above the circle (against the harmonic count (3N - 7)/2 kT of an isotropic ring, or
    (3N - 6)/2 kT anisotropic, valid below the writhing threshold) and the drift of Tw + Wr (Lk). With
    ``scheduler`` the trajectories run over Dask (``simulate_ensemble``: the numbers of the local run)."""
    import numpy as np

    from dnarod.geometry import writhe_turns
    from dnarod.rodbd.dynamics import simulate_ensemble
    from dnarod.rodbd.hydro import noise_fallback_count
    from dnarod.stats import batch_mean, mean_with_tau
    from dnarod.rodbd.loops import ring_state
    from dnarod.rodbd.model import energy, strains

    model = _ring_model(length_bp, segment_bp, delta_lk, anisotropy, mean, temperature_K, ionic_strength_mM, hydro)
    n, ds, A1, A2 = model.n_segments, model.ds_nm, model.A1_pN_nm2, model.A2_pN_nm2
    x, q = ring_state(model, 1)
    dt = 0.05 * model.stability_limit_ns() if dt_ns is None else dt_ns
    client = _client(scheduler)
    try:
        r = simulate_ensemble(model, duration_us * 1e3, dt_ns=dt, record_every=record_every, trajectories=trajectories,
                              seed=seed, threads=threads, start=(x, q), client=client)
    except RuntimeError as exc:
        fail(str(exc))
    finally:
        if client is not None:
            client.close()
    e_circle = float(energy(model, q) / model.kT)
    keep = slice(r.energy_pN_nm.shape[1] // 10, None)
    e = r.energy_pN_nm[:, keep] / model.kT - e_circle
    est = batch_mean(e.mean(axis=1)) if len(e) >= 4 else mean_with_tau(e)[0]
    stride = max(1, r.frames.shape[1] // 50)
    tw = (strains(model, r.frames[:, ::stride])[..., 2] - model.kappa0[:, 2]).sum(-1) * ds / (2 * math.pi)
    wr = np.array([[writhe_turns(p[:-1], closed=True) for p in tr[::stride]] for tr in r.positions])
    lk0 = float((strains(model, q)[:, 2] - model.kappa0[:, 2]).sum() * ds / (2 * math.pi) + writhe_turns(x[:-1], closed=True))
    zero_modes = 7 if anisotropy == 1.0 else 6
    return {"bc": "ring", "length_bp": n * segment_bp, "segment_nm": ds, "delta_lk_turns": delta_lk, "dt_ns": dt,
            "duration_us": float(r.times_ns[-1]) / 1e3, "trajectories": trajectories, "temperature_K": temperature_K,
            "A1_pN_nm2": A1, "A2_pN_nm2": A2, "C_pN_nm2": model.C_pN_nm2,
            "energy_above_circle_mean_kT": est.value, "energy_above_circle_stderr_kT": est.stderr,
            "energy_above_circle_harmonic_kT": (3 * n - zero_modes) / 2,
            "excess_twist_mean_turns": float(tw.mean()), "writhe_mean_turns": float(wr.mean()),
            "link_start_turns": lk0, "link_drift_max_turns": float(np.abs(tw + wr - lk0).max()),
            "michell_twist_turns": float(math.sqrt(3.0) * A1 / model.C_pN_nm2), "fallback_steps": int(r.fallbacks.sum()),
            "noise_fallbacks": noise_fallback_count(r), "ionic_strength_mM": ionic_strength_mM,
            "electrostatic_energy_mean_kT": None if model.electrostatics is None else float(r.electrostatic_energy_pN_nm.mean() / model.kT),
            **_hydro_keys(model)}


_CK_FIELDS = ("times_ns", "positions", "frames", "energy_pN_nm", "last_positions", "last_frames", "fallbacks",
              "hand_force_pN", "hand_torque_pN_nm")


def _client(scheduler: str | None) -> Any:
    """A Dask client of the scheduler at ``scheduler`` (as ``wlc looping --scheduler``), or None."""
    if not scheduler:
        return None
    try:
        from dask.distributed import Client
    except ImportError:
        fail("--scheduler needs dask.distributed: pip install 'dnarod[distributed]'")
    try:
        return Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        fail(f"--scheduler {scheduler}: no Dask scheduler answered within 10 s ({type(exc).__name__}: {str(exc)[:120]})")


def _save_checkpoint(path: Path, key: str, res: Any, chunks: int) -> None:
    """The thermal result so far and the number of pieces done, atomically (np.savez into the temp file)."""
    import numpy as np

    with io.atomic_path(path) as tmp, open(tmp, "wb") as fh:
        extra = {} if res.electrostatic_energy_pN_nm is None else {"electrostatic_energy_pN_nm": res.electrostatic_energy_pN_nm}
        extra.update({} if res.noise_fallbacks is None else {"noise_fallbacks": res.noise_fallbacks})
        np.savez(fh, key=np.array(key), chunks=np.int64(chunks), dt_ns=np.float64(res.dt_ns),
                 **{k: getattr(res, k) for k in _CK_FIELDS}, **extra)


def _key_options(hydrodynamics: str, bead_radius_nm: float | None, integrator: str) -> str:
    """The checkpoint key's part for the options added in session 5 (empty at their defaults, so that older
    checkpoints still resume)."""
    key = f" hydro={hydrodynamics} a={bead_radius_nm}" if hydrodynamics != "none" else ""
    return key + (f" {integrator}" if integrator != "explicit" else "")


def _resume_point(ck: Path, key: str, resume: bool):
    """The finished work of checkpoint ``ck`` when ``resume`` (its key must match), else None."""
    done = _load_checkpoint(ck, key) if resume else None
    if resume and done is None:
        fail(f"--resume: no checkpoint at {ck}")
    return done


def _load_checkpoint(path: Path, key: str) -> Any:
    """(BdResult so far, pieces done) from a checkpoint written with the same options, else a CLI error."""
    import numpy as np

    from dnarod.rodbd.dynamics import BdResult

    if not path.exists():
        return None
    with np.load(path) as z:
        if str(z["key"]) != key:
            fail(f"--resume: {path} was written with other options ({z['key']}) than now ({key})")
        fields = {k: z[k] for k in _CK_FIELDS}
        for extra in ("electrostatic_energy_pN_nm", "noise_fallbacks"):
            if extra in z:
                fields[extra] = z[extra]
        chunks, dt = int(z["chunks"]), float(z["dt_ns"])
    return BdResult(model=None, dt_ns=dt, **fields), chunks


def write_trajectory(res, h5_path: Path, pdb_path: Path) -> tuple[Path, Path]:
    """Trajectory 0 of a BdResult as H5MD 1.1 (the nodes as particles/rod, bonded in order; the segment
    frames as unit quaternions (w, x, y, z; columns of R = d1, d2, d3) under /observables/rod_frames) and its
    last node positions as a PDB snapshot; both written atomically."""
    import h5py
    import numpy as np

    steps = np.round(res.times_ns / res.dt_ns).astype(np.int64)
    n = res.model.n_segments
    bonds = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    with io.atomic_path(h5_path) as tmp:
        io.write_h5md(tmp, res.positions[0], res.times_ns, steps, group="rod", bonds=bonds)
        with h5py.File(tmp, "a") as f:
            g = f.create_group("observables/rod_frames")
            g.create_dataset("value", data=res.frames[0])
            g.create_dataset("step", data=steps)
            t = g.create_dataset("time", data=res.times_ns)
            t.attrs["unit"] = "ns"
            g.attrs["convention"] = "unit quaternion (w, x, y, z) of each segment; columns of R(q) are d1, d2, d3"
    io.write_chain_pdb(pdb_path, res.positions[0, -1], resname="ROD", remark="dnarod Brownian rod nodes, Angstrom")
    return h5_path, pdb_path


def _outputs(res: Any, out: Path, stem: str, trajectory: bool, rebuild_frame: int | None) -> list[str]:
    """The optional files of a thermal run: H5MD + last-node PDB, and the all-atom rebuild of one record."""
    from dnarod.rodbd.rebuild import rebuild_frame as rebuild

    files = []
    if trajectory:
        files += [str(p) for p in write_trajectory(res, out / f"{stem}_trajectory.h5", out / f"{stem}_last.pdb")]
    if rebuild_frame is not None:
        path = out / f"{stem}_frame_{rebuild_frame}.pdb"
        rep = rebuild(res, rebuild_frame, path)
        console.print(f"all-atom rebuild of record {rep['record']} (t = {rep['time_ns']:.4g} ns): {rep['n_bp']} bp, "
                      f"O3'-P {rep['o3p_distance']['min']:.2f}-{rep['o3p_distance']['max']:.2f} A -> {path}")
        files.append(str(path))
    return files


def register_rod_bd(app: typer.Typer) -> None:
    """Adds ``bd`` to the ``dnarod rod`` group."""
    app.command("bd")(rod_bd_cmd)


def lac_bd_cmd(
    loop: str = typer.Option("U", "--loop", help="U (underwound) or O (overwound)."),
    anisotropy: float = typer.Option(4.0, "--anisotropy", help="A1/A2 (harmonic split at kT 50 nm)."),
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM", help="Debye-Hueckel self-interaction "
                                                   "of the loop at this ionic strength (mM; Manning charge). Default: none."),
    segment_bp: int = typer.Option(2, "--segment-bp", help="Base pairs per segment (1, 2 or 4; 76 must divide)."),
    duration_us: float = typer.Option(0.1, "--duration-us", help="Thermal time per trajectory in us."),
    burn_in_ns: float = typer.Option(20.0, "--burn-in-ns", help="Dropped start of each trajectory (ns)."),
    relax_ns: float = typer.Option(100.0, "--relax-ns", help="Noise-off relaxation from the BVP solution (ns)."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Thermal time step (default 0.2 x the stability limit; "
                                       "implicit: 30 x; split: 1000 x)."),
    integrator: str = typer.Option("auto", "--integrator", help="explicit, implicit (large steps, also for the "
                                   "relaxation; docs/rod_bd.md), split (the split large step at 1000 x the explicit "
                                   "limit: the 1-bp loop's exact energy at ~4 x implicit's speed per simulated time) "
                                   "or auto: split at 1 bp per segment and implicit at 2 bp (each accurate at its "
                                   "default step there: 1000 x and 30 x the limit) without hydrodynamics, else "
                                   "explicit."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories."),
    temperature_K: float = typer.Option(DEFAULT_TEMPERATURE_K, "--temperature-K", help="Temperature (K); 0: relax only."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Same as --temperature-K 0."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Threads (0: all cores); results do not depend on it."),
    out: Path = typer.Option(Path("results/lac_bd"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="Summary JSON (default OUT/lac_bd_summary.json)."),
    checkpoint_ns: float | None = typer.Option(None, "--checkpoint-ns", help="Run in pieces of this many ns, "
                                               "writing OUT/lac_bd_checkpoint.npz after each (progress, --resume)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/lac_bd_checkpoint.npz (same options)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the results of an earlier run in OUT."),
    rebuild_frame: int | None = typer.Option(None, "--rebuild-frame", help="All-atom PDB of record K of trajectory 0 "
                                             "(OUT/lac_bd_frame_K.pdb; negative counts from the end)."),
    trajectory: bool = typer.Option(True, "--trajectory/--no-trajectory", help="Write trajectory 0 as H5MD "
                                    "(OUT/lac_bd_trajectory.h5: nodes, and the segment quaternions under /observables)."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address to spread the thermal "
                                         "trajectories over (the relaxation runs here; same numbers as the local run)."),
    hydrodynamics: opt.RodHydrodynamics = "none",
    bead_radius_nm: opt.RodBeadRadiusNm = None,
    mc_iterations: int | None = typer.Option(None, "--mc-iterations", help="Also draw the loop's exact Boltzmann "
                                             "distribution by Monte Carlo (this many moves of 32 chains; "
                                             "dnarod.rodbd.loopmc; no electrostatics): the *_mc_* keys, an "
                                             "independent reference for the dynamics' averages."),
    configurational_loads: bool = typer.Option(False, "--configurational-loads", help="Also the hand loads as "
                                               "functions of the recorded states (step-independent, ~4 x smaller "
                                               "variance; no electrostatics): the *_configurational_* keys."),
) -> None:
    """Brownian dynamics of the lac loop clamped at the LacA ends: mean elastic energy and the thermal loads
    on the two repressor hands beside the zero-temperature (relaxed discrete and BVP) ones."""
    from dnarod.rodbd.lacloop import thermal_loop

    with user_errors():
        if ionic_strength_mM is not None and not ionic_strength_mM >= 0:
            fail(f"--ionic-strength-mM must be >= 0 mM, got {ionic_strength_mM}")
        if integrator not in ("explicit", "implicit", "split", "auto"):
            fail(f"--integrator {integrator!r}: must be explicit, implicit, split or auto")
        if integrator == "split" and hydrodynamics != "none":
            fail(f"--integrator split has the local drag only; --hydrodynamics {hydrodynamics} needs explicit")
        if integrator == "auto":
            # docs/rod_bd.md "Split integrator": at 1 bp the split step at 1000 x samples the exact energy to
            # ~0.6 % (~10 x the implicit step's simulated time per CPU second at its accurate 30 x); at 2 bp the
            # split step's 1000 x (144-361 ps) is too long (mu = 4: +2 %), and the implicit step at 30 x is within
            # 1.5 sigma of the explicit run in 1/44 of its wall time ("Implicit integrator")
            integrator = ("explicit" if segment_bp > 2 or hydrodynamics != "none" else
                          "split" if segment_bp == 1 else "implicit")
        if segment_bp < 1 or 76 % segment_bp:
            fail(f"--segment-bp {segment_bp}: must divide the 76-bp loop")
        t = 0.0 if no_noise else temperature_K
        if t < 0:
            fail(f"--temperature-K must be >= 0, got {t}")
        ck = out / "lac_bd_checkpoint.npz"
        key = f"{loop} {anisotropy} {segment_bp} {duration_us} {relax_ns} {dt_ns} {trajectories} {t} {seed} {checkpoint_ns}"
        if ionic_strength_mM is not None:
            key += f" I={ionic_strength_mM}"
        done = _resume_point(ck, key + _key_options(hydrodynamics, bead_radius_nm, integrator), resume)

        def save(k: int, total: int, r: Any) -> None:
            _save_checkpoint(ck, key, r, k)
            console.print(f"  piece {k}/{total}: {r.times_ns[-1]:.1f} ns per trajectory (checkpoint {ck})")

        client = _client(scheduler)
        try:
            s, res = thermal_loop(loop, anisotropy=anisotropy, segment_bp=segment_bp, duration_ns=duration_us * 1e3,
                                  burn_in_ns=burn_in_ns, relax_ns=relax_ns, dt_ns=dt_ns, trajectories=trajectories,
                                  temperature_K=t, seed=seed, threads=threads, progress=console.print,
                                  chunk_ns=checkpoint_ns, on_chunk=save if checkpoint_ns else None, resume=done,
                                  ionic_strength_mM=ionic_strength_mM, client=client, hydrodynamics=hydrodynamics,
                                  bead_radius_nm=bead_radius_nm, integrator=integrator, mc_iterations=mc_iterations,
                                  configurational_loads=configurational_loads)
        except RuntimeError as exc:
            fail(str(exc))
        finally:
            if client is not None:
                client.close()
    jpath = json_path or out / "lac_bd_summary.json"
    if res is not None:
        s["files"] = _outputs(res, out, "lac_bd", trajectory, rebuild_frame)
    elif rebuild_frame is not None:
        fail("--rebuild-frame needs a thermal run (--temperature-K > 0)")
    io.write_json(jpath, s)
    if "hand_force_mean_pN" in s:
        for i, name in enumerate(("start", "end")):
            f, e, z = s["hand_force_mean_pN"][i], s["hand_force_stderr_pN"][i], s["hand_force_zero_temperature_pN"][i]
            if "hand_force_configurational_pN" in s:
                console.print(f"hand {name}: F (configurational) = " + ", ".join(
                    f"{a:.2f}±{b:.2f}" for a, b in zip(s["hand_force_configurational_pN"][i],
                                                     s["hand_force_configurational_stderr_pN"][i])) + " pN")
            mc = "" if "hand_force_mc_pN" not in s else (
                "; exact sampler: " + ", ".join(f"{a:.2f}±{b:.2f}" for a, b in zip(s["hand_force_mc_pN"][i],
                                                                               s["hand_force_mc_stderr_pN"][i])))
            console.print(f"hand {name}: F = " + ", ".join(f"{a:.2f}±{b:.2f}" for a, b in zip(f, e))
                          + " pN (0 K: " + ", ".join(f"{a:.2f}" for a in z) + mc + ")")
    console.print(f"wrote {jpath}")
