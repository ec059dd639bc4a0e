//! `single-line.png`: the exported network as a single-line diagram — buses and branches in the
//! tree layout of [`super::layout`], transformers marked on their branch, loads and capacitor
//! banks under their bus, each DG above its bus with its name — and over it, dashed, the
//! scenario's communication graph: an arc for every a_ij > 0 between two DGs, and each leader
//! with a line to every DG it pins (the paper's g_ik).
//!
//! Drawn with plotters' bitmap backend and the embedded DejaVu Sans of [`crate::plot`].

use super::layout::{layout, Cell};
use super::network::Network;
use controller::graph::GraphConfig;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Least horizontal distance between bus columns [px] (a small network gets more).
const DX_MIN: i32 = 110;
/// Width a small network is spread over [px].
const SPREAD: i32 = 760;
/// Vertical distance between rows [px].
const DY: i32 = 130;
const LEFT: i32 = 70;
const RIGHT: i32 = 150;
const BOTTOM: i32 = 110;

const INK: RGBColor = RGBColor(40, 40, 40);
const XFMR: RGBColor = RGBColor(31, 80, 160);
const DG: RGBColor = RGBColor(30, 130, 50);
const LOAD: RGBColor = RGBColor(120, 80, 60);
const COMM: RGBColor = RGBColor(230, 120, 10);
const LEADER: RGBColor = RGBColor(200, 30, 40);

/// Pixel position of a cell, given the column spacing and the top of row 0.
fn at(c: Cell, dx: i32, top: i32) -> (i32, i32) {
    (LEFT + c.col as i32 * dx, top + c.row as i32 * DY)
}

/// Points of a quadratic Bézier from `a` to `b` bulging by `bulge` px to the left of a→b
/// (upwards for a left-to-right pair).
fn arc(a: (i32, i32), b: (i32, i32), bulge: f64) -> Vec<(i32, i32)> {
    let (ax, ay, bx, by) = (a.0 as f64, a.1 as f64, b.0 as f64, b.1 as f64);
    let (dx, dy) = (bx - ax, by - ay);
    let len = dx.hypot(dy).max(1.0);
    // The normal pointing up for dx > 0 (screen y grows downwards).
    let (nx, ny) = (dy / len, -dx / len);
    let (cx, cy) = ((ax + bx) / 2.0 + nx * bulge, (ay + by) / 2.0 + ny * bulge);
    (0..=40)
        .map(|k| {
            let t = k as f64 / 40.0;
            let u = 1.0 - t;
            let x = u * u * ax + 2.0 * u * t * cx + t * t * bx;
            let y = u * u * ay + 2.0 * u * t * cy + t * t * by;
            (x.round() as i32, y.round() as i32)
        })
        .collect()
}

/// Draws the diagram of `net` and `graph` into `path`.
pub fn draw(path: &Path, net: &Network, graph: &GraphConfig) -> DrawResult {
    crate::plot::register_font();
    let index = |name: &str| net.buses.iter().position(|b| b.name == name);
    let mut edges = Vec::new();
    for l in &net.lines {
        if let (Some(a), Some(b)) = (index(&l.from), index(&l.to)) {
            edges.push((a, b));
        }
    }
    let n_lines = edges.len();
    for t in &net.transformers {
        if let (Some(a), Some(b)) = (index(&t.from), index(&t.to)) {
            edges.push((a, b));
        }
    }
    let lay = layout(net.buses.len(), &edges);
    let dx = (SPREAD / (lay.cols.max(2) as i32 - 1)).clamp(DX_MIN, 2 * DX_MIN);
    // DG positions (above their bus), used for the arcs' room at the top.
    let dg_bus: Vec<usize> = net.dgs.iter().map(|d| index(&d.bus).unwrap_or(0)).collect();
    let n_dg = net.dgs.len();
    let widest = (0..n_dg)
        .flat_map(|i| (0..n_dg).map(move |j| (i, j)))
        .filter(|&(i, j)| i < j && linked(graph, i, j))
        .map(|(i, j)| {
            let (a, b) = (lay.cells[dg_bus[i]], lay.cells[dg_bus[j]]);
            (a.col.abs_diff(b.col) as i32 * dx).max(a.row.abs_diff(b.row) as i32 * DY)
        })
        .max()
        .unwrap_or(0);
    let top = 150 + (bulge(widest) as i32).min(260);
    let width = (LEFT + (lay.cols.max(1) as i32 - 1) * dx + RIGHT).max(900);
    let height = top + (lay.rows.max(1) as i32 - 1) * DY + BOTTOM;
    let root = BitMapBackend::new(path, (width as u32, height as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let font = |px: u32| ("sans-serif", px).into_font();
    let text = |s: &str, p: (i32, i32), px: u32, c: RGBColor| {
        Text::new(s.to_string(), p, font(px).color(&c))
    };
    root.draw(&text(
        &format!(
            "Single-line diagram — scenario `{}`, {} Hz: {}",
            net.scenario,
            net.f_nominal_hz,
            net.element_counts()
        ),
        (15, 12),
        18,
        INK,
    ))?;
    root.draw(&text(
        "dashed orange: communication graph (a_ij > 0); dashed red: leaders pinning DGs (g_ik > 0)",
        (15, 36),
        14,
        INK,
    ))?;
    let pos: Vec<(i32, i32)> = lay.cells.iter().map(|&c| at(c, dx, top)).collect();

    // Branches: a straight segment on one row, otherwise an elbow that leaves the parent a
    // third of a column to its right, runs down, and goes across to the child.
    for (k, &(a, b)) in edges.iter().enumerate() {
        let (pa, pb) = if lay.parent[b] == Some(a) {
            (pos[a], pos[b])
        } else if lay.parent[a] == Some(b) {
            (pos[b], pos[a])
        } else {
            (pos[a], pos[b])
        };
        let pts = if pa.1 == pb.1 {
            vec![pa, pb]
        } else {
            let x = pa.0 + dx / 3;
            vec![pa, (x, pa.1), (x, pb.1), pb]
        };
        root.draw(&PathElement::new(pts.clone(), INK.stroke_width(2)))?;
        if k >= n_lines {
            let t = &net.transformers[k - n_lines];
            // Two overlapping circles on the branch's last segment.
            let from = pts[pts.len() - 2];
            let mid = ((from.0 + pb.0) / 2, pb.1);
            root.draw(&Circle::new((mid.0 - 5, mid.1), 8, WHITE.filled()))?;
            root.draw(&Circle::new((mid.0 + 5, mid.1), 8, WHITE.filled()))?;
            root.draw(&Circle::new((mid.0 - 5, mid.1), 8, XFMR.stroke_width(2)))?;
            root.draw(&Circle::new((mid.0 + 5, mid.1), 8, XFMR.stroke_width(2)))?;
            root.draw(&text(&t.name, (mid.0 - 18, mid.1 + 12), 11, XFMR))?;
        }
    }
    // Buses: a short bar and the name.
    for (b, p) in net.buses.iter().zip(&pos) {
        root.draw(&Rectangle::new(
            [(p.0 - 2, p.1 - 11), (p.0 + 2, p.1 + 11)],
            INK.filled(),
        ))?;
        root.draw(&text(&b.name, (p.0 + 6, p.1 - 24), 12, INK))?;
    }
    // Loads (a triangle under the bus) and capacitor banks (plates to its right).
    let mut below = vec![0i32; net.buses.len()];
    for l in &net.loads {
        let Some(b) = index(&l.bus) else { continue };
        let (x, y) = pos[b];
        let x = x - 10 * below[b];
        below[b] += 1;
        root.draw(&PathElement::new(
            vec![(x, y + 11), (x, y + 24)],
            LOAD.stroke_width(2),
        ))?;
        root.draw(&Polygon::new(
            vec![(x - 6, y + 24), (x + 6, y + 24), (x, y + 34)],
            LOAD.filled(),
        ))?;
    }
    for c in &net.capacitors {
        let Some(b) = index(&c.bus) else { continue };
        let (x, y) = pos[b];
        let cx = x + 16;
        root.draw(&PathElement::new(
            vec![(x, y + 6), (cx, y + 6), (cx, y + 22)],
            LOAD.stroke_width(2),
        ))?;
        for dy in [22, 27] {
            root.draw(&PathElement::new(
                vec![(cx - 7, y + dy), (cx + 7, y + dy)],
                LOAD.stroke_width(2),
            ))?;
        }
        root.draw(&text(&c.name, (cx + 9, y + 18), 11, LOAD))?;
    }
    // DGs: a circle above the bus (several at one bus side by side), named.
    let mut above = vec![0i32; net.buses.len()];
    let mut dg_pos = Vec::with_capacity(n_dg);
    for (d, &b) in net.dgs.iter().zip(&dg_bus) {
        let (x, y) = pos[b];
        let cx = x + 30 * above[b];
        above[b] += 1;
        let cy = y - 52;
        root.draw(&PathElement::new(
            vec![(x, y - 11), (cx, cy + 12)],
            DG.stroke_width(2),
        ))?;
        root.draw(&Circle::new((cx, cy), 12, WHITE.filled()))?;
        root.draw(&Circle::new((cx, cy), 12, DG.stroke_width(2)))?;
        root.draw(&text("~", (cx - 5, cy - 9), 16, DG))?;
        root.draw(&text(&d.name, (cx + 15, cy - 18), 13, DG))?;
        dg_pos.push((cx, cy));
    }
    // The communication graph: one dashed arc per linked pair.
    for i in 0..n_dg {
        for j in (i + 1)..n_dg {
            if !linked(graph, i, j) {
                continue;
            }
            let (a, b) = if dg_pos[i].0 <= dg_pos[j].0 {
                (dg_pos[i], dg_pos[j])
            } else {
                (dg_pos[j], dg_pos[i])
            };
            let a = (a.0, a.1 - 12);
            let b = (b.0, b.1 - 12);
            let d = (b.0 - a.0).abs().max((b.1 - a.1).abs());
            root.draw(&DashedPathElement::new(
                arc(a, b, bulge(d)),
                8,
                5,
                COMM.stroke_width(2),
            ))?;
        }
    }
    // Leaders: a box near the top over the DGs they pin, a dashed line to each.
    for (k, leader) in graph.leaders.iter().enumerate() {
        let pinned: Vec<(i32, i32)> = leader
            .pins
            .iter()
            .filter(|(_, g)| **g > 0.0)
            .filter_map(|(name, _)| graph.followers.iter().position(|f| f == name))
            .filter_map(|i| dg_pos.get(i).copied())
            .collect();
        if pinned.is_empty() {
            continue;
        }
        let x = pinned.iter().map(|p| p.0).sum::<i32>() / pinned.len() as i32;
        let label = format!("{} ({} Hz, {} V)", leader.name, leader.f_hz, leader.v);
        let w = 6 * label.chars().count() as i32 + 12;
        let y = 62 + 26 * (k as i32 % 3);
        let x0 = (x - w / 2).clamp(5, width - w - 5);
        for p in &pinned {
            root.draw(&DashedPathElement::new(
                vec![(x, y + 20), (p.0, p.1 - 12)],
                4,
                4,
                LEADER.stroke_width(2),
            ))?;
        }
        root.draw(&Rectangle::new([(x0, y), (x0 + w, y + 20)], WHITE.filled()))?;
        root.draw(&Rectangle::new(
            [(x0, y), (x0 + w, y + 20)],
            LEADER.stroke_width(2),
        ))?;
        root.draw(&text(&label, (x0 + 6, y + 6), 12, LEADER))?;
    }
    legend(&root, height, &text)?;
    root.present()?;
    Ok(())
}

/// Whether DGs `i` and `j` listen to each other in either direction.
fn linked(graph: &GraphConfig, i: usize, j: usize) -> bool {
    let a = |r: usize, c: usize| {
        graph
            .adjacency
            .get(r)
            .and_then(|row| row.get(c))
            .copied()
            .unwrap_or(0.0)
    };
    a(i, j) > 0.0 || a(j, i) > 0.0
}

/// How far an arc between two DGs `d` px apart bulges.
fn bulge(d: i32) -> f64 {
    20.0 + 0.22 * d as f64
}

fn legend<'a, DB: DrawingBackend, F>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    height: i32,
    text: &F,
) -> DrawResult
where
    DB::ErrorType: 'static,
    F: Fn(&str, (i32, i32), u32, RGBColor) -> Text<'a, (i32, i32), String>,
{
    let y = height - 40;
    let mut x = 15;
    root.draw(&PathElement::new(
        vec![(x, y), (x + 30, y)],
        INK.stroke_width(2),
    ))?;
    root.draw(&text("line", (x + 36, y - 7), 12, INK))?;
    x += 90;
    root.draw(&Circle::new((x, y), 7, XFMR.stroke_width(2)))?;
    root.draw(&Circle::new((x + 9, y), 7, XFMR.stroke_width(2)))?;
    root.draw(&text("transformer", (x + 22, y - 7), 12, INK))?;
    x += 120;
    root.draw(&Circle::new((x, y), 10, DG.stroke_width(2)))?;
    root.draw(&text(
        "DG (at its bus, through its coupling inductor)",
        (x + 16, y - 7),
        12,
        INK,
    ))?;
    x += 320;
    root.draw(&Polygon::new(
        vec![(x - 6, y - 5), (x + 6, y - 5), (x, y + 5)],
        LOAD.filled(),
    ))?;
    root.draw(&text("load", (x + 12, y - 7), 12, INK))?;
    x += 60;
    for dy in [-3, 2] {
        root.draw(&PathElement::new(
            vec![(x - 7, y + dy), (x + 7, y + dy)],
            LOAD.stroke_width(2),
        ))?;
    }
    root.draw(&text("capacitor", (x + 12, y - 7), 12, INK))?;
    Ok(())
}
