//! A scenario's communication graph made of copies of a cell: the `[cells]` table repeats the
//! scenario's `[graph]` (the paper's 4-DG ring and its two leaders, say) `count` times and joins
//! consecutive cells by the edges of `links`, as `scenarios/mesh16.toml` and
//! `scenarios/mesh64.toml` do (docs/distributed.md, "Scale"):
//!
//! ```toml
//! [cells]
//! count = 16                # copies of [graph]
//! links = [["dg2", "dg4"]]  # dg2 of cell c ↔ dg4 of cell c + 1 (a_ij = a_ji = 1)
//! pinned_every = 2          # the leaders pin their followers in cells 1, 3, 5, …
//! ```
//!
//! Cell c (from 1) has followers `dg<(c−1)·n + k>` for the base's k-th follower (n followers a
//! cell), the base's adjacency among them, and the base's pins in the pinned cells. The graph
//! is then checked as any other (Assumption 1, Lemma 1) by `controller::graph`.

use controller::graph::{GraphConfig, LeaderConfig};
use serde::Deserialize;

/// The `[cells]` table of a scenario (module doc).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellsConfig {
    /// Copies of the scenario's `[graph]`, ≥ 1.
    pub count: usize,
    /// Pairs (a, b) of the base's followers: a of cell c and b of cell c + 1 listen to each
    /// other with weight 1, for c = 1 … count − 1.
    #[serde(default)]
    pub links: Vec<[String; 2]>,
    /// The leaders pin their base followers in cells 1, 1 + pinned_every, … (1: every cell).
    #[serde(default = "every_cell")]
    pub pinned_every: usize,
}

fn every_cell() -> usize {
    1
}

impl CellsConfig {
    /// The expanded graph of `base`. Errors are `(key, reason)`.
    pub fn expand(&self, base: &GraphConfig) -> Result<GraphConfig, (String, String)> {
        let n = base.followers.len();
        if self.count == 0 {
            return Err(("cells.count".into(), "must be >= 1".into()));
        }
        if self.pinned_every == 0 {
            return Err(("cells.pinned_every".into(), "must be >= 1".into()));
        }
        if base.adjacency.len() != n || base.adjacency.iter().any(|r| r.len() != n) {
            return Err((
                "graph.adjacency".into(),
                format!("must be {n}×{n} to be copied into cells"),
            ));
        }
        let index = |k: usize, name: &str| {
            base.followers.iter().position(|f| f == name).ok_or((
                format!("cells.links[{k}]"),
                format!(
                    "`{name}` is not a follower of [graph] ({})",
                    base.followers.join(", ")
                ),
            ))
        };
        let links = self
            .links
            .iter()
            .enumerate()
            .map(|(k, [a, b])| Ok((index(k, a)?, index(k, b)?)))
            .collect::<Result<Vec<_>, (String, String)>>()?;
        let total = n * self.count;
        let name = |cell: usize, i: usize| format!("dg{}", cell * n + i + 1);
        let mut adjacency = vec![vec![0.0; total]; total];
        for c in 0..self.count {
            for i in 0..n {
                for j in 0..n {
                    adjacency[c * n + i][c * n + j] = base.adjacency[i][j];
                }
            }
            if c + 1 < self.count {
                for &(a, b) in &links {
                    let (x, y) = (c * n + a, (c + 1) * n + b);
                    adjacency[x][y] = 1.0;
                    adjacency[y][x] = 1.0;
                }
            }
        }
        let mut leaders = Vec::with_capacity(base.leaders.len());
        for l in &base.leaders {
            let mut pins = std::collections::BTreeMap::new();
            for (f, &g) in &l.pins {
                let i = base.followers.iter().position(|x| x == f).ok_or((
                    format!("graph.leader `{}`.pins.{f}", l.name),
                    "no follower of that name in [graph]".to_string(),
                ))?;
                for c in (0..self.count).step_by(self.pinned_every) {
                    pins.insert(name(c, i), g);
                }
            }
            leaders.push(LeaderConfig { pins, ..l.clone() });
        }
        Ok(GraphConfig {
            followers: (0..self.count)
                .flat_map(|c| (0..n).map(move |i| name(c, i)))
                .collect(),
            adjacency,
            leaders,
        })
    }
}
