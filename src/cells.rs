//! One cell list for the neighbour searches of the kernels (point charges, split-chain pair counts, pivot
//! excluded volume).
//!
//! Points are binned into a dense grid of cubic cells of side >= the search radius over their bounding box,
//! each cell a linked list of its points in their own (index) order; building costs O(points) plus clearing
//! the cell heads, cheap enough to rebuild for every pivot move. A query visits the 27 cells around a point
//! in a fixed order (x, then y, then z), so every caller that sums over neighbours gets the same result at
//! any thread count. A query point outside the box sees only the cells its search sphere can reach, and none
//! when it is more than one cell side outside.
//!
//! A cutoff tiny against the extent (lambda_D -> 0 in a continuation) would ask for ~1e9 cells: the side
//! grows until there are at most max(4096, 8 n) of them (a larger side is still correct, with more
//! candidates to reject).

const NONE: usize = usize::MAX;

pub struct CellList {
    h: f64,
    lo: [f64; 3],
    dims: [usize; 3],
    // first point of each cell, its number of points, and the next point of the same cell (NONE ends a list)
    head: Vec<usize>,
    len: Vec<u32>,
    next: Vec<usize>,
    // the points were given cell by cell (`sorted`): a cell is the index range head..head + len
    contiguous: bool,
}

impl Default for CellList {
    fn default() -> Self {
        CellList { h: 1.0, lo: [0.0; 3], dims: [1; 3], head: vec![NONE], len: vec![0], next: Vec::new(), contiguous: false }
    }
}

impl CellList {
    /// Cell list of the points `x` for neighbours closer than `radius` (> 0).
    pub fn new(x: &[[f64; 3]], radius: f64) -> CellList {
        let mut c = CellList::default();
        c.rebuild(x, radius);
        c
    }

    /// Rebin the points `x` for neighbours closer than `radius`, reusing the buffers.
    pub fn rebuild(&mut self, x: &[[f64; 3]], radius: f64) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in x {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if x.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let max_cells = (8 * x.len()).max(4096) as f64;
        let mut h = radius;
        let count = |h: f64| (0..3).map(|k| ((hi[k] - lo[k]) / h).floor() + 1.0).product::<f64>();
        while count(h) > max_cells {
            h *= 1.5;
        }
        let mut dims = [1usize; 3];
        for k in 0..3 {
            dims[k] = ((hi[k] - lo[k]) / h).floor() as usize + 1;
        }
        self.h = h;
        self.lo = lo;
        self.dims = dims;
        self.head.clear();
        self.head.resize(dims[0] * dims[1] * dims[2], NONE);
        self.len.clear();
        self.len.resize(self.head.len(), 0);
        self.next.clear();
        self.next.resize(x.len(), NONE);
        self.contiguous = false;
        // pushing from the last point on leaves every list in index order
        for (i, p) in x.iter().enumerate().rev() {
            let c = self.cell(p);
            self.next[i] = self.head[c];
            self.head[c] = i;
            self.len[c] += 1;
        }
    }

    /// The points `x` permuted cell by cell (each cell in index order) with their cell list, whose scans
    /// then run through contiguous memory: for large point sets queried many times.
    pub fn sorted(x: &[[f64; 3]], radius: f64) -> (CellList, Vec<[f64; 3]>) {
        let xs: Vec<[f64; 3]> = CellList::new(x, radius).order().into_iter().map(|i| x[i]).collect();
        // the same points give the same box, side and cells: every cell is now a run of consecutive indices
        let mut c = CellList::new(&xs, radius);
        c.contiguous = true;
        (c, xs)
    }

    /// Side of the cells (>= the radius asked for).
    #[cfg(test)]
    pub fn side(&self) -> f64 {
        self.h
    }

    /// Number of cells.
    #[cfg(test)]
    pub fn cells(&self) -> usize {
        self.head.len()
    }

    #[inline]
    fn cell(&self, p: &[f64; 3]) -> usize {
        let mut c = [0usize; 3];
        for k in 0..3 {
            c[k] = (((p[k] - self.lo[k]) / self.h).floor() as i64).clamp(0, self.dims[k] as i64 - 1) as usize;
        }
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    /// The points cell by cell.
    pub fn order(&self) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.next.len());
        for &h in &self.head {
            let mut j = h;
            while j != NONE {
                out.push(j);
                j = self.next[j];
            }
        }
        out
    }

    /// Calls f(i) for every point i in the cells around p (each candidate once, in a fixed order): every
    /// point closer to p than the radius is among them.
    #[inline]
    pub fn around(&self, p: &[f64; 3], mut f: impl FnMut(usize)) {
        self.cells_around(p, |cell| {
            let mut j = self.head[cell];
            if self.contiguous {
                if j != NONE {
                    (j..j + self.len[cell] as usize).for_each(&mut f);
                }
                return;
            }
            while j != NONE {
                f(j);
                j = self.next[j];
            }
        });
    }

    /// As `around` for a list from `sorted`, one index range (non-empty) per cell.
    #[inline]
    pub fn around_runs(&self, p: &[f64; 3], mut f: impl FnMut(std::ops::Range<usize>)) {
        assert!(self.contiguous, "around_runs needs a cell list from CellList::sorted");
        self.cells_around(p, |cell| {
            let j = self.head[cell];
            if j != NONE {
                f(j..j + self.len[cell] as usize);
            }
        });
    }

    /// The cells around p in the fixed order (x, then y, then z).
    #[inline]
    fn cells_around(&self, p: &[f64; 3], mut f: impl FnMut(usize)) {
        let mut c = [0i64; 3];
        for k in 0..3 {
            c[k] = ((p[k] - self.lo[k]) / self.h).floor() as i64;
            // more than one cell outside the box: nothing within reach
            if c[k] < -1 || c[k] > self.dims[k] as i64 {
                return;
            }
        }
        let range = |k: usize| (c[k] - 1).max(0) as usize..=((c[k] + 1).min(self.dims[k] as i64 - 1)) as usize;
        for x in range(0) {
            for y in range(1) {
                for z in range(2) {
                    f((x * self.dims[1] + y) * self.dims[2] + z);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_neighbour_once_in_index_order_per_cell() {
        let mut rng = crate::rng::Stream::new(8, 0, 0);
        let x: Vec<[f64; 3]> = (0..400).map(|_| [rng.uniform() * 30.0, rng.uniform() * 20.0, rng.uniform() * 10.0]).collect();
        let r = 2.5;
        let cl = CellList::new(&x, r);
        let mut order = cl.order();
        order.sort_unstable();
        assert_eq!(order, (0..x.len()).collect::<Vec<_>>());
        // queries inside, just outside and far outside the box
        let queries = [[15.0, 10.0, 5.0], [-1.0, 3.0, 2.0], [31.0, 21.0, 11.0], [-40.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        for q in queries {
            let mut seen = Vec::new();
            cl.around(&q, |j| seen.push(j));
            let mut uniq = seen.clone();
            uniq.sort_unstable();
            uniq.dedup();
            assert_eq!(uniq.len(), seen.len());
            let d2 = |p: &[f64; 3]| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>();
            let mut near: Vec<usize> = (0..x.len()).filter(|&j| d2(&x[j]) < r * r).collect();
            let mut found: Vec<usize> = seen.into_iter().filter(|&j| d2(&x[j]) < r * r).collect();
            near.sort_unstable();
            found.sort_unstable();
            assert_eq!(near, found);
        }
    }

    #[test]
    fn sorted_points_give_the_same_neighbours() {
        let mut rng = crate::rng::Stream::new(3, 0, 0);
        let x: Vec<[f64; 3]> = (0..300).map(|_| [rng.uniform() * 20.0, rng.uniform() * 20.0, rng.uniform() * 20.0]).collect();
        let (cs, xs) = CellList::sorted(&x, 3.0);
        let cl = CellList::new(&x, 3.0);
        for q in [[10.0, 10.0, 10.0], [0.0, 19.0, 3.0], [-2.0, 5.0, 5.0]] {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            cl.around(&q, |j| a.push(x[j]));
            cs.around(&q, |j| b.push(xs[j]));
            assert_eq!(a, b);
        }
    }

    #[test]
    fn tiny_radius_keeps_the_grid_small() {
        let mut rng = crate::rng::Stream::new(2, 0, 0);
        let x: Vec<[f64; 3]> = (0..200).map(|_| [rng.uniform() * 20.0, rng.uniform() * 20.0, rng.uniform() * 20.0]).collect();
        let cl = CellList::new(&x, 2e-8);
        assert!(cl.cells() <= 4096 && cl.side() >= 2e-8);
    }
}
