"""The lac length scan with CAP's volume as a load (issue 15 s. 3, docs/sterics.md s. 4b):
``lac scan-length --sterics --cap --cap-pdb F --cap-load`` and its step budget (1CGP and the LacA model from
../shared/reference/structures; the scan test is skipped when they are absent)."""

import json
import time
from pathlib import Path

import pytest

from dnarod.lac import capscan
from dnarod.sterics import CONTACT_TOLERANCE_NM

REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "structures"
LACA, CGP = REF / "lacR_tetramer_model_LacA.pdb", REF / "1cgp.pdb"
needs_files = pytest.mark.skipif(not (CGP.is_file() and LACA.is_file()),
                                 reason="1cgp.pdb or the LacA model not in ../shared/reference/structures")


def test_a_length_step_over_its_budget_is_abandoned_with_the_length(monkeypatch):
    def slow(sol, n, sterics):
        for _ in range(500):                                   # 5 s of Python statements: the timer interrupts
            time.sleep(0.01)
        return sol

    monkeypatch.setattr(capscan, "grow_length", slow)
    t = time.perf_counter()
    with pytest.raises(capscan.StepTimeout, match="88 -> 89 bp ran past its budget of 0.2 s"):
        capscan.grow_length_within(object(), 89, 0.2)
    assert time.perf_counter() - t < 2.0
    monkeypatch.setattr(capscan, "grow_length", lambda sol, n, sterics: (time.sleep(0.3), sol)[1])
    assert capscan.grow_length_within("loop", 89, None) == "loop"   # no budget: the step runs to its end
    assert capscan.grow_length_within("loop", 89, 5.0) == "loop"    # within the budget, and the timer is off after it
    with pytest.raises(ValueError, match="step_budget_s"):
        capscan.scan_length_cap_load("O", CGP, step_budget_s=0.0)


@needs_files
def test_scan_length_with_the_cap_load_cli(tmp_path):
    """O + CAP 76 -> 77 bp with the CAP load: the grown 77-bp row is the 77-bp loop solved directly with the load
    (an independent path: pipeline at 77 bp, then the CAP load), CAP clear of the loop and the repressor."""
    from typer.testing import CliRunner

    from dnarod.cli import app
    from dnarod.lac import solve_loop
    from dnarod.lac.volume import with_cap_load

    js = tmp_path / "scan.json"
    res = CliRunner().invoke(app, ["lac", "scan-length", "--loop", "O", "--cap", "--sterics", "--protein-pdb", str(LACA),
                                   "--cap-pdb", str(CGP), "--cap-load", "--from", "76", "--to", "77", "--json", str(js)])
    assert res.exit_code == 0, res.output
    d = json.loads(js.read_text())
    assert d["cap_load"] is True and d["stopped"] is None and [r["length_bp"] for r in d["rows"]] == [76, 77]
    for r in d["rows"]:
        assert r["cap_clearance_nm"] >= -CONTACT_TOLERANCE_NM and r["within_tolerance"]
        assert r["link_turns"] == pytest.approx(8.0, abs=1e-3)
        # CAP pressed on the repressor (documented 46 and 40 pN at 76 and 77 bp)
        assert any(c["source"] == "attached-partner" and c["force_pN"] > 10 for c in r["contacts"])
    assert d["rows"][1]["energy_elastic_kT"] < d["rows"][0]["energy_elastic_kT"]
    assert d["optimal_length_bp"] == 77 and d["cap_possible_bp"] == [76, 77]
    sol, rep = solve_loop("O", length_bp=77, cap=True, sterics=True, protein_pdb=LACA, cap_pdb=CGP)
    _, direct = with_cap_load(sol, rep, CGP, LACA)
    # the same equilibrium by two paths: to the penalty's continuation (the two end on different meshes)
    assert d["rows"][1]["energy_elastic_kT"] == pytest.approx(direct["energy_elastic_kT"], abs=2e-3)
    assert d["rows"][1]["cap_clearance_nm"] == pytest.approx(direct["cap_clearance_nm"], abs=2e-3)
    bad = CliRunner().invoke(app, ["lac", "scan-length", "--loop", "O", "--cap", "--cap-load"])
    assert bad.exit_code != 0 and "--cap-load needs" in bad.output
