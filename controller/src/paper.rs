//! The paper scenario's `[law]` and `[graph]` tables for the unit tests, read from
//! `scenarios/paper.toml`: the paper's values exist there only (the firmware itself is given
//! its configuration by the caller).

use crate::graph::GraphConfig;
use crate::law::LawConfig;

fn table(key: &str) -> toml::Value {
    let doc: toml::Table = toml::from_str(include_str!("../../scenarios/paper.toml"))
        .expect("scenarios/paper.toml parses");
    doc[key].clone()
}

/// The paper's law (resilient, implicit, delay-aware, the paper's gains).
pub(crate) fn law() -> LawConfig {
    table("law")
        .try_into()
        .expect("[law] of the paper scenario")
}

/// The paper's communication graph (𝒜, leaders 5 and 6 pinned to DG1 and DG3).
pub(crate) fn graph() -> GraphConfig {
    table("graph")
        .try_into()
        .expect("[graph] of the paper scenario")
}
