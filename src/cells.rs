//! One cell list for the neighbour searches of the kernels (point charges, split-chain pair counts, pivot
//! excluded volume).
//!
//! Points are binned into a dense grid of cubic cells of side >= the search radius over their bounding box,
//! stored cell by cell (counting sort), each cell in the points' own order. A query visits the 27 cells
//! around a point in a fixed order (x, then y, then z), so every caller that sums over neighbours gets the
//! same result at any thread count. A query point outside the box sees only the cells its search sphere can
//! reach, and none when it is more than one cell side outside.
//!
//! A cutoff tiny against the extent (lambda_D -> 0 in a continuation) would ask for ~1e9 cells: the side
//! grows until there are at most max(4096, 8 n) of them (a larger side is still correct, with more
//! candidates to reject).

pub struct CellList {
    h: f64,
    lo: [f64; 3],
    dims: [usize; 3],
    start: Vec<usize>,
    items: Vec<usize>,
    fill: Vec<usize>,
}

impl Default for CellList {
    fn default() -> Self {
        CellList { h: 1.0, lo: [0.0; 3], dims: [1; 3], start: vec![0, 0], items: Vec::new(), fill: Vec::new() }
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
        let ncell = dims[0] * dims[1] * dims[2];
        self.start.clear();
        self.start.resize(ncell + 1, 0);
        self.items.clear();
        self.items.resize(x.len(), 0);
        for p in x {
            let c = self.cell(p);
            self.start[c + 1] += 1;
        }
        for i in 0..ncell {
            self.start[i + 1] += self.start[i];
        }
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..ncell]);
        for (i, p) in x.iter().enumerate() {
            let c = self.cell(p);
            self.items[self.fill[c]] = i;
            self.fill[c] += 1;
        }
    }

    /// Side of the cells (>= the radius asked for).
    #[cfg(test)]
    pub fn side(&self) -> f64 {
        self.h
    }

    /// Number of cells.
    #[cfg(test)]
    pub fn cells(&self) -> usize {
        self.start.len() - 1
    }

    #[inline]
    fn cell(&self, p: &[f64; 3]) -> usize {
        let mut c = [0usize; 3];
        for k in 0..3 {
            c[k] = (((p[k] - self.lo[k]) / self.h).floor() as i64).clamp(0, self.dims[k] as i64 - 1) as usize;
        }
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    /// Calls f(i) for every point i in the cells around p (each candidate once, in a fixed order): every
    /// point closer to p than the radius is among them.
    #[inline]
    pub fn around(&self, p: &[f64; 3], mut f: impl FnMut(usize)) {
        self.around_slots(p, |k| f(self.items[k]));
    }

    /// The points in cell order: slot k of `around_slots` holds point `order()[k]`. A copy of the points
    /// permuted into this order makes the scans of `around_slots` contiguous in memory.
    pub fn order(&self) -> &[usize] {
        &self.items
    }

    /// As `around`, with the slots (positions in `order()`) of the candidates.
    #[inline]
    pub fn around_slots(&self, p: &[f64; 3], mut f: impl FnMut(usize)) {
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
                    let cell = (x * self.dims[1] + y) * self.dims[2] + z;
                    (self.start[cell]..self.start[cell + 1]).for_each(&mut f);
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
    fn tiny_radius_keeps_the_grid_small() {
        let mut rng = crate::rng::Stream::new(2, 0, 0);
        let x: Vec<[f64; 3]> = (0..200).map(|_| [rng.uniform() * 20.0, rng.uniform() * 20.0, rng.uniform() * 20.0]).collect();
        let cl = CellList::new(&x, 2e-8);
        assert!(cl.cells() <= 4096 && cl.side() >= 2e-8);
    }
}
