//! The joint-space mass matrix of a tree, stored and factorised with its branch-induced
//! sparsity.
//!
//! In a kinematic tree whose coordinates are numbered parents first, M[i][j] is zero
//! unless one of DoF i and DoF j is an ancestor of the other, and the factorisation
//! M = Lᵀ D L (L unit lower triangular) has no fill-in: L has the same pattern
//! (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 6). So each row keeps only its
//! ancestors' entries, packed: factorising costs Σ depth² instead of n³/6, and a solve
//! Σ depth instead of n². For the 24-DoF Bioloid that is about a fifth of the dense work.
//!
//! Each DoF's ancestors are its "path", root first; a row's entries are stored in the
//! same order, so the path of the `p`-th DoF on a path is that path's first `p` entries.

use crate::error::ConfigError;

/// A symmetric positive definite matrix with a tree's sparsity, and then its LᵀDL factor.
#[derive(Debug, Clone, Default)]
pub(super) struct TreeMatrix {
    /// Start of each DoF's path in `anc` and `lower` (n + 1 entries).
    start: Vec<usize>,
    /// Every DoF's ancestors, root first, one path after the other.
    anc: Vec<usize>,
    /// Off-diagonal entries M[k][anc], then L's, parallel to `anc`.
    lower: Vec<f64>,
    /// The diagonal of M, then D.
    diag: Vec<f64>,
    /// D⁻¹, once factorised: every solve divides by D, and a product is cheaper.
    inv_d: Vec<f64>,
}

impl TreeMatrix {
    /// The matrix of a tree whose DoF k has parent `parent[k]` (`None` for a root);
    /// parents must come before children.
    pub(super) fn new(parent: &[Option<usize>]) -> Result<Self, ConfigError> {
        let n = parent.len();
        let mut start = Vec::with_capacity(n + 1);
        let mut anc: Vec<usize> = Vec::new();
        for (k, &p) in parent.iter().enumerate() {
            start.push(anc.len());
            if let Some(p) = p {
                if p >= k {
                    return Err(ConfigError::new("model", format!("DoF {k}'s parent {p} must come before it")));
                }
                // start has k + 1 entries here, so p + 1 <= k is in it.
                anc.extend_from_within(start[p]..start[p + 1]);
                anc.push(p);
            }
        }
        start.push(anc.len());
        let lower = vec![0.0; anc.len()];
        Ok(Self { start, anc, lower, diag: vec![0.0; n], inv_d: vec![0.0; n] })
    }

    /// Number of DoF.
    pub(super) fn len(&self) -> usize {
        self.diag.len()
    }

    /// DoF k's ancestors, root first.
    #[cfg(test)]
    pub(super) fn path(&self, k: usize) -> &[usize] {
        &self.anc[self.start[k]..self.start[k + 1]]
    }

    /// Row k's entries M[k][path(k)[..]] (mutable) and M[k][k].
    pub(super) fn row_mut(&mut self, k: usize) -> (&mut [f64], &mut f64) {
        (&mut self.lower[self.start[k]..self.start[k + 1]], &mut self.diag[k])
    }

    /// Row k's path, its entries M[k][path] (mutable) and M[k][k]: for filling the row
    /// while reading which DoF each entry is.
    pub(super) fn row_with_path_mut(&mut self, k: usize) -> (&[usize], &mut [f64], &mut f64) {
        let (s, e) = (self.start[k], self.start[k + 1]);
        (&self.anc[s..e], &mut self.lower[s..e], &mut self.diag[k])
    }

    /// Factorises in place into L and D, leaves first. False when the matrix is not
    /// positive definite (only a non-finite state gets there).
    pub(super) fn factor(&mut self) -> bool {
        for k in (0..self.len()).rev() {
            let d = self.diag[k];
            // NaN fails this test too, as it must.
            if d.is_nan() || d <= 0.0 {
                return false;
            }
            let (s, e) = (self.start[k], self.start[k + 1]);
            // Rows are stored in DoF order, so every ancestor's row lies before row k's.
            let (before, row_k) = self.lower.split_at_mut(s);
            let row_k = &mut row_k[..e - s];
            for p in (0..e - s).rev() {
                let i = self.anc[s + p];
                let mik = row_k[p];
                let a = mik / d;
                self.diag[i] -= a * mik;
                // Row i's path is row k's first p ancestors.
                let si = self.start[i];
                for (x, &y) in before[si..si + p].iter_mut().zip(&row_k[..p]) {
                    *x -= a * y;
                }
                row_k[p] = a;
            }
            self.inv_d[k] = 1.0 / d;
        }
        true
    }

    /// Solves Lᵀ y = b in place (b becomes y).
    pub(super) fn solve_lt(&self, b: &mut [f64]) {
        for i in (0..self.len()).rev() {
            let bi = b[i];
            if bi != 0.0 {
                let s = self.start[i];
                for (&j, &l) in self.anc[s..self.start[i + 1]].iter().zip(&self.lower[s..]) {
                    b[j] -= l * bi;
                }
            }
        }
    }

    /// Solves D L x = y in place (y becomes x): what follows [`Self::solve_lt`].
    pub(super) fn solve_dl(&self, b: &mut [f64]) {
        for i in 0..self.len() {
            let s = self.start[i];
            let mut x = b[i] * self.inv_d[i];
            for (&j, &l) in self.anc[s..self.start[i + 1]].iter().zip(&self.lower[s..]) {
                x -= l * b[j];
            }
            b[i] = x;
        }
    }

    /// Solves M x = b in place with the factor.
    pub(super) fn solve(&self, b: &mut [f64]) {
        self.solve_lt(b);
        self.solve_dl(b);
    }

    /// Solves Lᵀ y = b for a b that is zero off `cols`, a DoF's path followed by that DoF
    /// (as a body's columns are): y is zero there too, so only `cols` are touched. `b` is
    /// indexed like `cols` and becomes y; its entries may be vectors, one right-hand side
    /// per component (a contact point's three rows in one pass).
    pub(super) fn solve_lt_on_path<T>(&self, cols: &[usize], b: &mut [T])
    where
        T: Copy + std::ops::Mul<f64, Output = T> + std::ops::SubAssign,
    {
        for p in (0..cols.len()).rev() {
            let bp = b[p];
            let s = self.start[cols[p]];
            for (bq, &l) in b[..p].iter_mut().zip(&self.lower[s..s + p]) {
                *bq -= bp * l;
            }
        }
    }

    /// D⁻¹'s entry for DoF k (after [`Self::factor`]).
    pub(super) fn inv_d(&self, k: usize) -> f64 {
        self.inv_d[k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A random tree of `n` DoF (a chain of 6, then branches) and a random SPD matrix
    /// with its sparsity: Jᵀ J summed over "bodies" that each touch a path.
    fn random(n: usize, seed: u64) -> (Vec<Option<usize>>, Vec<f64>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let parent: Vec<Option<usize>> = (0..n).map(|k| if k == 0 { None } else if k < 6 { Some(k - 1) } else { Some(rng.random_range(0..k)) }).collect();
        let mut dense = vec![0.0; n * n];
        for k in 0..n {
            // The path of k and k itself.
            let mut path = vec![k];
            while let Some(p) = parent[*path.last().unwrap()] {
                path.push(p);
            }
            for _ in 0..3 {
                let v: Vec<f64> = path.iter().map(|_| rng.random_range(-1.0..1.0)).collect();
                for (a, &i) in path.iter().enumerate() {
                    for (b, &j) in path.iter().enumerate() {
                        dense[i * n + j] += v[a] * v[b];
                    }
                }
            }
            dense[k * n + k] += 0.1;
        }
        (parent, dense)
    }

    fn packed(parent: &[Option<usize>], dense: &[f64]) -> TreeMatrix {
        let n = parent.len();
        let mut m = TreeMatrix::new(parent).unwrap();
        for k in 0..n {
            let path = m.path(k).to_vec();
            let (lo, d) = m.row_mut(k);
            for (x, &j) in lo.iter_mut().zip(&path) {
                *x = dense[k * n + j];
            }
            *d = dense[k * n + k];
        }
        m
    }

    #[test]
    fn entries_off_the_ancestor_pattern_are_zero_in_the_test_matrix() {
        // The premise of the packing: non-ancestor pairs carry nothing.
        let (parent, dense) = random(24, 3);
        let m = TreeMatrix::new(&parent).unwrap();
        let n = parent.len();
        for i in 0..n {
            for j in 0..i {
                if !m.path(i).contains(&j) {
                    assert_eq!(dense[i * n + j], 0.0, "M[{i}][{j}]");
                }
            }
        }
    }

    #[test]
    fn the_packed_solve_matches_the_dense_matrix() {
        for seed in 0..20 {
            let (parent, dense) = random(24, seed);
            let n = parent.len();
            let mut m = packed(&parent, &dense);
            assert!(m.factor());
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let mut x = b.clone();
            m.solve(&mut x);
            for i in 0..n {
                let mx: f64 = (0..n).map(|j| dense[i * n + j] * x[j]).sum();
                assert!((mx - b[i]).abs() < 1e-9, "seed {seed}, row {i}: {mx} against {}", b[i]);
            }
        }
    }

    #[test]
    fn the_path_solve_is_the_full_solve_restricted_to_the_path() {
        let (parent, dense) = random(24, 7);
        let n = parent.len();
        let mut m = packed(&parent, &dense);
        assert!(m.factor());
        let k = 23;
        let mut cols = m.path(k).to_vec();
        cols.push(k);
        let coeffs: Vec<f64> = cols.iter().map(|&c| 1.0 + c as f64 * 0.1).collect();
        let mut full = vec![0.0; n];
        for (&c, &v) in cols.iter().zip(&coeffs) {
            full[c] = v;
        }
        m.solve_lt(&mut full);
        let mut on_path = coeffs.clone();
        m.solve_lt_on_path(&cols, &mut on_path);
        for (i, &f) in full.iter().enumerate() {
            match cols.iter().position(|&c| c == i) {
                Some(p) => assert!((on_path[p] - f).abs() < 1e-12),
                None => assert_eq!(f, 0.0, "y is not zero off the path at {i}"),
            }
        }
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_refused() {
        let (parent, dense) = random(8, 1);
        let mut m = packed(&parent, &dense);
        *m.row_mut(3).1 = -1.0;
        assert!(!m.factor());
        let mut m = packed(&parent, &dense);
        *m.row_mut(0).1 = f64::NAN;
        assert!(!m.factor());
    }

    #[test]
    fn a_parent_after_its_child_is_refused() {
        assert!(TreeMatrix::new(&[None, Some(2), Some(0)]).is_err());
    }
}
