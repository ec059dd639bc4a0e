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
    let mut cells = vec![Cell { col: 0, row: 0 }; n];
    let mut next_row = 0;
    for &r in &roots {
        // Depth-first, explicit stack: (bus, row it was given).
        let mut stack = vec![(r, next_row)];
        next_row += 1;
        while let Some((b, row)) = stack.pop() {
            cells[b] = Cell { col: depth[b], row };
            // Push the later children first so the first child is visited next; each later
            // child's row is allotted when it is visited (below the first child's subtree).
            let kids = &children[b];
            for &k in kids.iter().skip(1).rev() {
                stack.push((k, usize::MAX));
            }
            if let Some(&first) = kids.first() {
                stack.push((first, row));
            }
            if let Some(top) = stack.last_mut() {
                if top.1 == usize::MAX {
                    top.1 = next_row;
                    next_row += 1;
                }
            }
        }
    }
    let cols = cells.iter().map(|c| c.col + 1).max().unwrap_or(0);
    Layout {
        cells,
        parent,
        rows: next_row,
        cols,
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
        assert_eq!(l.rows, 4);
    }
}
