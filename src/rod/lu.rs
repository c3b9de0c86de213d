//! LU of the almost-block-diagonal collocation Newton matrix (band-LU pivoting without band storage).

use super::{Mat, NS};

// --- LU of the almost-block-diagonal Newton matrix ------------------------------------------------------
//
// Row order [bc(0) (7) | interval 0 (13) | ... | interval M-2 (13) | bc(L) (6)], unknowns node-major. Gaussian
// elimination with partial pivoting by columns: when the columns of node k are eliminated, the only rows with
// entries there are the 7 rows left over from node k-1 (which reach no further than node k) and the 13 rows
// of interval k (nodes k and k+1). So each step is a dense 20 x 26 elimination of 13 columns, and the search
// covers every structurally non-zero row, which is the pivoting of a band LU (LAPACK gbtrf) at about half
// its arithmetic and without the band storage.

pub(super) const NB: usize = 7; // rows of bc(0): rows carried from one node to the next
const NR: usize = NB + NS; // rows active at one elimination step
const NC: usize = 2 * NS;

#[derive(Debug, PartialEq)]
pub struct Singular {
    pub column: usize,
}

// Blocks are stored by columns (w[column][row]) so that the eliminations and both triangular solves run
// down contiguous columns.
#[derive(Clone)]
struct Step {
    // after elimination: rows 0..13 are U rows (columns of this node and of the next), rows 13..20 the
    // carried rows (next node's columns); below the diagonal, the multipliers
    w: [[f64; NR]; NC],
    piv: [u8; NS],
}

#[derive(Clone)]
pub struct AbdLu {
    steps: Vec<Step>,
    last: [[f64; NS]; NS],
    last_piv: [u8; NS],
}

/// Partial-pivoting elimination of the first `NS` columns of the rows 0..R of the column-stored block `w`.
/// Row swaps exchange only the not yet eliminated columns, so a multiplier stays with the position at which
/// it was used and the forward solve interleaves swaps and updates in the same order.
fn eliminate<const R: usize>(w: &mut [[f64; R]], piv: &mut [u8; NS], col0: usize) -> Result<(), Singular> {
    for c in 0..NS {
        let mut p = c;
        let mut best = w[c][c].abs();
        for r in c + 1..R {
            let v = w[c][r].abs();
            if v > best {
                best = v;
                p = r;
            }
        }
        if best == 0.0 || best.is_nan() {
            return Err(Singular { column: col0 + c });
        }
        piv[c] = p as u8;
        if p != c {
            for col in w[c..].iter_mut() {
                col.swap(c, p);
            }
        }
        let (left, right) = w.split_at_mut(c + 1);
        let lc = &mut left[c];
        let inv = 1.0 / lc[c];
        lc[c + 1..].iter_mut().for_each(|v| *v *= inv);
        let lc = &*lc;
        for col in right.iter_mut() {
            let u = col[c];
            if u != 0.0 {
                for (v, l) in col[c + 1..].iter_mut().zip(&lc[c + 1..]) {
                    *v -= u * l;
                }
            }
        }
    }
    Ok(())
}

impl AbdLu {
    /// Factorise from the boundary blocks (bc(0) on node 0, bc(L) on the last node) and the interval blocks
    /// (row-major, as built by `interval_blocks`).
    #[cfg(test)]
    pub fn factor(ba: &[[f64; NS]; NB], a: &[Mat], b: &[Mat], bb: &[[f64; NS]; NS - NB]) -> Result<AbdLu, Singular> {
        AbdLu::factor_with(ba, bb, a.len(), |k| (a[k], b[k]))
    }

    /// `factor` with the interval blocks (A_k, B_k) supplied in order k = 0..nint by `blocks`.
    pub fn factor_with<F: FnMut(usize) -> (Mat, Mat)>(ba: &[[f64; NS]; NB], bb: &[[f64; NS]; NS - NB], nint: usize,
                                                     mut blocks: F) -> Result<AbdLu, Singular> {
        let mut carried = [[0.0; NB]; NS]; // columns of the carried rows
        for r in 0..NB {
            for c in 0..NS {
                carried[c][r] = ba[r][c];
            }
        }
        let mut steps = Vec::with_capacity(nint);
        for k in 0..nint {
            let (ak, bk) = blocks(k);
            let mut w = [[0.0; NR]; NC];
            for c in 0..NS {
                w[c][..NB].copy_from_slice(&carried[c]);
                for r in 0..NS {
                    w[c][NB + r] = ak[r][c];
                    w[NS + c][NB + r] = bk[r][c];
                }
            }
            let mut piv = [0u8; NS];
            eliminate(&mut w, &mut piv, NS * k)?;
            for c in 0..NS {
                carried[c].copy_from_slice(&w[NS + c][NS..]);
            }
            steps.push(Step { w, piv });
        }
        let mut last = [[0.0; NS]; NS];
        for c in 0..NS {
            last[c][..NB].copy_from_slice(&carried[c]);
            for r in 0..NS - NB {
                last[c][NB + r] = bb[r][c];
            }
        }
        let mut last_piv = [0u8; NS];
        eliminate(&mut last, &mut last_piv, NS * nint)?;
        Ok(AbdLu { steps, last, last_piv })
    }

    pub fn size(&self) -> usize {
        NS * (self.steps.len() + 1)
    }

    /// Solve J x = b for `nrhs` right-hand sides stored row-major (b[row * nrhs + j]); overwrites b with x
    /// (unknowns node-major).
    pub fn solve_in_place(&self, b: &mut [f64], nrhs: usize) {
        let k = nrhs;
        let n = self.size();
        assert_eq!(b.len(), n * k);
        if k == 0 {
            return;
        }
        if k == 1 {
            return self.solve_one(b);
        }
        let mut work = vec![0.0f64; NR * k];
        work[..NB * k].copy_from_slice(&b[..NB * k]);
        // forward: b's rows 7 + 13 i .. are read before the pivot rows of node i are written to 13 i ..
        for (i, st) in self.steps.iter().enumerate() {
            let src = (NB + NS * i) * k;
            work[NB * k..].copy_from_slice(&b[src..src + NS * k]);
            forward_many(&st.w[..NS], &st.piv, &mut work, k);
            b[NS * i * k..NS * (i + 1) * k].copy_from_slice(&work[..NS * k]);
            work.copy_within(NS * k..NR * k, 0);
        }
        let nint = self.steps.len();
        work[NB * k..NS * k].copy_from_slice(&b[(n - (NS - NB)) * k..]);
        let t = &mut work[..NS * k];
        forward_many(&self.last[..], &self.last_piv, t, k);
        backward_many(&self.last[..], t, k);
        b[NS * nint * k..].copy_from_slice(t);
        for i in (0..nint).rev() {
            let (head, tail) = b.split_at_mut(NS * (i + 1) * k);
            let xi = &mut head[NS * i * k..];
            let xn = &tail[..NS * k];
            let w = &self.steps[i].w;
            for j in 0..NS {
                let xj = &xn[j * k..(j + 1) * k];
                for r in 0..NS {
                    let u = w[NS + j][r];
                    if u != 0.0 {
                        axpy(&mut xi[r * k..(r + 1) * k], -u, xj);
                    }
                }
            }
            backward_many(&w[..NS], xi, k);
        }
    }

    /// `solve_in_place` for one right-hand side (Newton's case), on fixed-size arrays.
    fn solve_one(&self, b: &mut [f64]) {
        let n = self.size();
        let mut work = [0.0f64; NR];
        work[..NB].copy_from_slice(&b[..NB]);
        for (i, st) in self.steps.iter().enumerate() {
            let src = NB + NS * i;
            work[NB..].copy_from_slice(&b[src..src + NS]);
            forward_one(&st.w[..NS], &st.piv, &mut work);
            b[NS * i..NS * (i + 1)].copy_from_slice(&work[..NS]);
            work.copy_within(NS..NR, 0);
        }
        let nint = self.steps.len();
        let mut next = [0.0f64; NS];
        next[..NB].copy_from_slice(&work[..NB]);
        next[NB..].copy_from_slice(&b[n - (NS - NB)..]);
        forward_one(&self.last[..], &self.last_piv, &mut next);
        backward_one(&self.last[..], &mut next);
        b[NS * nint..].copy_from_slice(&next);
        for i in (0..nint).rev() {
            let w = &self.steps[i].w;
            let mut x = [0.0f64; NS];
            x.copy_from_slice(&b[NS * i..NS * (i + 1)]);
            for (j, &nj) in next.iter().enumerate() {
                if nj != 0.0 {
                    for (v, u) in x.iter_mut().zip(&w[NS + j][..NS]) {
                        *v -= u * nj;
                    }
                }
            }
            backward_one(&w[..NS], &mut x);
            b[NS * i..NS * (i + 1)].copy_from_slice(&x);
            next = x;
        }
    }
}

/// Apply the swaps and multipliers of the eliminated columns `l` (column-stored) to `work`.
fn forward_one<const R: usize>(l: &[[f64; R]], piv: &[u8; NS], work: &mut [f64; R]) {
    for (c, col) in l.iter().enumerate() {
        work.swap(c, piv[c] as usize);
        let pc = work[c];
        if pc != 0.0 {
            for (v, m) in work[c + 1..].iter_mut().zip(&col[c + 1..]) {
                *v -= m * pc;
            }
        }
    }
}

/// Back substitution with the upper triangle of the first NS rows of the column-stored `u`.
fn backward_one<const R: usize, const S: usize>(u: &[[f64; R]], x: &mut [f64; S]) {
    for c in (0..NS).rev() {
        let xc = x[c] / u[c][c];
        x[c] = xc;
        if xc != 0.0 {
            for (v, uc) in x[..c].iter_mut().zip(&u[c][..c]) {
                *v -= uc * xc;
            }
        }
    }
}

#[inline]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

fn forward_many<const R: usize>(l: &[[f64; R]], piv: &[u8; NS], work: &mut [f64], k: usize) {
    let nrows = work.len() / k;
    for (c, col) in l.iter().enumerate() {
        let p = piv[c] as usize;
        if p != c {
            let (a, bpart) = work.split_at_mut(p * k);
            a[c * k..(c + 1) * k].swap_with_slice(&mut bpart[..k]);
        }
        let (top, rest) = work.split_at_mut((c + 1) * k);
        let pc = &top[c * k..];
        for r in c + 1..nrows {
            let m = col[r];
            if m != 0.0 {
                axpy(&mut rest[(r - c - 1) * k..(r - c) * k], -m, pc);
            }
        }
    }
}

fn backward_many<const R: usize>(u: &[[f64; R]], x: &mut [f64], k: usize) {
    for c in (0..NS).rev() {
        let d = 1.0 / u[c][c];
        let (upper, lower) = x.split_at_mut(c * k);
        let xc = &mut lower[..k];
        xc.iter_mut().for_each(|v| *v *= d);
        for r in 0..c {
            let v = u[c][r];
            if v != 0.0 {
                axpy(&mut upper[r * k..(r + 1) * k], -v, xc);
            }
        }
    }
}
