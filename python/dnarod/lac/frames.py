"""Boundary conditions of the lac repressor loop: end frames of the two repressor-bound operator segments.

Source and citation (keep with the numbers)
-------------------------------------------
The numbers below are the terminal base-pair frames of the two 14-bp operator segments of the *LacA*
composite lac repressor tetramer model: each dimer + operator is PDB 1EFA (Bell & Lewis 2000, Nat Struct
Biol 7:209), placed in the V-shaped tetramer arrangement of Lewis et al. 1996 (Science 271:1247; PDB
1LBI/1LBG). The model file (GPL-3.0, Olson-lab DNA server, github lukeczapla/DNAServer LacA.pdb) is *not*
shipped; only these derived frame numbers are, as facts. They were computed with a 3DNA-equivalent
standard-reference-frame fit (Olson et al. 2001, J Mol Biol 313:229; checked against 3DNA to 0.01) and are
reproduced by ``dnarod structure ends`` from the model (tests/test_lac_frames.py).

Coordinates are in the model's frame (Angstrom): base pair E18:F5 at the origin with identity axes. At the
loop start d3 points out of operator 1 into the loop; at the loop end d3 points from the loop into operator 2.
Quaternions are (w, x, y, z), the rotation taking the lab axes to (d1, d2, d3).

This is not the deposited 1LBI structure used by the seed paper, so the paper's exact energies are not
expected from these ends; its qualitative findings are.
"""

from __future__ import annotations

CITATION = (
    "LacA composite lac repressor tetramer model: dimer+operator from PDB 1EFA (Bell & Lewis 2000, "
    "Nat Struct Biol 7:209) in the tetramer arrangement of Lewis et al. 1996 (Science 271:1247, PDB 1LBI/1LBG); "
    "terminal base-pair frames by a 3DNA-equivalent fit (Olson et al. 2001, J Mol Biol 313:229)."
)

# The four ways a loop can join the two operators (two antiparallel, two parallel): start at a terminal base
# pair of operator 1 (chains E/F), end at one of operator 2 (chains G/H). Angstrom; quaternions w, x, y, z.
END_FRAME_CASES: tuple[dict, ...] = (
    {"start_bp": "E5T:F18A", "end_bp": "G5T:H18A",
     "r0": (-15.958, 18.15, -33.307), "d1_0": (-0.1504, -0.6875, -0.7105), "d2_0": (-0.6103, -0.5008, 0.6137),
     "d3_0": (-0.7777, 0.5259, -0.3443), "q0": (0.0337, 0.6509, -0.4985, -0.5716),
     "rL": (25.612, 52.581, -48.65), "d1_L": (0.8598, -0.5095, -0.0338), "d2_L": (-0.4495, -0.7866, 0.4234),
     "d3_L": (-0.2423, -0.3488, -0.9053), "qL": (0.2049, 0.9423, -0.2544, -0.0733),
     "end_to_end_distance": 56.12, "angle_d3_0_d3_L_deg": 71.5, "relative_rotation_angle_deg": 75.8},
    {"start_bp": "E5T:F18A", "end_bp": "G18A:H5T",
     "r0": (-15.958, 18.15, -33.307), "d1_0": (-0.1504, -0.6875, -0.7105), "d2_0": (-0.6103, -0.5008, 0.6137),
     "d3_0": (-0.7777, 0.5259, -0.3443), "q0": (0.0337, 0.6509, -0.4985, -0.5716),
     "rL": (14.723, 63.41, -86.827), "d1_L": (-0.5922, -0.6747, -0.4405), "d2_L": (0.6886, -0.1398, -0.7116),
     "d3_L": (0.4185, -0.7248, 0.5474), "qL": (-0.4515, -0.0073, -0.4757, 0.7549),
     "end_to_end_distance": 76.51, "angle_d3_0_d3_L_deg": 153.5, "relative_rotation_angle_deg": 155.2},
    {"start_bp": "E18A:F5T", "end_bp": "G5T:H18A",
     "r0": (-0.0, 0.0, -0.0), "d1_0": (1.0, 0.0001, -0.0001), "d2_0": (-0.0001, 1.0, -0.0002),
     "d3_0": (0.0001, 0.0002, 1.0), "q0": (1.0, -0.0001, 0.0, 0.0001),
     "rL": (25.612, 52.581, -48.65), "d1_L": (0.8598, -0.5095, -0.0338), "d2_L": (-0.4495, -0.7866, 0.4234),
     "d3_L": (-0.2423, -0.3488, -0.9053), "qL": (0.2049, 0.9423, -0.2544, -0.0733),
     "end_to_end_distance": 76.08, "angle_d3_0_d3_L_deg": 154.9, "relative_rotation_angle_deg": 156.4},
    {"start_bp": "E18A:F5T", "end_bp": "G18A:H5T",
     "r0": (-0.0, 0.0, -0.0), "d1_0": (1.0, 0.0001, -0.0001), "d2_0": (-0.0001, 1.0, -0.0002),
     "d3_0": (0.0001, 0.0002, 1.0), "q0": (1.0, -0.0001, 0.0, 0.0001),
     "rL": (14.723, 63.41, -86.827), "d1_L": (-0.5922, -0.6747, -0.4405), "d2_L": (0.6886, -0.1398, -0.7116),
     "d3_L": (0.4185, -0.7248, 0.5474), "qL": (-0.4515, -0.0073, -0.4757, 0.7549),
     "end_to_end_distance": 108.52, "angle_d3_0_d3_L_deg": 56.8, "relative_rotation_angle_deg": 126.3},
)

# Coarse protein geometry of the same model (Angstrom), derived numbers only: the centroid of all atoms of
# each repressor chain and of the tetramer, and the centroids of the two operator duplexes. Used for the
# "pointing away from / towards the repressor" classification and the coarse steric checks.
PROTEIN_CHAIN_CENTROIDS_A: dict[str, tuple[float, float, float]] = {
    "A": (13.9, -19.7, -48.5), "B": (28.7, -8.1, -42.6), "C": (40.1, 16.0, -80.6), "D": (20.9, 11.9, -82.0),
}
PROTEIN_CHAIN_RG_A = {"A": 26.3, "B": 27.7, "C": 26.6, "D": 27.8}
TETRAMER_CENTROID_A = (25.9, 0.0, -63.4)
OPERATOR_CENTROIDS_A = {"EF": (-5.85, 7.3, -18.6), "GH": (20.95, 54.95, -68.9)}
OPERATOR_SEGMENT_BP = 14
"""Base pairs of each bound operator segment in the model."""
