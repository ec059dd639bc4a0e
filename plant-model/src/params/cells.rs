//! A plant made of copies of a cell: `count` copies of a base plant (the paper's 4-DG
//! microgrid, say) joined in a chain by tie lines, written as a compact plant file that the
//! loader expands (`scenarios/mesh16-plant.toml`, `scenarios/mesh64-plant.toml`):
//!
//! ```toml
//! [cells]
//! base = "paper-plant.toml"    # a shipped plant file (CELL_BASES)
//! count = 16                   # copies
//! [[cells.tie]]                # bus 2 of cell c to bus 2 of cell c + 1, c = 1 … count − 1
//! from_bus = 2
//! to_bus = 2
//! r_ohm = 0.23
//! l_h = 3.183098861837907e-4
//! ```
//!
//! Cell c (from 1) holds the base's elements with every bus reference moved by (c − 1)·n_bus;
//! its buses, lines, loads, capacitors and transformers are named `c<c>.<base name>`; its DGs
//! `DG<k>` with k = (c − 1)·n_dg + the base DG's position (DG k is follower `dg<k>` of the
//! matching scenario). The base's global values (step, settle, bands) are the plant's. A chain
//! of radial cells is radial, so the bus solve stays sparse (O(n_bus) per evaluation).

use serde::{Deserialize, Serialize};

use super::{invalid, BusRef, LineParams, PlantParams};
use crate::PlantError;

/// The shipped plant files a cell may be copied from, by file name.
pub const CELL_BASES: &[(&str, &str)] = &[
    ("paper-plant.toml", super::PAPER_PLANT_TOML),
    ("ieee34-plant.toml", super::IEEE34_PLANT_TOML),
];

/// A tie line between consecutive cells: `from_bus` of cell c to `to_bus` of cell c + 1 (bus
/// references of the base).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TieLine {
    /// A bus of the base, in cell c.
    pub from_bus: BusRef,
    /// A bus of the base, in cell c + 1.
    pub to_bus: BusRef,
    /// Series resistance [Ω].
    pub r_ohm: f64,
    /// Series inductance [H].
    pub l_h: f64,
}

/// The `[cells]` table of a plant file (module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cells {
    /// The base plant file, one of [`CELL_BASES`].
    pub base: String,
    /// Number of copies, ≥ 1.
    pub count: usize,
    /// The tie lines joining cell c to cell c + 1 (at least one when `count` > 1, or the
    /// network is not connected).
    #[serde(default)]
    pub tie: Vec<TieLine>,
}

/// A plant file holding only a `[cells]` table.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CellsFile {
    cells: Cells,
}

impl Cells {
    /// The `[cells]` table of `text`, if the file is one (a file with any other key is a plain
    /// plant file).
    pub(super) fn parse(text: &str) -> Result<Option<Cells>, PlantError> {
        let doc: toml::Table = toml::from_str(text).map_err(|e| PlantError::Toml(e.to_string()))?;
        if !doc.contains_key("cells") {
            return Ok(None);
        }
        let f: CellsFile = toml::from_str(text).map_err(|e| PlantError::Toml(e.to_string()))?;
        Ok(Some(f.cells))
    }

    /// The expanded plant (not yet validated as a whole). Errors name the `cells.*` key.
    pub fn expand(&self) -> Result<PlantParams, PlantError> {
        let text = CELL_BASES
            .iter()
            .find(|(n, _)| *n == self.base)
            .map(|(_, t)| *t)
            .ok_or_else(|| {
                let names: Vec<&str> = CELL_BASES.iter().map(|(n, _)| *n).collect();
                invalid(
                    "cells.base",
                    format!(
                        "`{}` is not a shipped plant ({})",
                        self.base,
                        names.join(", ")
                    ),
                )
            })?;
        let base = PlantParams::from_toml_str(text)?;
        if self.count == 0 {
            return Err(invalid("cells.count", "must be >= 1"));
        }
        if self.count > 1 && self.tie.is_empty() {
            return Err(invalid(
                "cells.tie",
                "none given: the cells would not be connected",
            ));
        }
        for (k, t) in self.tie.iter().enumerate() {
            for (key, r) in [("from_bus", &t.from_bus), ("to_bus", &t.to_bus)] {
                if base.bus_index(r).is_none() {
                    return Err(invalid(
                        format!("cells.tie[{k}].{key}"),
                        format!("{r} is not a bus of {}", self.base),
                    ));
                }
            }
        }
        Ok(replicate(&base, self.count, &self.tie))
    }
}

/// `count` copies of `base`, cell c + 1's `to_bus` tied to cell c's `from_bus` by each of
/// `tie` (module doc). Allocates; at load only.
pub fn replicate(base: &PlantParams, count: usize, tie: &[TieLine]) -> PlantParams {
    let nb = base.bus_count();
    let nd = base.dg.len();
    // Every reference becomes a number: the copies' buses are numbered cell after cell.
    let moved = |r: &BusRef, cell: usize| {
        BusRef::Number(cell * nb + base.bus_index(r).expect("validated base") + 1)
    };
    let named = |cell: usize, name: &str| format!("c{}.{name}", cell + 1);
    let mut p = PlantParams {
        n_bus: if base.bus.is_empty() { nb * count } else { 0 },
        dg: Vec::with_capacity(nd * count),
        bus: Vec::with_capacity(base.bus.len() * count),
        line: Vec::new(),
        transformer: Vec::new(),
        load: Vec::new(),
        capacitor: Vec::new(),
        ..base.clone()
    };
    for c in 0..count {
        p.bus.extend(base.bus.iter().map(|b| super::BusParams {
            name: named(c, &b.name),
            ..b.clone()
        }));
        p.dg.extend(base.dg.iter().enumerate().map(|(i, d)| super::DgParams {
            name: format!("DG{}", c * nd + i + 1),
            bus: moved(&d.bus, c),
            ..d.clone()
        }));
        p.line.extend(base.line.iter().map(|l| LineParams {
            name: named(c, &l.name),
            from_bus: moved(&l.from_bus, c),
            to_bus: moved(&l.to_bus, c),
            ..l.clone()
        }));
        p.transformer
            .extend(base.transformer.iter().map(|t| super::TransformerParams {
                name: named(c, &t.name),
                from_bus: moved(&t.from_bus, c),
                to_bus: moved(&t.to_bus, c),
                ..t.clone()
            }));
        p.load.extend(base.load.iter().map(|l| super::LoadParams {
            name: named(c, &l.name),
            bus: moved(&l.bus, c),
            ..l.clone()
        }));
        p.capacitor
            .extend(base.capacitor.iter().map(|k| super::CapacitorParams {
                name: named(c, &k.name),
                bus: moved(&k.bus, c),
                ..k.clone()
            }));
        if c > 0 {
            for (k, t) in tie.iter().enumerate() {
                p.line.push(LineParams {
                    name: format!("tie{}-{}.{}", c, c + 1, k + 1),
                    from_bus: moved(&t.from_bus, c - 1),
                    to_bus: moved(&t.to_bus, c),
                    r_ohm: t.r_ohm,
                    l_h: t.l_h,
                });
            }
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_cells_are_the_paper_cell_sixteen_times_in_a_chain() {
        let paper = PlantParams::paper_4dg();
        let p = PlantParams::from_toml_str(crate::MESH64_PLANT_TOML).unwrap();
        assert_eq!((p.dg.len(), p.bus_count(), p.load.len()), (64, 64, 32));
        assert_eq!(p.line.len(), 16 * 3 + 15);
        assert_eq!(p.dg[37].name, "DG38");
        assert_eq!(p.dg[37].bus, BusRef::Number(38));
        assert_eq!(
            (p.dg[37].kpc, p.dg[37].v_n0_v),
            (paper.dg[1].kpc, paper.dg[1].v_n0_v)
        );
        let tie = p.line.iter().find(|l| l.name == "tie3-4.1").unwrap();
        assert_eq!(
            (&tie.from_bus, &tie.to_bus),
            (&BusRef::Number(10), &BusRef::Number(14))
        );
        assert_eq!(p.bus[12].name, "c4.1");
        assert_eq!(p.step_s, paper.step_s);
        assert!(crate::Plant::new(&p).unwrap().sparse_bus_solve());
    }

    #[test]
    fn a_bad_cells_table_names_its_key() {
        let tie = "[[cells.tie]]\nfrom_bus = 4\nto_bus = 1\nr_ohm = 0.2\nl_h = 1e-4\n";
        for (text, key) in [
            (
                format!("[cells]\nbase = \"x.toml\"\ncount = 2\n{tie}"),
                "cells.base",
            ),
            (
                format!("[cells]\nbase = \"paper-plant.toml\"\ncount = 0\n{tie}"),
                "cells.count",
            ),
            (
                "[cells]\nbase = \"paper-plant.toml\"\ncount = 2\n".into(),
                "cells.tie",
            ),
            (
                format!(
                    "[cells]\nbase = \"paper-plant.toml\"\ncount = 2\n{}",
                    tie.replace("= 4", "= 9")
                ),
                "cells.tie[0].from_bus",
            ),
        ] {
            match PlantParams::from_toml_str(&text) {
                Err(PlantError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
