"""Every bad input a clear error (issue 16): a table of bad inputs by class, run in-process.

Each case must end with exit status 2, exactly one plain line ``error: ...`` on stderr that contains the
expected text (the parameter or file, and the valid range), no traceback, and nothing written into the
output places of the run. The cases are refused before any computing, so each costs milliseconds.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dnarod.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]
DUPLEX_PDB = REPO / "python" / "dnarod" / "data" / "structures" / "1cgp_dna.pdb"

GOOD_MODEL = "[model]\nlength_nm = 40.0\n"
BC = ("[bc]\nstart_r_nm = [0.0, 0.0, 0.0]\nstart_d1 = [0.0, 0.0, 1.0]\nstart_d3 = [1.0, 0.0, 0.0]\n"
      "end_r_nm = [5.0, 3.0, 2.0]\nend_d1 = [0.0, 0.0, 1.0]\nend_d3 = [-1.0, 0.0, 0.0]\n")
CONFIGS = {
    "markup_key.toml": GOOD_MODEL + '"[/x]" = 1\n',
    "sixty.toml": '[model]\nlength_nm = "sixty"\n',
    "model5.toml": "model = 5\n",
    "no_to.toml": GOOD_MODEL + '[[continuation]]\nparameter = "A_over_C"\nsteps = 3\n',
    "no_end.toml": GOOD_MODEL + "[bc]\nend_d1 = [0.0, 0.0, 1.0]\nend_d3 = [-1.0, 0.0, 0.0]\n"
                                '[[continuation]]\nparameter = "move_end"\n',
    "profile.toml": GOOD_MODEL + "A1_pN_nm2 = { s_nm = [0.0, 40.0] }\n",
    "steps0.toml": GOOD_MODEL + BC + '[[continuation]]\nparameter = "move_end"\nsteps = 0\n',
    "steps25.toml": GOOD_MODEL + BC + '[[continuation]]\nparameter = "move_end"\nsteps = 2.5\n',
    "aoc0.toml": GOOD_MODEL + "A_over_C = 0\n",
    "aoc_stage0.toml": GOOD_MODEL + '[[continuation]]\nparameter = "A_over_C"\nto = 0.0\n',
    "bool.toml": "[model]\nlength_nm = true\n",
    "bad_param.toml": GOOD_MODEL + '[[continuation]]\nparameter = "stiffness"\nto = 1.0\n',
    "bad_solver.toml": GOOD_MODEL + "[solver]\ntol = \"fine\"\nbogus = 1\n",
    "bad_toml.toml": "[model\nlength_nm = 40\n",
    "bad_elec.toml": GOOD_MODEL + "[electrostatics]\nionic_strength_mM = \"lots\"\n",
}


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """Files the bad inputs point at: a file, a directory, configs, broken structures, a results set."""
    w = tmp_path_factory.mktemp("world")
    (w / "afile").write_text("not a directory\n")
    (w / "adir").mkdir()
    for name, text in CONFIGS.items():
        (w / name).write_text(text)
    (w / "binary.toml").write_bytes(b"\x00\x01\x02binary\xff")
    (w / "latin1.toml").write_bytes("[model]\nlength_nm = 40.0 # l\xe4nge\n".encode("latin-1"))
    (w / "binary.pdb").write_bytes(bytes(range(256)) * 4)
    lines = DUPLEX_PDB.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("ATOM"))
    abc = list(lines)
    abc[k + 5] = abc[k + 5][:30] + "     abc" + abc[k + 5][38:]
    (w / "abc.pdb").write_text("\n".join(abc) + "\n")
    nan = list(lines)
    nan[k + 5] = nan[k + 5][:30] + "     nan" + nan[k + 5][38:]
    (w / "nan.pdb").write_text("\n".join(nan) + "\n")
    (w / "empty.pdb").write_text("REMARK nothing here\nEND\n")
    # an earlier looping run's results
    (w / "loops").mkdir()
    (w / "loops" / "first_passage_l2_a5.csv").write_text("trajectory,time_ns,censored\n0,1.0,0\n")
    (w / "model.h5").write_bytes(b"\x89HDF\r\n")  # a broken HDF5 file (bad signature)
    (w / "seq.txt").write_text("ACGT\n")
    import h5py
    import numpy as np

    with h5py.File(w / "rod.h5", "w") as f:   # a straight 4-bp rod solution
        g = f.create_group("solution")
        s_nm = np.linspace(0.0, 3 * 0.338, 4)
        g["s_nm"], g["r_nm"] = s_nm, np.stack([0 * s_nm, 0 * s_nm, s_nm], axis=1)
        g["d1"], g["d2"], g["d3"] = (np.tile(np.eye(3)[k], (4, 1)) for k in range(3))
    return w


NO_ROOT = pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")

# (id, argv with {w} = the world directory and {o} = a fresh output directory, text the error line holds)
CASES = [
    # 1. output paths: checked before computing
    ("eq out is a file", ["wlc", "equilibrium", "--out", "{w}/afile"], "--out {w}/afile is a file, not a directory"),
    ("eq json is a dir", ["wlc", "equilibrium", "--out", "{o}", "--json", "{w}/adir"], "--json {w}/adir is a directory"),
    ("eq out under a file", ["wlc", "equilibrium", "--out", "{w}/afile/sub"], "is a file, so"),
    ("bd json is a dir", ["wlc", "bd", "--out", "{o}", "--json", "{w}/adir"], "--json {w}/adir is a directory"),
    ("bd trajectory is a dir", ["wlc", "bd", "--out", "{o}", "--trajectory", "{w}/adir"], "--trajectory"),
    ("bd snapshot gro", ["wlc", "bd", "--out", "{o}", "--snapshot", "{o}/x.gro"], "use one of .pdb, .xyz"),
    ("looping json is a dir", ["wlc", "looping", "--out", "{o}", "--json", "{w}/adir"], "is a directory"),
    ("looping rerun without --resume", ["wlc", "looping", "--out", "{w}/loops"],
     "already holds results of an earlier run (first_passage_l2_a5.csv): pass --resume"),
    ("ring out is a file", ["rod", "ring", "--out", "{w}/afile"], "is a file, not a directory"),
    ("ring json is a dir", ["rod", "ring", "--out", "{o}", "--json", "{w}/adir"], "is a directory"),
    ("rod solve json is a dir", ["rod", "solve", "{w}/sixty.toml", "--out", "{o}", "--json", "{w}/adir"],
     "is a directory"),
    ("rod bd json is a dir", ["rod", "bd", "--out", "{o}", "--json", "{w}/adir"], "is a directory"),
    ("jfactor out is a file", ["jfactor", "ring", "--out", "{w}/afile"], "is a file, not a directory"),
    ("lac json is a dir", ["lac", "solve", "--json", "{w}/adir"], "is a directory"),
    ("frames json is a dir", ["structure", "frames", str(DUPLEX_PDB), "--json", "{w}/adir"], "is a directory"),
    ("build out is a dir", ["structure", "build", "{w}/model.h5", "--sequence", "ACGT", "--out", "{w}/adir"],
     "--out {w}/adir is a directory"),
    # 2. messages: plain text, the file named
    ("markup in a key", ["rod", "solve", "{w}/markup_key.toml", "--out", "{o}"], "unknown keys ['[/x]']"),
    ("markup in a path", ["rod", "solve", "{w}/br[red]/x.toml", "--out", "{o}"], "br[red]/x.toml does not exist"),
    ("string length", ["rod", "solve", "{w}/sixty.toml", "--out", "{o}"],
     "[model].length_nm must be a number, got 'sixty'"),
    ("model = 5", ["rod", "solve", "{w}/model5.toml", "--out", "{o}"], "[model] must be a table, got 5"),
    ("config is a dir", ["rod", "solve", "{w}/adir", "--out", "{o}"], "{w}/adir is a directory, not a file"),
    ("structure is a dir", ["structure", "frames", "{w}/adir"], "{w}/adir is a directory, not a file"),
    ("invalid TOML names the file", ["rod", "solve", "{w}/bad_toml.toml", "--out", "{o}"],
     "config {w}/bad_toml.toml is not valid TOML"),
    ("ratio message", ["wlc", "looping", "--length-lp", "1,1.0000001", "--out", "{o}"],
     "5.0000005 segments, not a whole number (nearest lengths 50 or 60 nm)"),
    ("not an integer", ["wlc", "equilibrium", "--samples", "x", "--out", "{o}"], "Invalid value for '--samples'"),
    ("unknown option", ["wlc", "bd", "--bogus", "--out", "{o}"], "No such option: --bogus"),
    ("list not numbers", ["wlc", "equilibrium", "--length-lp", "1,abc", "--out", "{o}"],
     "--length-lp must be numbers, got 'abc'"),
    # 3. silently wrong answers, now refused
    ("bd record longer than run", ["wlc", "bd", "--duration-us", "2", "--record-ns", "1e6", "--out", "{o}"],
     "duration_us=2 us holds 0 record(s) of record_ns=1e+06 ns"),
    ("bd too short", ["wlc", "bd", "--duration-us", "0.0005", "--out", "{o}"], "at least 10 are needed"),
    ("equilibrium one segment", ["wlc", "equilibrium", "--length-lp", "0.2", "--out", "{o}"],
     "is 1 segment of --segment-nm 10 nm: a chain needs at least 2 segments"),
    ("bd one segment", ["wlc", "bd", "--length-lp", "0.2", "--out", "{o}"], "needs at least 2 segments"),
    ("looping empty list", ["wlc", "looping", "--length-lp", ",", "--out", "{o}"],
     "--length-lp needs at least one value"),
    ("looping negative length second", ["wlc", "looping", "--length-lp", "1,-1", "--out", "{o}"],
     "length_nm must be > 0 nm, got -50.0 nm"),
    ("looping radius too big for 2nd length", ["wlc", "looping", "--length-lp", "2,1", "--a-reac-nm", "60",
                                               "--out", "{o}"], "a_reac_nm must be < the contour length 50 nm"),
    ("midpoint dt 10 short run", ["wlc", "bd", "--dt-ns", "10", "--scheme", "midpoint", "--duration-us", "0.2",
                                  "--out", "{o}"], "dt_ns=10 ns is too large for this chain"),
    ("looping dt too large", ["wlc", "looping", "--dt-ns", "8", "--out", "{o}"], "dt_ns=8 ns is too large"),
    ("frames binary pdb", ["structure", "frames", "{w}/binary.pdb"], "is a binary file"),
    ("build join binary", ["structure", "build", "{w}/rod.h5", "--sequence", "ACGT", "--out", "{o}/x.pdb",
                           "--join", "{w}/binary.pdb"], "is a binary file"),
    ("frames abc coordinates", ["structure", "frames", "{w}/abc.pdb"], "coordinate x (columns 31-38) is 'abc'"),
    ("frames nan coordinates", ["structure", "frames", "{w}/nan.pdb"], "coordinate x is 'nan'"),
    ("frames no atoms", ["structure", "frames", "{w}/empty.pdb"], "holds no atoms"),
    ("phosphates without salt", ["lac", "solve", "--phosphate-pdb", str(DUPLEX_PDB)], "needs --ionic-strength-mM"),
    # 4. sizes and numerics
    ("equilibrium 1e9 l_p", ["wlc", "equilibrium", "--length-lp", "1e9", "--out", "{o}"],
     "segments is more than the 1e+07"),
    ("segment 1e-9", ["wlc", "equilibrium", "--length-lp", "1", "--segment-nm", "1e-9", "--out", "{o}"],
     "segments is more than the 1e+07"),
    ("bd 1e7 l_p", ["wlc", "bd", "--length-lp", "1e7", "--out", "{o}"], "segments is more than the 1e+07"),
    ("lp 1e300", ["wlc", "equilibrium", "--length-lp", "1", "--lp-nm", "1e300", "--out", "{o}"],
     "segments is more than the 1e+07"),
    ("lp 1e300 short", ["wlc", "bd", "--length-lp", "1e-298", "--lp-nm", "1e300", "--out", "{o}"],
     "segment_nm / lp_nm must lie in [1e-07, 30]"),
    ("bins 1e12", ["wlc", "equilibrium", "--length-lp", "1", "--bins", "1000000000000", "--out", "{o}"],
     "bins=1000000000000 histograms and 5-segment chains needs about"),
    ("samples 1e23", ["wlc", "equilibrium", "--length-lp", "1", "--samples", "100000000000000000000000",
                      "--out", "{o}"], "elementary steps, more than the 1e+13"),
    ("ring twist 1e6", ["rod", "ring", "--twist-turns", "1e6", "--out", "{o}"], "twist_turns (--twist-turns) must lie in"),
    ("ring A/C 1e9", ["rod", "ring", "--a-over-c", "1e9", "--out", "{o}"], "a_over_c (--a-over-c) must lie in"),
    ("ring length nan", ["rod", "ring", "--length-nm", "nan", "--out", "{o}"], "length_nm (--length-nm) must be"),
    ("stage without to", ["rod", "solve", "{w}/no_to.toml", "--out", "{o}"],
     "[[continuation]][0].to is missing (the target value of A_over_C)"),
    ("no end_r_nm", ["rod", "solve", "{w}/no_end.toml", "--out", "{o}"], "[bc].end_r_nm is missing"),
    ("profile without values", ["rod", "solve", "{w}/profile.toml", "--out", "{o}"],
     "[model].A1_pN_nm2 is a profile table and needs s_nm = [...] and values = [...]; missing ['values']"),
    ("steps = 0", ["rod", "solve", "{w}/steps0.toml", "--out", "{o}"], "[[continuation]][0].steps must lie in [1"),
    ("steps = 2.5", ["rod", "solve", "{w}/steps25.toml", "--out", "{o}"],
     "[[continuation]][0].steps must be a whole number of steps"),
    ("A_over_C = 0", ["rod", "solve", "{w}/aoc0.toml", "--out", "{o}"], "[model].A_over_C must be > 0, got 0"),
    ("A_over_C stage to 0", ["rod", "solve", "{w}/aoc_stage0.toml", "--out", "{o}"],
     "[[continuation]][0].to must be > 0"),
    ("bool length", ["rod", "solve", "{w}/bool.toml", "--out", "{o}"], "[model].length_nm must be a number, got True"),
    ("unknown stage parameter", ["rod", "solve", "{w}/bad_param.toml", "--out", "{o}"],
     "[[continuation]][0].parameter must be one of"),
    ("bad solver table", ["rod", "solve", "{w}/bad_solver.toml", "--out", "{o}"], "[solver] has unknown keys ['bogus']"),
    ("bad electrostatics", ["rod", "solve", "{w}/bad_elec.toml", "--out", "{o}"],
     "[electrostatics].ionic_strength_mM must be a number, got 'lots'"),
    ("binary config", ["rod", "solve", "{w}/binary.toml", "--out", "{o}"], "is a binary file (NUL byte at 0)"),
    ("latin-1 config", ["rod", "solve", "{w}/latin1.toml", "--out", "{o}"], "is not UTF-8 text (byte"),
    ("scheduler not an address", ["wlc", "looping", "--scheduler", "notanaddress", "--out", "{o}"],
     "--scheduler 'notanaddress' is not a scheduler address"),
    ("scheduler bad port", ["wlc", "looping", "--scheduler", "tcp://localhost:99999", "--out", "{o}"],
     "is not a scheduler address"),
    ("broken solution file", ["structure", "build", "{w}/model.h5", "--sequence", "ACGT", "--out", "{o}/x.pdb"],
     "is not a readable HDF5 file"),
    ("bd nan temperature", ["wlc", "bd", "--temperature-K", "nan", "--out", "{o}"], "temperature_K must be a number"),
    ("bd inf viscosity", ["wlc", "bd", "--viscosity-mPa-s", "inf", "--out", "{o}"], "viscosity_mPa_s must be finite"),
    ("equilibrium nan radius", ["wlc", "equilibrium", "--length-lp", "1", "--a-reac-nm", "nan", "--out", "{o}"],
     "a_reac_nm[0] must be a number, got NaN"),
    ("rod bd nan anisotropy", ["rod", "bd", "--anisotropy", "nan", "--out", "{o}"], "--anisotropy must be > 0"),
]
UNWRITABLE = [("unwritable parent", ["wlc", "equilibrium", "--out", "{w}/ro/sub"], "is not writable")]


def _tree(d: Path) -> dict[str, float]:
    return {str(p.relative_to(d)): p.stat().st_mtime for p in d.rglob("*")} if d.exists() else {}


def _run_case(world: Path, tmp_path: Path, argv: list[str], needle: str) -> None:
    out = tmp_path / "out"
    args = [a.replace("{w}", str(world)).replace("{o}", str(out)) for a in argv]
    needle = needle.replace("{w}", str(world))
    before = _tree(world)
    res = runner.invoke(app, args)
    err = res.stderr
    assert res.exit_code == 2, (args, res.exit_code, res.output, res.exception)
    assert "Traceback" not in res.output
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("note:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert needle in lines[0], lines[0]
    assert not out.exists() or not any(out.iterdir()), sorted(out.rglob("*"))
    assert _tree(world) == before   # nothing written among the inputs either


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line(world: Path, tmp_path: Path, case):
    _run_case(world, tmp_path, case[1], case[2])


@NO_ROOT
@pytest.mark.parametrize("case", UNWRITABLE, ids=[c[0] for c in UNWRITABLE])
def test_unwritable_output_is_refused(world: Path, tmp_path: Path, case):
    (world / "ro").mkdir(exist_ok=True)
    os.chmod(world / "ro", 0o555)
    try:
        _run_case(world, tmp_path, case[1], case[2])
    finally:
        os.chmod(world / "ro", 0o755)


def test_help_shows_brackets():
    res = runner.invoke(app, ["rod", "solve", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    assert "[model], [initial], [bc], [[continuation]], [solver]" in res.output


def test_api_type_and_size_checks():
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import BeadRodModel
    from dnarod.wlc.looping import first_passage

    with pytest.raises(TypeError, match="segment_nm must be a number, got True"):
        DiscreteWLC(100.0, segment_nm=True)
    with pytest.raises(ValueError, match="segments is more than"):
        DiscreteWLC(1e300, lp_nm=1e300)
    with pytest.raises(TypeError, match="client must be a dask.distributed.Client"):
        first_passage(BeadRodModel(DiscreteWLC(100.0)), 5.0, 2, client="x")
    with pytest.raises(TypeError, match="length_nm must be a number"):
        DiscreteWLC("100")


def test_pdb_writer_refuses_nan_and_writes_mmcif_beyond_the_columns(tmp_path: Path):
    import gemmi
    import numpy as np

    from dnarod import io

    with pytest.raises(io.PdbRangeError, match="non-finite"):
        io.write_chain_pdb(tmp_path / "n.pdb", np.full((3, 3), np.nan))
    assert not list(tmp_path.iterdir())
    x = np.array([[0.0, 0.0, 0.0], [1500.0, -200.0, 30.0]])   # nm: 15000 A and -2000 A do not fit
    p = io.write_chain_pdb(tmp_path / "big.pdb", x)
    assert p.suffix == ".cif" and not (tmp_path / "big.pdb").exists()
    st = gemmi.read_structure(str(p))
    pos = [a.atom.pos for a in st[0].all()]
    assert len(pos) == 2 and abs(pos[1].x - 15000.0) < 1e-3 and abs(pos[1].y + 2000.0) < 1e-3
    with pytest.raises(io.PdbRangeError, match="outside what the PDB format's fixed columns hold"):
        io.pdb_atom_lines([("A", "ROD", 1, "CA", (-1000.5, 0.0, 0.0), "C")])


def test_existing_output_files_are_replaced(tmp_path: Path):
    """A rerun writing the same --json and --out is not an error (only resumable runs ask for --resume)."""
    args = ["wlc", "equilibrium", "--length-lp", "1", "--samples", "200", "--method", "direct", "--bins", "10",
            "--no-progress", "--out", str(tmp_path / "o"), "--json", str(tmp_path / "s.json")]
    for _ in range(2):
        res = runner.invoke(app, args)
        assert res.exit_code == 0, res.output


def test_output_files_follow_the_umask(tmp_path: Path):
    from dnarod import io

    old = os.umask(0o027)
    try:
        p = io.write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == 0o640


def test_stale_temporaries_are_cleaned(tmp_path: Path):
    from dnarod import io

    dead = tmp_path / ".summary.json.999999999.abcd.tmp"   # no such pid
    dead.write_text("{")
    mine = tmp_path / f".x.json.{os.getpid()}.zz.tmp"
    mine.write_text("{")
    assert io.clean_stale_temporaries(tmp_path) == [dead]
    assert mine.exists() and not dead.exists()


def test_coarse_ring_scan_follows_its_branch(tmp_path: Path):
    """`--scan-to 1 --steps 1` once landed on the untwisted ring (E = 9.87 kT at Tw = 1, another linking
    number): the scan now refines its step and every point carries the imposed link."""
    import json

    import numpy as np

    js = tmp_path / "s.json"
    res = runner.invoke(app, ["rod", "ring", "--scan-to", "1", "--steps", "1", "--out", str(tmp_path),
                              "--json", str(js)])
    assert res.exit_code == 0, res.output
    assert "the scan used 5 steps" in res.stderr
    d = json.loads(js.read_text())
    # exact twisted-circle energy, 2 pi^2 A / L + 2 pi^2 C Tw^2 / L, in kT (A = kT 50 nm, C = A / (2/3), L = 100)
    exact = [2 * np.pi**2 * 50.0 / 100 * (1 + p["parameter"] ** 2 / (2 / 3)) for p in d["scan"]]
    assert np.allclose([p["energy_kT"] for p in d["scan"]], exact, rtol=1e-6)
    assert d["scan_steps"] == 5 and d["scan"][-1]["parameter"] == 1.0


def test_bd_trajectory_writes_every_trajectory_it_keeps(tmp_path: Path):
    import h5py

    t = tmp_path / "t.h5"
    res = runner.invoke(app, ["wlc", "bd", "--length-lp", "1", "--duration-us", "0.3", "--trajectories", "3",
                              "--trajectory", str(t), "--out", str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    with h5py.File(t) as h:
        assert sorted(h["particles"]) == ["chain", "chain_1", "chain_2"]
        assert h["particles/chain_2/position/value"].shape == h["particles/chain/position/value"].shape


def test_bd_says_when_it_rounds_the_request(tmp_path: Path):
    res = runner.invoke(app, ["wlc", "bd", "--length-lp", "1", "--duration-us", "1.001", "--dt-ns", "2",
                              "--record-ns", "15", "--trajectories", "1", "--no-progress", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "records every 16 ns" in res.stderr and "the run is 1.008 us" in res.stderr
