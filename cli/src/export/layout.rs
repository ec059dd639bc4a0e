//! The single-line diagram's layout: buses on a grid, as a radial feeder is drawn — the feeder
//! runs left to right from the first bus, its longest branch straight on one row, each lateral
//! on rows of its own below where it leaves.
//!
//! A spanning tree is taken breadth-first from bus 0 over the lines and transformers; a bus's
//! column is its depth in that tree. Its children are visited deepest subtree first: the first
//! continues the parent's row, every other one starts a new row below everything drawn so far,
//! so subtrees occupy disjoint rows and no two buses share a cell. Branches outside the tree (a
//! meshed network) are drawn between their buses all the same.

use std::collections::VecDeque;

/// Where a bus is drawn: column (depth) and row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    /// Depth from bus 0 along the tree.
    pub col: usize,
    /// Row: 0 for the main feeder.
    pub row: usize,
}

/// The cells of `n` buses joined by `edges` (bus indices), and the tree's parent of each bus.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// One per bus.
    pub cells: Vec<Cell>,
    /// The bus each bus hangs from in the tree (`None` for a root).
    pub parent: Vec<Option<usize>>,
    /// Number of rows used.
    pub rows: usize,
    /// Number of columns used.
    pub cols: usize,
}

/// Lays out `n` buses joined by `edges`. A bus no edge reaches starts a tree of its own.
pub fn layout(n: usize, edges: &[(usize, usize)]) -> Layout {
    let mut adj = vec![Vec::new(); n];
    for &(a, b) in edges {
        if a < n && b < n && a != b {
            adj[a].push(b);
            adj[b].push(a);
        }
    }
    let mut parent = vec![None; n];
    let mut depth = vec![usize::MAX; n];
    let mut children = vec![Vec::new(); n];
    let mut roots = Vec::new();
    for start in 0..n {
        if depth[start] != usize::MAX {
            continue;
        }
        roots.push(start);
        depth[start] = 0;
        let mut queue = VecDeque::from([start]);
        while let Some(u) = queue.pop_front() {
            for &v in &adj[u] {
                if depth[v] == usize::MAX {
                    depth[v] = depth[u] + 1;
                    parent[v] = Some(u);
                    children[u].push(v);
                    queue.push_back(v);
                }
            }
        }
    }
    // Height of each subtree (buses in reverse BFS order: children before parents).
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&b| std::cmp::Reverse(depth[b]));
    let mut height = vec![0usize; n];
    for &b in &order {
        if let Some(p) = parent[b] {
            height[p] = height[p].max(height[b] + 1);
        }
    }
    for c in children.iter_mut() {
        // Stable: equal heights keep the branches' order.
        c.sort_by_key(|&b| std::cmp::Reverse(height[b]));
    }
    let mut placer = Placer {
        children: &children,
        height: &height,
        depth: &depth,
        cells: vec![Cell { col: 0, row: 0 }; n],
        bottom: Vec::new(),
    };
    for &r in &roots {
        let row = placer.bottom.iter().copied().max().map_or(0, |b| b + 1);
        placer.place(r, row);
    }
    let cells = placer.cells;
    let rows = cells.iter().map(|c| c.row + 1).max().unwrap_or(0);
    let cols = cells.iter().map(|c| c.col + 1).max().unwrap_or(0);
    Layout {
        cells,
        parent,
        rows,
        cols,
    }
}

/// Places subtrees row by row: a subtree's first branch continues its parent's row, every
/// other one goes to the first row below everything already drawn in the columns it spans,
/// from its parent's column (where its elbow runs down) to its deepest bus.
struct Placer<'a> {
    children: &'a [Vec<usize>],
    height: &'a [usize],
    depth: &'a [usize],
    cells: Vec<Cell>,
    /// Per column: the lowest row used so far.
    bottom: Vec<usize>,
}

impl Placer<'_> {
    fn place(&mut self, b: usize, row: usize) {
        let col = self.depth[b];
        self.cells[b] = Cell { col, row };
        if self.bottom.len() <= col {
            self.bottom.resize(col + 1, 0);
        }
        self.bottom[col] = self.bottom[col].max(row);
        let kids = &self.children[b];
        if let Some(&first) = kids.first() {
            self.place(first, row);
        }
        for &k in kids.iter().skip(1) {
            let span = col..=(col + 1 + self.height[k]);
            let below = span
                .filter_map(|c| self.bottom.get(c).copied())
                .max()
                .unwrap_or(row);
            self.place(k, below.max(row) + 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chain_is_one_row() {
        let l = layout(4, &[(0, 1), (1, 2), (2, 3)]);
        assert_eq!(l.rows, 1);
        assert_eq!(l.cols, 4);
        assert!(l
            .cells
            .iter()
            .enumerate()
            .all(|(i, c)| c.col == i && c.row == 0));
    }

    #[test]
    fn the_longest_branch_stays_on_the_feeder_row_and_laterals_do_not_collide() {
        // 0-1-2-3-4-9 main, 1-5 lateral, 2-6-7 lateral, 6-8 sub-lateral.
        let e = [
            (0, 1),
            (1, 5),
            (1, 2),
            (2, 6),
            (2, 3),
            (3, 4),
            (6, 7),
            (6, 8),
            (4, 9),
        ];
        let l = layout(10, &e);
        for b in [0, 1, 2, 3, 4, 9] {
            assert_eq!(l.cells[b].row, 0, "bus {b}");
        }
        assert_eq!(l.cells[6].col, 3);
        let mut seen = std::collections::HashSet::new();
        for c in &l.cells {
            assert!(seen.insert((c.col, c.row)), "two buses in {c:?}");
        }
        // A child is one column right of its parent, never above its row.
        for (b, p) in l.parent.iter().enumerate() {
            if let Some(p) = p {
                assert_eq!(l.cells[b].col, l.cells[*p].col + 1);
                assert!(l.cells[b].row >= l.cells[*p].row);
            }
        }
        // An elbow runs down just right of its parent's column: no bus there in the rows it
        // crosses, but for the parent's other laterals.
        for (b, p) in l.parent.iter().enumerate() {
            let Some(p) = *p else { continue };
            let (cp, cb) = (l.cells[p], l.cells[b]);
            for (o, c) in l.cells.iter().enumerate() {
                let crossed = c.row > cp.row && c.row < cb.row;
                if crossed && c.col == cp.col {
                    panic!("bus {o} at {c:?} under the elbow {p}→{b}");
                }
                if crossed && c.col == cp.col + 1 {
                    assert_eq!(
                        l.parent[o],
                        Some(p),
                        "bus {o} at {c:?} across the elbow {p}→{b}"
                    );
                }
            }
        }
        // Packed: bus 5 (a lateral of 1) fits beside the lateral 6-7, 8 below it.
        assert_eq!(l.rows, 3);
        assert_eq!(l.cells[5].row, 1);
        assert_eq!(l.cells[8].row, 2);
    }
}
