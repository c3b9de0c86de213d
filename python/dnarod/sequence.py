"""Sequence-dependent DNA: step tables -> intrinsic rod shape kappa1_0(s), kappa2_0(s), omega_0(s) and rigidities.

Frame convention
----------------
The rod directors are the base-pair axes of Olson et al. 2001: d1 = x (towards the major groove), d2 = y
(towards the strand-I backbone), d3 = z (strand I 5'->3'). A base-pair step is the rotation from pair i to pair i+1
given by tilt (about x), roll (about y) and twist (about z) in the CEHS construction of 3DNA
(:func:`dnarod.steps.step_transform`). Over a step of length h the rod has the constant strain
``k = (kappa1, kappa2, omega)`` (body components) whose rotation ``exp(h [k]x)`` equals that step rotation exactly,
so

* kappa1_0 comes from **tilt** (bending about d1), kappa2_0 from **roll** (bending about d2), omega_0 from twist;
* to first order kappa1_0 = tilt / h, kappa2_0 = roll / h, omega_0 = twist / h (the ``method='linear'`` option).

Positive roll opens the base-pair step towards the minor groove, i.e. bends the rod towards the major groove (d1).

Rigidities
----------
The Olson et al. 1998 force constants f (kT/deg^2 for the angular block) give a step energy
E = 1/2 f (delta theta_deg)^2; a rod segment of length h with rigidity A has E = 1/2 (A / h) (delta theta_rad)^2,
so A = f (180/pi)^2 h, in kT nm (i.e. A / kT is a persistence length in nm). A1 comes from tilt-tilt, A2 from
roll-roll and C from twist-twist. ``method='diagonal'`` reads the diagonal of the angular block;
``method='marginal'`` first integrates out the three translations and the off-diagonal couplings do not enter
(the inverse of the marginal angular covariance, diagonal of the Schur complement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import uniform_filter1d

from dnarod._validate import choice, integer, positive
from dnarod.data import read_table
from dnarod.steps import frames_from_step_parameters, rotation_vector, step_transform
from dnarod.units import ANGSTROM_NM, DNA_RISE_NM

BASES = "ACGT"
COMPLEMENT = {"A": "T", "T": "A", "G": "C", "C": "G"}
"""Watson-Crick partner of each base."""
WEDGE_MODELS = ("bolshoy_trifonov_1991", "aa_wedge_ulanovsky", "calladine_drew", "cacchione_desantis")
TABLES = ("olson1998", "olson1998_averages") + WEDGE_MODELS
"""Step tables known to :func:`step_table`."""
WEDGE_MODEL_RISE_A = 3.38
"""Rise of the wedge models (Goodsell & Dickerson 1994 / dnacurve convention), Angstrom."""


def validate_sequence(sequence: str, name: str = "sequence") -> str:
    """Upper-case a DNA sequence and check that it holds only A, C, G, T.

    Parameters
    ----------
    sequence : str
        Strand-I sequence 5'->3'; whitespace is ignored, case is not significant.
    name : str
        Parameter name used in the error message.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        When the sequence is empty or holds other letters (their positions are named).
    """
    if not isinstance(sequence, str):
        raise TypeError(f"{name} must be a string of A, C, G, T, got {type(sequence).__name__}")
    seq = "".join(sequence.split()).upper()
    if not seq:
        raise ValueError(f"{name} is empty; give a DNA sequence of the letters A, C, G, T")
    bad = [(i, c) for i, c in enumerate(seq) if c not in BASES]
    if bad:
        shown = ", ".join(f"{c!r} at {i + 1}" for i, c in bad[:5]) + (" ..." if len(bad) > 5 else "")
        raise ValueError(f"{name} may hold only the letters A, C, G, T; found {shown} (length {len(seq)})")
    return seq


def complement_step(step: str) -> str:
    """The same step read on the other strand: XY -> comp(Y) comp(X)."""
    return COMPLEMENT[step[1]] + COMPLEMENT[step[0]]


@dataclass
class StepTable:
    """Intrinsic step parameters (and optional force constants) of the 16 dinucleotide steps.

    Attributes
    ----------
    name : str
    params : dict step -> (6,) array: shift, slide, rise (Angstrom), tilt, roll, twist (deg)
    force_constants : dict step -> (6, 6) array in kT/A^2, kT/(A deg), kT/deg^2 (same order), or empty
    citation : str
    """

    name: str
    params: dict[str, np.ndarray]
    force_constants: dict[str, np.ndarray] = field(default_factory=dict)
    citation: str = ""


_F_ORDER = ("shift", "slide", "rise", "tilt", "roll", "twist")


def step_table(name: str = "olson1998") -> StepTable:
    """Load a packaged step table with all 16 steps.

    Parameters
    ----------
    name : str
        ``'olson1998'`` (default; Olson et al. 1998 intrinsic parameters and force constants), ``'olson1998_averages'``
        (their Table 1 means, 10 unique steps) or a wedge model of :data:`WEDGE_MODELS` (Bolshoy et al. 1991 and
        others as tabulated by Goodsell & Dickerson 1994; rise 3.38 A, shift = slide = 0).

    Returns
    -------
    StepTable

    Notes
    -----
    Tables with 10 unique steps are completed with the complementary steps, which have the same slide, rise, roll
    and twist and the opposite shift and tilt (Olson et al. 1998; dnacurve). The wedge-model roll and tilt are taken
    as tabulated; their sign convention is that of Goodsell & Dickerson, which for roll agrees with 3DNA (A-tract
    steps have negative roll, compressing the minor groove).
    """
    choice("table", name, list(TABLES))
    params: dict[str, np.ndarray] = {}
    fc: dict[str, np.ndarray] = {}
    if name == "olson1998":
        _, rows, cit = read_table("olson1998")
        for r in rows:
            st = r["step"]
            params[st] = np.array([float(r[f"p0_{k}"]) for k in _F_ORDER])
            F = np.zeros((6, 6))
            for i, a in enumerate(_F_ORDER):
                for j, b in enumerate(_F_ORDER):
                    key = f"f_{a}_{b}" if i <= j else f"f_{b}_{a}"
                    F[i, j] = float(r[key])
            fc[st] = F
    elif name == "olson1998_averages":
        _, rows, cit = read_table("olson1998_averages")
        for r in rows:
            st = r["step"]
            if len(st) != 2 or any(c not in BASES for c in st):
                continue
            params[st] = np.array([float(r[k]) for k in _F_ORDER])
    else:
        _, rows, cit = read_table("wedge_models")
        for r in rows:
            if r["model"] != name:
                continue
            params[r["step"]] = np.array([0.0, 0.0, WEDGE_MODEL_RISE_A, float(r["tilt"]), float(r["roll"]),
                                          float(r["twist"])])
    for st in list(params):
        c = complement_step(st)
        if c not in params:
            p = params[st].copy()
            p[0] = -p[0]
            p[3] = -p[3]
            params[c] = p
    missing = [a + b for a in BASES for b in BASES if a + b not in params]
    if missing:  # pragma: no cover - packaged tables are complete
        raise ValueError(f"step table {name!r} lacks steps {missing}")
    return StepTable(name, params, fc, cit)


def step_parameters(sequence: str, table: str | StepTable = "olson1998") -> np.ndarray:
    """Intrinsic step parameters of a sequence.

    Parameters
    ----------
    sequence : str
        N >= 2 letters ACGT.
    table : str or StepTable

    Returns
    -------
    (N-1, 6) array
        shift, slide, rise (Angstrom), tilt, roll, twist (deg) of each step.
    """
    seq = validate_sequence(sequence)
    if len(seq) < 2:
        raise ValueError(f"sequence must have at least 2 bp (one step), got {len(seq)}")
    tab = step_table(table) if isinstance(table, str) else table
    return np.array([tab.params[seq[i:i + 2]] for i in range(len(seq) - 1)])


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over ``window`` steps (odd, >= 1); the ends use the nearest full value.

    A window of one helical turn removes the local roll/tilt pattern and keeps only its mean; it does not follow
    the helical phase, so it is a smoothing of local strains, not an estimate of macroscopic curvature.
    """
    w = integer("smoothing_bp", window, 1)
    if w % 2 == 0:
        raise ValueError(f"smoothing_bp must be odd (a centred window), got {w}")
    v = np.asarray(values, float)
    return v.copy() if w == 1 else uniform_filter1d(v, size=w, axis=0, mode="nearest")


@dataclass
class IntrinsicShape:
    """Intrinsic strains of a sequence on the rod, one value per base-pair step.

    Attributes
    ----------
    sequence : str
    s_nm : (N-1,) arclength of the step midpoints, nm (pair k sits at s = k h)
    step_nm : float, step length h used
    kappa1, kappa2, omega : (N-1,) arrays, rad/nm (body components on d1, d2, d3)
    table : str
    """

    sequence: str
    s_nm: np.ndarray
    step_nm: float
    kappa1: np.ndarray
    kappa2: np.ndarray
    omega: np.ndarray
    table: str

    def at(self, s_nm: np.ndarray | float) -> np.ndarray:
        """Strains (kappa1, kappa2, omega) in rad/nm at arclengths ``s_nm``: piecewise constant over each step.

        Returns an array of shape (..., 3); s outside [0, (N-1) h] takes the end steps' values.
        """
        s = np.asarray(s_nm, float)
        i = np.clip(np.floor(s / self.step_nm).astype(int), 0, len(self.kappa1) - 1)
        return np.stack([self.kappa1[i], self.kappa2[i], self.omega[i]], axis=-1)

    def as_dict(self) -> dict[str, object]:
        return {"sequence": self.sequence, "table": self.table, "step_nm": self.step_nm, "s_nm": self.s_nm,
                "kappa1_per_nm": self.kappa1, "kappa2_per_nm": self.kappa2, "omega_per_nm": self.omega}


def _step_rotations(params: np.ndarray) -> np.ndarray:
    return np.array([step_transform(np.r_[0.0, 0.0, 0.0, p[3:]])[0] for p in params])


def intrinsic_shape(sequence: str, table: str | StepTable = "olson1998", step_nm: float = DNA_RISE_NM,
                    smoothing_bp: int = 1, method: str = "exact") -> IntrinsicShape:
    """kappa1_0(s), kappa2_0(s), omega_0(s) of a sequence (see the module notes for the frame convention).

    Parameters
    ----------
    sequence : str
        Strand-I sequence 5'->3', N >= 2.
    table : str or StepTable
        Step table (default Olson et al. 1998).
    step_nm : float
        Arclength per step h, nm (default the B-DNA rise used by the rod, 0.34 nm; the table rise is not used
        because the rod is inextensible with a uniform rise).
    smoothing_bp : int
        Odd moving-average window in steps applied to the strains (1 = none).
    method : {'exact', 'linear'}
        ``'exact'``: strain whose rotation over h equals the step rotation (matrix logarithm);
        ``'linear'``: (tilt, roll, twist) / h.

    Returns
    -------
    IntrinsicShape
    """
    seq = validate_sequence(sequence)
    h = positive("step_nm", step_nm, "nm")
    choice("method", method, ["exact", "linear"])
    p = step_parameters(seq, table)
    if method == "linear":
        k = np.radians(p[:, 3:6]) / h
    else:
        k = np.array([rotation_vector(T) for T in _step_rotations(p)]) / h
    k = smooth(k, smoothing_bp)
    name = table if isinstance(table, str) else table.name
    return IntrinsicShape(seq, h * (np.arange(len(p)) + 0.5), h, k[:, 0], k[:, 1], k[:, 2], name)


@dataclass
class StiffnessProfile:
    """Sequence-dependent rigidities per step, kT nm (A / kT is a persistence length in nm)."""

    sequence: str
    s_nm: np.ndarray
    A1: np.ndarray
    A2: np.ndarray
    C: np.ndarray
    method: str

    def as_dict(self) -> dict[str, object]:
        return {"sequence": self.sequence, "method": self.method, "s_nm": self.s_nm,
                "A1_kT_nm": self.A1, "A2_kT_nm": self.A2, "C_kT_nm": self.C}


def stiffness_profile(sequence: str, table: str | StepTable = "olson1998", step_nm: float = DNA_RISE_NM,
                      method: str = "diagonal", smoothing_bp: int = 1) -> StiffnessProfile:
    """A1(s) (tilt), A2(s) (roll), C(s) (twist) from the angular block of the step force constants.

    Parameters
    ----------
    sequence : str
    table : str or StepTable
        Must carry force constants (``'olson1998'``).
    step_nm : float
        Step length h, nm.
    method : {'diagonal', 'marginal'}
        Diagonal of the angular block, or of the angular block after integrating out the translations
        (Schur complement F_aa - F_at F_tt^-1 F_ta).
    smoothing_bp : int
        Odd moving-average window (steps).

    Returns
    -------
    StiffnessProfile
        Rigidities in kT nm: A = f (180/pi)^2 h.
    """
    seq = validate_sequence(sequence)
    if len(seq) < 2:
        raise ValueError(f"sequence must have at least 2 bp (one step), got {len(seq)}")
    h = positive("step_nm", step_nm, "nm")
    choice("method", method, ["diagonal", "marginal"])
    tab = step_table(table) if isinstance(table, str) else table
    if not tab.force_constants:
        raise ValueError(f"step table {tab.name!r} has no force constants; use table='olson1998'")
    vals = []
    for i in range(len(seq) - 1):
        F = tab.force_constants[seq[i:i + 2]]
        Faa = F[3:, 3:]
        if method == "marginal":
            Faa = Faa - F[3:, :3] @ np.linalg.solve(F[:3, :3], F[:3, 3:])
        vals.append(np.diag(Faa))
    a = smooth(np.array(vals) * (180.0 / math.pi) ** 2 * h, smoothing_bp)
    return StiffnessProfile(seq, h * (np.arange(len(seq) - 1) + 0.5), a[:, 0], a[:, 1], a[:, 2], method)


def wedge_bend_per_period_deg(params: np.ndarray) -> float:
    """First-order (wedge-model) bend of one sequence period: |sum_j (roll_j - i tilt_j) exp(i Phi_j)|, degrees.

    ``Phi_j`` is the accumulated twist up to the middle of step j. Roll (about y) and tilt (about x) of step j are
    rotated into the frame of the first pair with the twist removed; their vector sum is the rotation of the helix
    axis over the period (Ulanovsky & Trifonov; Bolshoy et al. 1991).

    Parameters
    ----------
    params : (P, 6) array
        Step parameters of one period (deg for the angles).
    """
    p = np.asarray(params, float)
    tw = np.radians(p[:, 5])
    phi = np.cumsum(tw) - 0.5 * tw
    z = np.sum((np.radians(p[:, 4]) - 1j * np.radians(p[:, 3])) * np.exp(1j * phi))
    return math.degrees(abs(z))


def curvature_per_turn(repeat: str, n_repeats: int = 20, table: str | StepTable = "bolshoy_trifonov_1991",
                       step_nm: float = DNA_RISE_NM) -> dict[str, float]:
    """Macroscopic curvature of a phased repeat such as (A6N4)n, from the 3D frames and from the wedge model.

    The 3D value builds base-pair frames of ``repeat * n_repeats`` from the table's tilt, roll, twist with a uniform
    rise ``step_nm`` (the rod's intrinsic shape) and measures the angle between successive coarse tangents
    o_{k+P} - o_k (P = len(repeat)), averaged over the interior; by the screw symmetry of a periodic chain this
    angle is the same for every period. The wedge value is :func:`wedge_bend_per_period_deg` over one period
    (with the step that joins two repeats).

    Parameters
    ----------
    repeat : str
        One period of the sequence, P >= 2 bp.
    n_repeats : int
        Number of periods built (>= 4).
    table : str or StepTable
        Step table (default: the Bolshoy et al. 1991 wedge model).
    step_nm : float
        Rise per step, nm.

    Returns
    -------
    dict
        ``bend_per_period_deg`` and ``wedge_bend_per_period_deg`` (degrees per P bp), ``curvature_per_nm``
        and ``wedge_curvature_per_nm`` (rad/nm), ``bp_per_turn`` (360 / mean twist),
        ``bend_per_turn_deg`` and ``wedge_bend_per_turn_deg`` (degrees per helical turn),
        ``radius_of_curvature_nm``.
    """
    rep = validate_sequence(repeat, "repeat")
    P = len(rep)
    if P < 2:
        raise ValueError(f"repeat must have at least 2 bp, got {P}")
    n = integer("n_repeats", n_repeats, 4)
    h = positive("step_nm", step_nm, "nm")
    tab = step_table(table) if isinstance(table, str) else table
    seq = rep * n
    p = step_parameters(seq, tab)
    p[:, 0:2] = 0.0
    p[:, 2] = h / ANGSTROM_NM
    _, o = frames_from_step_parameters(p)
    T = o[P:] - o[:-P]
    T /= np.linalg.norm(T, axis=1)[:, None]
    c = np.clip(np.sum(T[:-P] * T[P:], axis=1), -1.0, 1.0)
    ang = np.degrees(np.arccos(c))
    mid = ang[P:-P] if len(ang) > 2 * P else ang
    bend = float(np.mean(mid))
    period = step_parameters(rep + rep[0], tab)
    wedge = wedge_bend_per_period_deg(period)
    mean_twist = float(np.mean(period[:, 5]))
    bp_turn = 360.0 / mean_twist
    curv = math.radians(bend) / (P * h)
    wcurv = math.radians(wedge) / (P * h)
    return {"repeat": rep, "table": tab.name, "period_bp": P, "bend_per_period_deg": bend,
            "wedge_bend_per_period_deg": wedge, "curvature_per_nm": curv, "wedge_curvature_per_nm": wcurv,
            "bp_per_turn": bp_turn, "bend_per_turn_deg": math.degrees(curv * bp_turn * h),
            "wedge_bend_per_turn_deg": math.degrees(wcurv * bp_turn * h),
            "radius_of_curvature_nm": 1.0 / curv if curv > 0 else math.inf}
