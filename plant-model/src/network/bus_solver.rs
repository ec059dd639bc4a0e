//! The bus-voltage solve `Y v = b` of `network/mod.rs`, for d and q at once, with `Y` (a
//! 1/L-weighted Laplacian plus the diagonal 1/L of every branch to ground and every DG's
//! coupling inductor) constant and factored once.
//!
//! Two forms, chosen at construction by their cost per solve:
//! * **dense inverse** — `v = Y⁻¹ b`, n² multiply-adds per axis: the cheapest for a few buses
//!   (the 4-DG microgrid; its figures are those of the dense form bit for bit);
//! * **sparse LDLᵀ** — the buses ordered by minimum degree (leaves first on a radial feeder, so
//!   the factor has no fill-in), `L` kept as its nonzeros: 2·nnz(L) + n multiply-adds per axis,
//!   O(n) on a radial feeder against O(n²) for the inverse (`ieee34`: 32 buses, 188 against
//!   1 024).
//!
//! The sparse form is used when its cost is under half the dense one's (its indirect indexing
//! makes each of its multiply-adds dearer). Both are residual-checked when built.

use nalgebra::DMatrix;

/// A factored, constant bus matrix.
#[derive(Clone, Debug)]
pub enum BusSolver {
    /// `Y⁻¹`, row-major n × n.
    Dense {
        /// Number of buses.
        n: usize,
        /// `Y⁻¹` row-major.
        y_inv: Vec<f64>,
    },
    /// `P Y Pᵀ = L D Lᵀ` with the elimination order `order`.
    Sparse(SparseLdl),
}

/// The sparse factor: row `k` of the unit lower-triangular `L` (elimination position `k`) holds
/// `(bus, l)` pairs naming the buses eliminated before `order[k]`.
#[derive(Clone, Debug)]
pub struct SparseLdl {
    order: Vec<usize>,
    row_start: Vec<usize>,
    entries: Vec<(usize, f64)>,
    d_inv: Vec<f64>,
}

/// Why a bus matrix cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub enum SolverError {
    /// No inverse or factor exists (an island with nothing to ground).
    Singular,
    /// The residual check failed: `|Y x − b|` relative to `|b|`.
    IllConditioned(f64),
}

impl BusSolver {
    /// Factor `y` (symmetric positive definite) in the cheaper form. Allocates; called once.
    pub fn new(y: &DMatrix<f64>) -> Result<BusSolver, SolverError> {
        let n = y.nrows();
        let order = minimum_degree_order(y);
        let ldl = SparseLdl::factor(y, order)?;
        let sparse_cost = 2 * ldl.entries.len() + n;
        let solver = if 2 * sparse_cost < n * n {
            BusSolver::Sparse(ldl)
        } else {
            let inv = y.clone().lu().try_inverse().ok_or(SolverError::Singular)?;
            let mut y_inv = vec![0.0; n * n];
            for r in 0..n {
                for c in 0..n {
                    y_inv[r * n + c] = inv[(r, c)];
                }
            }
            BusSolver::Dense { n, y_inv }
        };
        solver.check(y)?;
        Ok(solver)
    }

    /// Whether the sparse form was chosen.
    pub fn is_sparse(&self) -> bool {
        matches!(self, BusSolver::Sparse(_))
    }

    /// `v = Y⁻¹ b` for d and q (`b`, `v`: `[d0, q0, d1, q1, …]`). No allocation; O(n²) dense,
    /// O(nnz(L) + n) sparse.
    #[inline]
    pub fn solve(&self, b: &[f64], v: &mut [f64]) {
        match self {
            BusSolver::Dense { n, y_inv } => {
                for r in 0..*n {
                    let row = &y_inv[r * n..(r + 1) * n];
                    let (mut vd, mut vq) = (0.0, 0.0);
                    for (c, &g) in row.iter().enumerate() {
                        vd += g * b[2 * c];
                        vq += g * b[2 * c + 1];
                    }
                    v[2 * r] = vd;
                    v[2 * r + 1] = vq;
                }
            }
            BusSolver::Sparse(f) => f.solve(b, v),
        }
    }

    /// Residual check on two right-hand sides (all ones; alternating ±index): the relative
    /// residual must stay below 1e-8.
    fn check(&self, y: &DMatrix<f64>) -> Result<(), SolverError> {
        let n = y.nrows();
        let mut b = vec![0.0; 2 * n];
        for i in 0..n {
            b[2 * i] = 1.0;
            b[2 * i + 1] = if i % 2 == 0 { 1.0 } else { -1.0 } * (i + 1) as f64;
        }
        let mut v = vec![0.0; 2 * n];
        self.solve(&b, &mut v);
        let (mut err, mut scale) = (0.0f64, 0.0f64);
        for axis in 0..2 {
            for r in 0..n {
                let yv: f64 = (0..n).map(|c| y[(r, c)] * v[2 * c + axis]).sum();
                err = err.max((yv - b[2 * r + axis]).abs());
                scale = scale.max(b[2 * r + axis].abs());
            }
        }
        let rel = err / scale;
        if rel.is_finite() && rel <= 1e-8 {
            Ok(())
        } else {
            Err(SolverError::IllConditioned(rel))
        }
    }
}

impl SparseLdl {
    /// LDLᵀ of `y` in the elimination order `order` (dense arithmetic: n is small and this runs
    /// once), keeping the nonzeros of L.
    fn factor(y: &DMatrix<f64>, order: Vec<usize>) -> Result<SparseLdl, SolverError> {
        let n = y.nrows();
        let mut a = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] = y[(order[i], order[j])];
            }
        }
        let mut l = DMatrix::<f64>::identity(n, n);
        let mut d = vec![0.0; n];
        for k in 0..n {
            let dk = a[(k, k)] - (0..k).map(|j| l[(k, j)] * l[(k, j)] * d[j]).sum::<f64>();
            if !(dk.is_finite() && dk > 0.0) {
                return Err(SolverError::Singular);
            }
            d[k] = dk;
            for i in k + 1..n {
                let s = a[(i, k)] - (0..k).map(|j| l[(i, j)] * l[(k, j)] * d[j]).sum::<f64>();
                l[(i, k)] = s / dk;
            }
        }
        let mut row_start = Vec::with_capacity(n + 1);
        let mut entries = Vec::new();
        let mut d_inv = vec![0.0; n];
        for k in 0..n {
            row_start.push(entries.len());
            for j in 0..k {
                if l[(k, j)] != 0.0 {
                    entries.push((order[j], l[(k, j)]));
                }
            }
            d_inv[order[k]] = 1.0 / d[k];
        }
        row_start.push(entries.len());
        Ok(SparseLdl {
            order,
            row_start,
            entries,
            d_inv,
        })
    }

    /// Forward substitution, diagonal, backward substitution, in place in `v` (indexed by bus).
    #[inline]
    fn solve(&self, b: &[f64], v: &mut [f64]) {
        v[..b.len()].copy_from_slice(b);
        for (k, &bus) in self.order.iter().enumerate() {
            let (mut zd, mut zq) = (v[2 * bus], v[2 * bus + 1]);
            for &(j, l) in &self.entries[self.row_start[k]..self.row_start[k + 1]] {
                zd -= l * v[2 * j];
                zq -= l * v[2 * j + 1];
            }
            v[2 * bus] = zd;
            v[2 * bus + 1] = zq;
        }
        for (pair, &d) in v.chunks_exact_mut(2).zip(&self.d_inv) {
            pair[0] *= d;
            pair[1] *= d;
        }
        for (k, &bus) in self.order.iter().enumerate().rev() {
            let (xd, xq) = (v[2 * bus], v[2 * bus + 1]);
            for &(j, l) in &self.entries[self.row_start[k]..self.row_start[k + 1]] {
                v[2 * j] -= l * xd;
                v[2 * j + 1] -= l * xq;
            }
        }
    }
}

/// Greedy minimum-degree elimination order of the graph of `y`'s off-diagonal nonzeros (ties
/// to the lowest index). On a tree it eliminates leaves first: no fill-in.
fn minimum_degree_order(y: &DMatrix<f64>) -> Vec<usize> {
    let n = y.nrows();
    let mut adj: Vec<Vec<bool>> = (0..n)
        .map(|i| (0..n).map(|j| i != j && y[(i, j)] != 0.0).collect())
        .collect();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    for _ in 0..n {
        let degree = |i: usize, adj: &Vec<Vec<bool>>| adj[i].iter().filter(|&&e| e).count();
        let k = (0..n)
            .filter(|&i| !done[i])
            .min_by_key(|&i| (degree(i, &adj), i))
            .expect("a bus is left");
        let nbrs: Vec<usize> = (0..n).filter(|&j| adj[k][j]).collect();
        for &a in &nbrs {
            for &b in &nbrs {
                if a != b {
                    adj[a][b] = true;
                }
            }
            adj[a][k] = false;
        }
        adj[k].iter_mut().for_each(|e| *e = false);
        done[k] = true;
        order.push(k);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A radial 6-bus feeder plus one mesh edge: both forms solve it to rounding, and the
    /// minimum-degree order keeps the tree's factor free of fill-in.
    #[test]
    fn dense_and_sparse_agree_and_a_tree_has_no_fill_in() {
        let edges = [
            (0, 1, 2.0),
            (1, 2, 3.0),
            (2, 3, 1.5),
            (1, 4, 4.0),
            (4, 5, 0.5),
        ];
        let mut y = DMatrix::<f64>::zeros(6, 6);
        for &(a, b, g) in &edges {
            y[(a, a)] += g;
            y[(b, b)] += g;
            y[(a, b)] -= g;
            y[(b, a)] -= g;
        }
        y[(3, 3)] += 0.7;
        y[(5, 5)] += 0.2;
        let ldl = SparseLdl::factor(&y, minimum_degree_order(&y)).unwrap();
        assert_eq!(
            ldl.entries.len(),
            edges.len(),
            "a tree's factor has one entry per edge"
        );
        let sparse = BusSolver::Sparse(ldl);
        sparse.check(&y).unwrap();
        let inv = y.clone().try_inverse().unwrap();
        let b: Vec<f64> = (0..12).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut v = vec![0.0; 12];
        sparse.solve(&b, &mut v);
        for r in 0..6 {
            for axis in 0..2 {
                let want: f64 = (0..6).map(|c| inv[(r, c)] * b[2 * c + axis]).sum();
                assert!((v[2 * r + axis] - want).abs() < 1e-10 * want.abs().max(1.0));
            }
        }
    }

    #[test]
    fn a_few_buses_use_the_dense_inverse_a_feeder_the_factor() {
        let chain = |n: usize| {
            let mut y = DMatrix::<f64>::zeros(n, n);
            for a in 0..n - 1 {
                y[(a, a)] += 1.0;
                y[(a + 1, a + 1)] += 1.0;
                y[(a, a + 1)] -= 1.0;
                y[(a + 1, a)] -= 1.0;
            }
            y[(0, 0)] += 1.0;
            y
        };
        assert!(!BusSolver::new(&chain(4)).unwrap().is_sparse());
        assert!(BusSolver::new(&chain(32)).unwrap().is_sparse());
    }

    #[test]
    fn an_island_without_a_path_to_ground_is_singular() {
        let mut y = DMatrix::<f64>::zeros(2, 2);
        y[(0, 0)] = 1.0;
        y[(1, 1)] = 1.0;
        y[(0, 1)] = -1.0;
        y[(1, 0)] = -1.0;
        assert!(BusSolver::new(&y).is_err());
    }
}
