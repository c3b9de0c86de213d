//! Bindings of the rod BVP kernels (`crate::rod`): pointwise right-hand side and Jacobian, collocation
//! stages, residual, blocks, defect and the LU of the Newton matrix (`RodLU`). Their Python signatures are
//! used by `dnarod.bvp.collocation` and stay fixed.

use crate::rod;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
            PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rod_rhs, m)?)?;
    m.add_function(wrap_pyfunction!(rod_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(rod_energy_densities, m)?)?;
    m.add_function(wrap_pyfunction!(rod_stages, m)?)?;
    m.add_function(wrap_pyfunction!(rod_residual, m)?)?;
    m.add_function(wrap_pyfunction!(rod_blocks, m)?)?;
    m.add_function(wrap_pyfunction!(rod_factor, m)?)?;
    m.add_function(wrap_pyfunction!(rod_defect, m)?)?;
    m.add_class::<RodLu>()
}

/// States (13, M) -> one array per node; `m` fixes the node count when given.
fn rod_states(a: &PyReadonlyArray2<'_, f64>, name: &str, m: Option<usize>) -> PyResult<Vec<rod::State>> {
    let v = a.as_array();
    if v.nrows() != rod::NS || m.is_some_and(|m| v.ncols() != m) {
        let want = m.map_or("M".to_string(), |m| m.to_string());
        return Err(PyValueError::new_err(format!("{name} must have shape (13, {want}), got {:?}", v.shape())));
    }
    Ok((0..v.ncols()).map(|j| std::array::from_fn(|c| v[[c, j]])).collect())
}

/// Rigidities and intrinsic strains (3, m) each -> one material per point; rigidities must be > 0.
fn rod_materials(b: &PyReadonlyArray2<'_, f64>, u0: &PyReadonlyArray2<'_, f64>, bname: &str, uname: &str, m: usize)
                 -> PyResult<Vec<rod::Material>> {
    let (bv, uv) = (b.as_array(), u0.as_array());
    for (v, name) in [(&bv, bname), (&uv, uname)] {
        if v.shape() != [3, m] {
            return Err(PyValueError::new_err(format!("{name} must have shape (3, {m}), got {:?}", v.shape())));
        }
    }
    if bv.iter().any(|x| !(*x > 0.0 && x.is_finite())) {
        return Err(PyValueError::new_err(format!("{bname} (dimensionless rigidities) must be finite and > 0")));
    }
    Ok((0..m).map(|j| rod::Material { b: std::array::from_fn(|c| bv[[c, j]]), u0: std::array::from_fn(|c| uv[[c, j]]) })
        .collect())
}

/// Nodal states y (13, M) with their materials b, u0 (3, M) each: the inputs of the pointwise rod kernels.
type PointInputs = (Vec<rod::State>, Vec<rod::Material>);

fn rod_point_inputs(y: &PyReadonlyArray2<'_, f64>, b: &PyReadonlyArray2<'_, f64>, u0: &PyReadonlyArray2<'_, f64>)
                    -> PyResult<PointInputs> {
    let ys = rod_states(y, "y", None)?;
    let mats = rod_materials(b, u0, "b", "u0", ys.len())?;
    Ok((ys, mats))
}

fn rod_steps(h: &PyReadonlyArray1<'_, f64>, m: usize) -> PyResult<Vec<f64>> {
    let v = h.as_array();
    if v.len() != m || v.iter().any(|x| !(*x > 0.0 && x.is_finite())) {
        return Err(PyValueError::new_err(format!("h must hold {m} finite positive interval lengths, got {} values", v.len())));
    }
    Ok(v.to_vec())
}

fn rod_load(g: &Option<PyReadonlyArray2<'_, f64>>, m: usize) -> PyResult<Option<Vec<[f64; 3]>>> {
    match g {
        None => Ok(None),
        Some(a) => {
            let v = a.as_array();
            if v.shape() != [3, m] {
                return Err(PyValueError::new_err(format!("g (scaled load) must have shape (3, {m}), got {:?}", v.shape())));
            }
            Ok(Some((0..m).map(|j| std::array::from_fn(|c| v[[c, j]])).collect()))
        }
    }
}

fn states_array<'py>(py: Python<'py>, s: &[rod::State]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = s.len();
    let mut out = vec![0.0f64; rod::NS * m];
    for (j, y) in s.iter().enumerate() {
        for c in 0..rod::NS {
            out[c * m + j] = y[c];
        }
    }
    out.into_pyarray(py).reshape([rod::NS, m])
}

fn mats_array<'py>(py: Python<'py>, s: &[rod::Mat]) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let flat: Vec<f64> = s.iter().flat_map(|a| a.iter().flatten().copied()).collect();
    flat.into_pyarray(py).reshape([s.len(), rod::NS, rod::NS])
}

/// Node and midpoint inputs of the collocation kernels, validated.
struct RodMesh {
    y: Vec<rod::State>,
    nodes: Vec<rod::Material>,
    mids: Vec<rod::Material>,
    h: Vec<f64>,
}

#[allow(clippy::too_many_arguments)]
fn rod_mesh(y: &PyReadonlyArray2<'_, f64>, b_n: &PyReadonlyArray2<'_, f64>, u0_n: &PyReadonlyArray2<'_, f64>,
            b_m: &PyReadonlyArray2<'_, f64>, u0_m: &PyReadonlyArray2<'_, f64>, h: &PyReadonlyArray1<'_, f64>) -> PyResult<RodMesh> {
    let y = rod_states(y, "y", None)?;
    let m = y.len();
    if m < 2 {
        return Err(PyValueError::new_err(format!("y needs at least 2 nodes, got {m}")));
    }
    Ok(RodMesh {
        nodes: rod_materials(b_n, u0_n, "b_n", "u0_n", m)?,
        mids: rod_materials(b_m, u0_m, "b_m", "u0_m", m - 1)?,
        h: rod_steps(h, m - 1)?,
        y,
    })
}

/// Local right-hand side (13, M) of states y (13, M) (no load); the NumPy reference is `rhs_local`.
#[pyfunction]
fn rod_rhs<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>, u0: PyReadonlyArray2<'py, f64>)
                -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let f: Vec<rod::State> = ys.iter().zip(&mats).map(|(s, m)| rod::rhs_point(s, m)).collect();
    states_array(py, &f)
}

/// Analytic Jacobian (M, 13, 13) of the local right-hand side; the NumPy reference is `jacobian_local`.
#[pyfunction]
fn rod_jacobian<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>, u0: PyReadonlyArray2<'py, f64>)
                     -> PyResult<Bound<'py, PyArray3<f64>>> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let j: Vec<rod::Mat> = ys.iter().zip(&mats).map(|(s, m)| rod::jacobian_point(s, m)).collect();
    mats_array(py, &j)
}

/// Bend and twist energy densities (M,) each of states y (13, M); the NumPy reference is
/// `dnarod.rod.energy.energy_densities`.
#[pyfunction]
fn rod_energy_densities<'py>(py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b: PyReadonlyArray2<'py, f64>,
                             u0: PyReadonlyArray2<'py, f64>) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let (ys, mats) = rod_point_inputs(&y, &b, &u0)?;
    let (bend, twist): (Vec<f64>, Vec<f64>) = ys.iter().zip(&mats).map(|(s, m)| rod::energy_densities(s, m)).unzip();
    Ok((bend.into_pyarray(py), twist.into_pyarray(py)))
}

type Stages3<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// Collocation residual (13 M,) in the row order [bc(0) | intervals | bc(L)] with the stages F, Ym, Fm.
/// The end is free without `r1`/`vq1`, else clamped: r(L) = r1 and vq1 q(L) = 0.
#[pyfunction]
#[pyo3(signature = (y, b_n, u0_n, b_m, u0_m, h, r0, q0, r1=None, vq1=None, g=None))]
#[allow(clippy::too_many_arguments)]
fn rod_residual<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>, u0_n: PyReadonlyArray2<'py, f64>,
    b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    r0: PyReadonlyArray1<'py, f64>, q0: PyReadonlyArray1<'py, f64>, r1: Option<PyReadonlyArray1<'py, f64>>,
    vq1: Option<PyReadonlyArray2<'py, f64>>, g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Stages3<'py>)> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let m = mesh.y.len();
    let g = rod_load(&g, m)?;
    let (r0, q0) = (r0.as_array(), q0.as_array());
    if r0.len() != 3 || q0.len() != 4 {
        return Err(PyValueError::new_err("r0 must have 3 and q0 4 components"));
    }
    let end = match (&r1, &vq1) {
        (None, None) => None,
        (Some(r), Some(v)) => {
            let (r, v) = (r.as_array(), v.as_array());
            if r.len() != 3 || v.shape() != [3, 4] {
                return Err(PyValueError::new_err("r1 must have 3 components and vq1 shape (3, 4)"));
            }
            Some((r, v))
        }
        _ => return Err(PyValueError::new_err("r1 and vq1 must be given together (clamped end) or both omitted (free end)")),
    };
    let st = rod::stages(&mesh.y, &mesh.nodes, &mesh.mids, &mesh.h, g.as_deref());
    let n = rod::NS * m;
    let mut res = vec![0.0f64; n];
    let (y0, y1) = (&mesh.y[0], &mesh.y[m - 1]);
    for c in 0..3 {
        res[c] = y0[c] - r0[c];
    }
    for c in 0..4 {
        res[3 + c] = y0[3 + c] - q0[c];
    }
    rod::interval_residual(&mesh.y, &st, &mesh.h, &mut res[7..n - 6]);
    let rb = &mut res[n - 6..];
    match end {
        None => rb.copy_from_slice(&y1[7..13]),
        Some((r, v)) => {
            for c in 0..3 {
                rb[c] = y1[c] - r[c];
                rb[3 + c] = (0..4).map(|k| v[[c, k]] * y1[3 + k]).sum();
            }
        }
    }
    Ok((res.into_pyarray(py), (states_array(py, &st.f)?, states_array(py, &st.ym)?, states_array(py, &st.fm)?)))
}

/// Stages F (13, M), Ym and Fm (13, M-1) of the compressed Hermite-Simpson scheme.
#[pyfunction]
#[pyo3(signature = (y, b_n, u0_n, b_m, u0_m, h, g=None))]
#[allow(clippy::too_many_arguments)]
fn rod_stages<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>, u0_n: PyReadonlyArray2<'py, f64>,
    b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Stages3<'py>> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let g = rod_load(&g, mesh.y.len())?;
    let st = rod::stages(&mesh.y, &mesh.nodes, &mesh.mids, &mesh.h, g.as_deref());
    Ok((states_array(py, &st.f)?, states_array(py, &st.ym)?, states_array(py, &st.fm)?))
}

fn rod_blocks_of(y: &PyReadonlyArray2<'_, f64>, ym: &PyReadonlyArray2<'_, f64>, b_n: &PyReadonlyArray2<'_, f64>,
                 u0_n: &PyReadonlyArray2<'_, f64>, b_m: &PyReadonlyArray2<'_, f64>, u0_m: &PyReadonlyArray2<'_, f64>,
                 h: &PyReadonlyArray1<'_, f64>) -> PyResult<rod::Blocks> {
    let mesh = rod_mesh(y, b_n, u0_n, b_m, u0_m, h)?;
    let ym = rod_states(ym, "ym", Some(mesh.y.len() - 1))?;
    Ok(rod::interval_blocks(&mesh.y, &ym, &mesh.nodes, &mesh.mids, &mesh.h))
}

/// Interval blocks A, B (M-1, 13, 13) and the nodal and midpoint Jacobians J (M, 13, 13), Jm (M-1, 13, 13).
#[pyfunction]
#[pyo3(signature = (y, ym, b_n, u0_n, b_m, u0_m, h))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn rod_blocks<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, ym: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>,
    u0_n: PyReadonlyArray2<'py, f64>, b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>,
    h: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>)> {
    let bl = rod_blocks_of(&y, &ym, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    Ok((mats_array(py, &bl.a)?, mats_array(py, &bl.b)?, mats_array(py, &bl.j)?, mats_array(py, &bl.jm)?))
}

/// LU factorisation of the collocation Newton matrix (see `rod_factor`).
#[pyclass(name = "RodLU", module = "dnarod._core", frozen)]
struct RodLu {
    lu: rod::AbdLu,
}

#[pymethods]
impl RodLu {
    /// Order of the matrix (13 M).
    #[getter]
    fn n(&self) -> usize {
        self.lu.size()
    }

    /// Solution x of J x = b for b of shape (n,) or (n, k); x is node-major like the unknowns.
    fn solve<'py>(&self, py: Python<'py>, b: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.lu.size();
        let v = b.as_array();
        let shape = b.shape().to_vec();
        let k = match shape.as_slice() {
            [r] if *r == n => 1,
            [r, k] if *r == n => *k,
            _ => return Err(PyValueError::new_err(format!("b must have shape ({n},) or ({n}, k), got {shape:?}"))),
        };
        // a contiguous b is one copy; iterating a dynamic-rank view element by element is slow
        let mut buf: Vec<f64> = match b.as_slice() {
            Ok(sl) => sl.to_vec(),
            Err(_) => v.iter().copied().collect(),
        };
        if k == 1 {
            self.lu.solve_in_place(&mut buf, 1);
        } else {
            let lu = &self.lu;
            buf = py.detach(move || {
                lu.solve_in_place(&mut buf, k);
                buf
            });
        }
        if shape.len() == 1 {
            Ok(buf.into_pyarray(py).into_any())
        } else {
            Ok(buf.into_pyarray(py).reshape([n, k])?.into_any())
        }
    }
}

fn bc_block<const R: usize>(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<[[f64; rod::NS]; R]> {
    let v = a.as_array();
    if v.shape() != [R, rod::NS] {
        return Err(PyValueError::new_err(format!("{name} must have shape ({R}, 13), got {:?}", v.shape())));
    }
    Ok(std::array::from_fn(|r| std::array::from_fn(|c| v[[r, c]])))
}

/// Interval blocks and the LU of the Newton matrix [ba; A_i B_i; bb]; returns (RodLU, Jm or None).
/// Raises RuntimeError when a pivot is exactly zero (as LAPACK gbtrf does).
#[pyfunction]
#[pyo3(signature = (y, ym, b_n, u0_n, b_m, u0_m, h, ba, bb, want_jm=false))]
#[allow(clippy::too_many_arguments)]
fn rod_factor<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, ym: PyReadonlyArray2<'py, f64>, b_n: PyReadonlyArray2<'py, f64>,
    u0_n: PyReadonlyArray2<'py, f64>, b_m: PyReadonlyArray2<'py, f64>, u0_m: PyReadonlyArray2<'py, f64>,
    h: PyReadonlyArray1<'py, f64>, ba: PyReadonlyArray2<'py, f64>, bb: PyReadonlyArray2<'py, f64>, want_jm: bool,
) -> PyResult<(RodLu, Option<Bound<'py, PyArray3<f64>>>)> {
    let mesh = rod_mesh(&y, &b_n, &u0_n, &b_m, &u0_m, &h)?;
    let ym = rod_states(&ym, "ym", Some(mesh.y.len() - 1))?;
    let ba: [[f64; rod::NS]; 7] = bc_block(&ba, "ba")?;
    let bb: [[f64; rod::NS]; 6] = bc_block(&bb, "bb")?;
    let (lu, jm) = rod::factor_collocation(&mesh.y, &ym, &mesh.nodes, &mesh.mids, &mesh.h, &ba, &bb, want_jm)
        .map_err(|e| PyRuntimeError::new_err(format!("Factor is exactly singular (column {})", e.column)))?;
    let jm = if want_jm { Some(mats_array(py, &jm)?) } else { None };
    Ok((RodLu { lu }, jm))
}

/// Error estimate per interval (M-1,): h times the max defect of the cubic interpolant at s_i + h/4 and
/// s_i + 3h/4; b_t, u0_t (3, 2 (M-1)) hold the materials there (all s_i + h/4 first).
#[pyfunction]
#[pyo3(signature = (y, f, h, b_t, u0_t, g=None))]
fn rod_defect<'py>(
    py: Python<'py>, y: PyReadonlyArray2<'py, f64>, f: PyReadonlyArray2<'py, f64>, h: PyReadonlyArray1<'py, f64>,
    b_t: PyReadonlyArray2<'py, f64>, u0_t: PyReadonlyArray2<'py, f64>, g: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let ys = rod_states(&y, "y", None)?;
    let m = ys.len();
    if m < 2 {
        return Err(PyValueError::new_err(format!("y needs at least 2 nodes, got {m}")));
    }
    let fs = rod_states(&f, "f", Some(m))?;
    let hs = rod_steps(&h, m - 1)?;
    let at = rod_materials(&b_t, &u0_t, "b_t", "u0_t", 2 * (m - 1))?;
    let g = rod_load(&g, m)?;
    Ok(rod::defect(&ys, &fs, &hs, &at, g.as_deref()).into_pyarray(py))
}
