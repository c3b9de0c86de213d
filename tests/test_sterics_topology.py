"""Writhe convergence order of open (chord-closed) curves and the integer linking number of clamped loops (issue 15 s. 4)."""

import numpy as np
import pytest

from dnarod import geometry as G


def _helix(t):
    """An open helical arc (1.6 turns, radius 3 nm, pitch 4 nm) with a bend: a non-planar curve and chord."""
    u = 3.2 * np.pi * np.asarray(t)
    return np.stack([3 * np.cos(u), 3 * np.sin(u) + 0.5 * u**2 / 10, 4 * u / (2 * np.pi)], axis=1)


def _orders(grid):
    w = [G.writhe_turns(_helix(grid(n))) for n in (100, 200, 400, 800)]
    d = np.abs(np.diff(w))
    return np.log2(d[:-1] / d[1:])


def test_uniform_sampling_of_a_chord_closed_curve_is_first_order():
    # the defect the issue reports: successive differences halve (order ~1), so second-order Richardson fails
    p = _orders(lambda n: np.linspace(0, 1, n))
    assert np.all(np.abs(p - 1.0) < 0.25), p


def test_graded_sampling_is_second_order_and_the_extrapolation_converges():
    p = _orders(G.graded_nodes)
    assert np.all(np.abs(p - 2.0) < 0.25), p
    # extrapolated values at n and 4n agree 100x below the raw error at n (3e-4 turns at n = 100 here)
    a = G.writhe_of_curve_turns(_helix, points=100)
    b = G.writhe_of_curve_turns(_helix, points=400)
    raw = G.writhe_turns(_helix(G.graded_nodes(100)))
    assert abs(raw - b) > 1e-4
    assert abs(a - b) < 1e-2 * abs(raw - b)


def test_graded_limit_agrees_with_the_uniform_limit():
    # second algorithm: uniform sampling, first-order leading error, three-level Richardson (orders 1 and 2)
    w = [G.writhe_turns(_helix(np.linspace(0, 1, n))) for n in (400, 800, 1600)]
    r1 = [2 * w[1] - w[0], 2 * w[2] - w[1]]
    uni = (4 * r1[1] - r1[0]) / 3
    assert G.writhe_of_curve_turns(_helix, points=400) == pytest.approx(uni, abs=2e-5)


def test_closure_twist_of_a_straight_rod_and_a_cusp():
    # a planar U-turn: the chord closes a planar ribbon, d1 normal to the plane -> closure twist 0
    qs = G.quat_from_axis_angle([1, 0, 0], 0.0)                   # d3 = +z, d1 = +x
    qe = G.quat_from_axis_angle([1, 0, 0], np.pi)                 # d3 = -z, d1 = +x
    assert G.chord_closure_twist_turns([0, 0, 0], qs, [0, 5, 0], qe) == pytest.approx(0.0, abs=1e-12)
    # end frame turned by 0.3 rad about its tangent: the closure undoes it
    qe2 = G.quat_mul(qe, G.quat_from_axis_angle([0, 0, 1], 0.3))
    assert G.chord_closure_twist_turns([0, 0, 0], qs, [0, 5, 0], qe2) == pytest.approx(-0.3 / (2 * np.pi), abs=1e-12)
    with pytest.raises(ValueError, match="antiparallel"):
        G.minimal_rotation([0, 0, 1], [0, 0, -1])


def _closed_ribbon_link(sol, eps=0.02, n=600):
    """Gauss linking number of the centreline closed by its chord and of the d1-ribbon closed the same way."""
    L = sol.s_nm[-1]
    r, q = sol.at(G.graded_nodes(n) * L)
    d1 = G.frames_from_quaternions(q)[0]
    c = (r[0] - r[-1]) / np.linalg.norm(r[0] - r[-1])
    R1 = G.minimal_rotation(G.frames_from_quaternions(q[-1])[2], c)
    phi = 2 * np.pi * sol.closure_twist_turns()
    cen, rib = list(r), list(r + eps * d1)
    # corner at r(L): rotate d1 by fractions of the minimal rotation (its axis-angle), the point staying put
    v = G.quat_log(G.quat_from_matrix(R1))
    for a in np.linspace(0, 1, 21)[1:]:
        cen.append(r[-1]); rib.append(r[-1] + eps * G.quat_rotate(G.quat_exp(a * v), d1[-1]))
    u = R1 @ d1[-1]
    for a in np.linspace(0, 1, 201)[1:-1]:
        x = r[-1] + a * (r[0] - r[-1])
        cen.append(x); rib.append(x + eps * G.quat_rotate(G.quat_from_axis_angle(c, phi * a), u))
    u2 = G.quat_rotate(G.quat_from_axis_angle(c, phi), u)
    R2 = G.minimal_rotation(c, G.frames_from_quaternions(q[0])[2])
    v2 = G.quat_log(G.quat_from_matrix(R2))
    for a in np.linspace(0, 1, 21)[:-1]:
        cen.append(r[0]); rib.append(r[0] + eps * G.quat_rotate(G.quat_exp(a * v2), u2))
    # the repeated corner points are zero-length segments of the centreline: they carry no Gauss integral
    return G.linking_number(np.array(cen), np.array(rib))


@pytest.fixture(scope="module")
def lac_uo():
    from dnarod.lac import solve_loop

    return {k: solve_loop(k)[0] for k in "UO"}


def test_lac_link_is_integer_and_o_minus_u_is_one(lac_uo):
    U, O = lac_uo["U"], lac_uo["O"]
    for sol in (U, O):
        lk = sol.link_turns()
        assert abs(lk - round(lk)) < 2e-5, lk
        # the same integer from the Gauss linking number of the closed centreline and ribbon polygons
        assert round(_closed_ribbon_link(sol)) == round(lk)
    assert O.link_turns() - U.link_turns() == pytest.approx(1.0, abs=2e-5)
    # the two loops share their clamps, hence the closure
    assert O.closure_twist_turns() == pytest.approx(U.closure_twist_turns(), abs=1e-12)


def test_one_writhe_everywhere(lac_uo, tmp_path):
    from dnarod.lac.report import loop_report
    from dnarod.rod.solution import RodSolution

    O = lac_uo["O"]
    w = O.writhe_turns()
    assert O.writhe_turns(200) == pytest.approx(w, abs=2e-5)
    assert O.writhe_turns(800) == pytest.approx(w, abs=2e-6)
    assert loop_report(O, stability=False)["writhe_turns"] == w
    f = O.save_hdf5(tmp_path / "o.h5")
    import h5py

    with h5py.File(f) as h:
        assert h["solution"].attrs["writhe_turns"] == w
    # a file re-read: the Hermite centreline of the nodes gives the same writhe
    assert RodSolution.load_hdf5(f).writhe_turns() == pytest.approx(w, abs=1e-6)
