//! The communication graph of the paper's Section II: N followers (the DGs) joined by a
//! weighted digraph 𝒜 = [a_ij], and any number of leaders k that pin followers with gains g_ik
//! and carry a frequency and a voltage reference.
//!
//! Built once at load with nalgebra: the Laplacian 𝓛 = 𝒟 − 𝒜, the pinning matrices
//! 𝒢_k = diag(g_ik), Φ_k = ½𝓛 + 𝒢_k and ΣΦ_k (paper, text before eq 12). A configuration is
//! refused when Assumption 1 fails (a follower with no directed path from any leader) or when
//! ΣΦ_k is singular or not positive definite (Lemma 1). The law itself never touches these
//! matrices: it reads the compressed neighbour lists ([`Graph::neighbours`]) built here.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A leader (reference node) as written in a scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaderConfig {
    /// Name used in messages, e.g. `leader5`.
    pub name: String,
    /// Frequency reference in Hz (paper: 60 Hz for both leaders).
    pub f_hz: f64,
    /// Voltage reference in V (paper: 350 V for leader 5, 330 V for leader 6).
    pub v: f64,
    /// Pinning gains g_ik, by follower name (paper: g₁₅ = g₃₆ = 1).
    pub pins: BTreeMap<String, f64>,
}

/// The graph section of a scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// Follower names in order (DG i is `followers[i-1]`).
    pub followers: Vec<String>,
    /// Row i, column j: a_ij, the weight with which follower i listens to follower j.
    pub adjacency: Vec<Vec<f64>>,
    /// The leaders (the paper's nodes N+1, N+2).
    #[serde(rename = "leader")]
    pub leaders: Vec<LeaderConfig>,
}

/// Why a graph configuration was refused; each names the key and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// No follower was listed.
    #[error("graph.followers: empty")]
    NoFollowers,
    /// Two followers share the name given.
    #[error("graph.followers: duplicate name `{0}`")]
    DuplicateFollower(String),
    /// The adjacency matrix is not N×N.
    #[error("graph.adjacency: expected {expected}×{expected}, found {rows} rows (row {row} has {cols} entries)")]
    AdjacencyShape {
        /// N, the number of followers.
        expected: usize,
        /// Rows found.
        rows: usize,
        /// The first row of the wrong length (0-based; `rows` if the row count is wrong).
        row: usize,
        /// Entries found in that row (0 if the row count is wrong).
        cols: usize,
    },
    /// An a_ij that is negative or not finite.
    #[error("graph.adjacency[{row}][{col}]: {value} is not a finite non-negative weight")]
    BadWeight {
        /// i, 0-based.
        row: usize,
        /// j, 0-based.
        col: usize,
        /// The refused weight.
        value: f64,
    },
    /// a_ii ≠ 0 for the 0-based follower given.
    #[error("graph.adjacency[{0}][{0}]: a follower cannot listen to itself")]
    SelfLoop(usize),
    /// No leader was given.
    #[error("graph.leader: none given; containment needs at least one leader")]
    NoLeaders,
    /// Two leaders share the name given.
    #[error("graph.leader: duplicate name `{0}`")]
    DuplicateLeader(String),
    /// A leader pins no follower (`pins = {}`): it takes no part in the containment.
    #[error("graph.leader `{0}`.pins: empty; a leader must pin at least one follower")]
    NoPins(String),
    /// A leader pins a follower name that is not in `followers`.
    #[error("graph.leader `{leader}`.pins.{follower}: no follower of that name")]
    UnknownPinned {
        /// The leader's name.
        leader: String,
        /// The unknown follower name.
        follower: String,
    },
    /// A pinning gain g_ik that is not finite and positive.
    #[error("graph.leader `{leader}`.pins.{follower}: {gain} is not a finite positive gain")]
    BadPin {
        /// The leader's name.
        leader: String,
        /// The pinned follower's name.
        follower: String,
        /// The refused gain.
        gain: f64,
    },
    /// A leader reference (`f_hz` or `v`) that is not finite and positive.
    #[error("graph.leader `{leader}`: reference {what} = {value} is not finite and positive")]
    BadReference {
        /// The leader's name.
        leader: String,
        /// The key: `f_hz` or `v`.
        what: &'static str,
        /// The refused value (Hz or V).
        value: f64,
    },
    /// Assumption 1 fails for the follower named.
    #[error("graph: Assumption 1 fails: follower `{0}` has no directed path from any leader")]
    Unreachable(String),
    /// ΣΦ_k (its symmetric part) is not positive definite, against Lemma 1.
    #[error("graph: ΣΦ_k is not positive definite (smallest eigenvalue {min_eigenvalue:.3e})")]
    NotPositiveDefinite {
        /// Smallest eigenvalue of the symmetric part of ΣΦ_k.
        min_eigenvalue: f64,
    },
}

/// One incoming edge of the compressed neighbour list: follower `from` with weight a_ij.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// j, the 0-based index of the follower listened to.
    pub from: usize,
    /// a_ij > 0.
    pub weight: f64,
}

/// One pinning: leader `leader` pins this follower with gain g_ik.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pin {
    /// k, the 0-based index into [`Graph::leaders`].
    pub leader: usize,
    /// g_ik > 0.
    pub gain: f64,
}

/// A validated leader: references in SI units (rad/s, V).
#[derive(Clone, Debug, PartialEq)]
pub struct Leader {
    /// Name used in messages, e.g. `leader5`.
    pub name: String,
    /// ω_k, the frequency reference, rad/s.
    pub omega_ref: f64,
    /// v_k, the voltage reference, V.
    pub v_ref: f64,
}

/// A validated communication graph.
#[derive(Clone, Debug)]
pub struct Graph {
    names: Vec<String>,
    leaders: Vec<Leader>,
    /// CSR over followers: incoming edges of follower i are `edges[row_start[i]..row_start[i+1]]`.
    row_start: Box<[usize]>,
    edges: Box<[Edge]>,
    pin_start: Box<[usize]>,
    pins: Box<[Pin]>,
    laplacian: DMatrix<f64>,
    pinning: Vec<DMatrix<f64>>,
    phi_sum: DMatrix<f64>,
    phi_sum_inv: DMatrix<f64>,
}

impl Graph {
    /// Validates a configuration and builds the matrices. Allocates; call at load only.
    pub fn new(cfg: &GraphConfig) -> Result<Self, GraphError> {
        let n = cfg.followers.len();
        if n == 0 {
            return Err(GraphError::NoFollowers);
        }
        for (i, name) in cfg.followers.iter().enumerate() {
            if cfg.followers[..i].contains(name) {
                return Err(GraphError::DuplicateFollower(name.clone()));
            }
        }
        let adj = Self::adjacency(cfg, n)?;
        if cfg.leaders.is_empty() {
            return Err(GraphError::NoLeaders);
        }
        let mut pinning = Vec::with_capacity(cfg.leaders.len());
        let mut leaders = Vec::with_capacity(cfg.leaders.len());
        for (k, l) in cfg.leaders.iter().enumerate() {
            if cfg.leaders[..k].iter().any(|o| o.name == l.name) {
                return Err(GraphError::DuplicateLeader(l.name.clone()));
            }
            if l.pins.is_empty() {
                return Err(GraphError::NoPins(l.name.clone()));
            }
            for (what, value) in [("f_hz", l.f_hz), ("v", l.v)] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(GraphError::BadReference {
                        leader: l.name.clone(),
                        what,
                        value,
                    });
                }
            }
            let mut g = DMatrix::zeros(n, n);
            for (follower, &gain) in &l.pins {
                let i = cfg
                    .followers
                    .iter()
                    .position(|f| f == follower)
                    .ok_or_else(|| GraphError::UnknownPinned {
                        leader: l.name.clone(),
                        follower: follower.clone(),
                    })?;
                if !(gain.is_finite() && gain > 0.0) {
                    return Err(GraphError::BadPin {
                        leader: l.name.clone(),
                        follower: follower.clone(),
                        gain,
                    });
                }
                g[(i, i)] = gain;
            }
            pinning.push(g);
            leaders.push(Leader {
                name: l.name.clone(),
                omega_ref: 2.0 * std::f64::consts::PI * l.f_hz,
                v_ref: l.v,
            });
        }
        Self::check_reachable(&cfg.followers, &adj, &pinning)?;

        let degree = DVector::from_iterator(n, adj.row_iter().map(|r| r.sum()));
        let laplacian = DMatrix::from_diagonal(&degree) - &adj;
        let phi_sum = pinning
            .iter()
            .fold(DMatrix::zeros(n, n), |acc, g| acc + &laplacian * 0.5 + g);
        // Lemma 1 asks ΣΦ_k positive definite; for a digraph ΣΦ_k need not be symmetric, so the
        // test is on its symmetric part (xᵀ ΣΦ x > 0 for all x ≠ 0).
        let sym = (&phi_sum + phi_sum.transpose()) * 0.5;
        let min_eigenvalue = sym.symmetric_eigenvalues().min();
        if min_eigenvalue <= 1e-12 {
            return Err(GraphError::NotPositiveDefinite { min_eigenvalue });
        }
        let phi_sum_inv = phi_sum
            .clone()
            .try_inverse()
            .ok_or(GraphError::NotPositiveDefinite { min_eigenvalue })?;

        let mut row_start = Vec::with_capacity(n + 1);
        let mut edges = Vec::new();
        let mut pin_start = Vec::with_capacity(n + 1);
        let mut pins = Vec::new();
        for i in 0..n {
            row_start.push(edges.len());
            for j in 0..n {
                if adj[(i, j)] != 0.0 {
                    edges.push(Edge {
                        from: j,
                        weight: adj[(i, j)],
                    });
                }
            }
            pin_start.push(pins.len());
            for (k, g) in pinning.iter().enumerate() {
                if g[(i, i)] != 0.0 {
                    pins.push(Pin {
                        leader: k,
                        gain: g[(i, i)],
                    });
                }
            }
        }
        row_start.push(edges.len());
        pin_start.push(pins.len());

        Ok(Graph {
            names: cfg.followers.clone(),
            leaders,
            row_start: row_start.into(),
            edges: edges.into(),
            pin_start: pin_start.into(),
            pins: pins.into(),
            laplacian,
            pinning,
            phi_sum,
            phi_sum_inv,
        })
    }

    fn adjacency(cfg: &GraphConfig, n: usize) -> Result<DMatrix<f64>, GraphError> {
        let mut adj = DMatrix::zeros(n, n);
        if cfg.adjacency.len() != n {
            return Err(GraphError::AdjacencyShape {
                expected: n,
                rows: cfg.adjacency.len(),
                row: cfg.adjacency.len(),
                cols: 0,
            });
        }
        for (i, row) in cfg.adjacency.iter().enumerate() {
            if row.len() != n {
                return Err(GraphError::AdjacencyShape {
                    expected: n,
                    rows: n,
                    row: i,
                    cols: row.len(),
                });
            }
            for (j, &w) in row.iter().enumerate() {
                if !(w.is_finite() && w >= 0.0) {
                    return Err(GraphError::BadWeight {
                        row: i,
                        col: j,
                        value: w,
                    });
                }
                if i == j && w != 0.0 {
                    return Err(GraphError::SelfLoop(i));
                }
                adj[(i, j)] = w;
            }
        }
        Ok(adj)
    }

    /// Assumption 1: breadth-first search from the pinned followers along a_ij > 0 (information
    /// flows from j to i when i listens to j).
    fn check_reachable(
        names: &[String],
        adj: &DMatrix<f64>,
        pinning: &[DMatrix<f64>],
    ) -> Result<(), GraphError> {
        let n = names.len();
        let mut reached: Vec<bool> = (0..n)
            .map(|i| pinning.iter().any(|g| g[(i, i)] > 0.0))
            .collect();
        let mut frontier: Vec<usize> = (0..n).filter(|&i| reached[i]).collect();
        while let Some(j) = frontier.pop() {
            for i in 0..n {
                if !reached[i] && adj[(i, j)] > 0.0 {
                    reached[i] = true;
                    frontier.push(i);
                }
            }
        }
        match reached.iter().position(|&r| !r) {
            Some(i) => Err(GraphError::Unreachable(names[i].clone())),
            None => Ok(()),
        }
    }

    /// Assumption 1 on this graph with follower i's incoming edges from `dropped` removed (the
    /// neighbours agent i has found stale, [`crate::neighbour`]): every follower still has a
    /// directed path from a leader. Allocates; the agent calls it at start-up for every subset
    /// of its in-neighbours. O(N + edges).
    pub fn assumption1_without(&self, i: usize, dropped: &[usize]) -> bool {
        let n = self.len();
        let mut reached: Vec<bool> = (0..n).map(|f| !self.pins(f).is_empty()).collect();
        let mut frontier: Vec<usize> = (0..n).filter(|&f| reached[f]).collect();
        while let Some(j) = frontier.pop() {
            for (f, r) in reached.iter_mut().enumerate() {
                let listens = self
                    .neighbours(f)
                    .iter()
                    .any(|e| e.from == j && !(f == i && dropped.contains(&j)));
                if !*r && listens {
                    *r = true;
                    frontier.push(f);
                }
            }
        }
        reached.iter().all(|&r| r)
    }

    /// Number of followers N.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Always false: a valid graph has at least one follower.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Number of directed edges between followers.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Follower names in order (DG i is index i − 1).
    pub fn follower_names(&self) -> &[String] {
        &self.names
    }

    /// The validated leaders, in configuration order.
    pub fn leaders(&self) -> &[Leader] {
        &self.leaders
    }

    /// Incoming edges of follower `i` (O(1), no allocation).
    #[inline]
    pub fn neighbours(&self, i: usize) -> &[Edge] {
        &self.edges[self.row_start[i]..self.row_start[i + 1]]
    }

    /// Leaders pinning follower `i` (O(1), no allocation).
    #[inline]
    pub fn pins(&self, i: usize) -> &[Pin] {
        &self.pins[self.pin_start[i]..self.pin_start[i + 1]]
    }

    /// d_i = Σ_j a_ij + Σ_k g_ik: how strongly ξ_i depends on follower i's own setpoint
    /// (∂ξ_i/∂x_i = −c_i·d_i in eqs 9 and 11). O(degree).
    pub fn self_weight(&self, i: usize) -> f64 {
        self.neighbours(i).iter().map(|e| e.weight).sum::<f64>()
            + self.pins(i).iter().map(|p| p.gain).sum::<f64>()
    }

    /// The Laplacian 𝓛 = 𝒟 − 𝒜.
    pub fn laplacian(&self) -> &DMatrix<f64> {
        &self.laplacian
    }

    /// Φ_k = ½𝓛 + 𝒢_k for leader k.
    pub fn phi(&self, k: usize) -> DMatrix<f64> {
        &self.laplacian * 0.5 + &self.pinning[k]
    }

    /// ΣΦ_k.
    pub fn phi_sum(&self) -> &DMatrix<f64> {
        &self.phi_sum
    }

    /// The containment target of eqs 14–15: (ΣΦ_k)⁻¹ Σ_k Φ_k (1_N ⊗ r_k), where `leader_values[k]`
    /// is r_k, the leader's setpoint-level reference (ω_n_k or V_n_k) as seen by each follower.
    /// `leader_values` is indexed `[k][i]` because the paper's ω_n_k = ω_k + m_Pi·P_i differs
    /// per pinned follower. Allocates; for reporting only.
    pub fn containment_target(&self, leader_values: &[Vec<f64>]) -> DVector<f64> {
        let n = self.len();
        let mut rhs = DVector::zeros(n);
        for (k, r) in leader_values.iter().enumerate() {
            rhs += self.phi(k) * DVector::from_column_slice(r);
        }
        &self.phi_sum_inv * rhs
    }

    /// The global containment error e = x − target (eq 14 for x = ω_n, eq 15 for x = V_n).
    /// Allocates; for reporting only.
    pub fn containment_error(&self, x: &[f64], leader_values: &[Vec<f64>]) -> DVector<f64> {
        DVector::from_column_slice(x) - self.containment_target(leader_values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_graph_is_valid_and_matches_the_matrices() {
        let g = Graph::new(&crate::paper::graph()).unwrap();
        assert_eq!(g.len(), 4);
        assert_eq!(g.edge_count(), 8);
        assert_eq!(g.laplacian()[(0, 0)], 2.0);
        assert_eq!(g.laplacian()[(0, 1)], -1.0);
        assert_eq!(g.self_weight(0), 3.0);
        assert_eq!(g.self_weight(1), 2.0);
        // ΣΦ_k = 𝓛 + 𝒢_5 + 𝒢_6 for two leaders.
        assert_eq!(g.phi_sum()[(0, 0)], 3.0);
        assert_eq!(g.phi_sum()[(2, 2)], 3.0);
        assert_eq!(g.phi_sum()[(1, 1)], 2.0);
        assert_eq!(
            g.pins(2),
            &[Pin {
                leader: 1,
                gain: 1.0
            }]
        );
    }

    #[test]
    fn unreachable_follower_is_refused_by_name() {
        let mut cfg = crate::paper::graph();
        // dg4 hears nobody: drop its row (it still talks to others, but no path reaches it).
        cfg.adjacency[3] = vec![0.0; 4];
        let err = Graph::new(&cfg).unwrap_err();
        assert_eq!(err, GraphError::Unreachable("dg4".into()));
        assert!(err.to_string().contains("dg4"));
    }

    #[test]
    fn bad_configurations_name_their_key() {
        let mut cfg = crate::paper::graph();
        cfg.leaders[0].pins.insert("dg9".into(), 1.0);
        assert!(matches!(
            Graph::new(&cfg),
            Err(GraphError::UnknownPinned { .. })
        ));
        let mut cfg = crate::paper::graph();
        cfg.adjacency[1][1] = 1.0;
        assert_eq!(Graph::new(&cfg).unwrap_err(), GraphError::SelfLoop(1));
        let mut cfg = crate::paper::graph();
        cfg.adjacency[0][1] = f64::NAN;
        assert!(matches!(
            Graph::new(&cfg),
            Err(GraphError::BadWeight { row: 0, col: 1, .. })
        ));
        let mut cfg = crate::paper::graph();
        cfg.leaders.clear();
        assert_eq!(Graph::new(&cfg).unwrap_err(), GraphError::NoLeaders);
    }

    #[test]
    fn containment_target_lies_between_the_leaders() {
        let g = Graph::new(&crate::paper::graph()).unwrap();
        let t = g.containment_target(&[vec![350.0; 4], vec![330.0; 4]]);
        for v in t.iter() {
            assert!(*v > 330.0 && *v < 350.0, "{v}");
        }
        // Symmetry of the ring: DG2 and DG4 sit in the middle.
        approx::assert_relative_eq!(t[1], 340.0, epsilon = 1e-9);
        approx::assert_relative_eq!(t[0] + t[2], 680.0, epsilon = 1e-9);
        assert!(t[0] > t[1] && t[1] > t[2]);
    }
}
