//! `resync plant`: export a scenario's plant — `network.json`, `steady.json`, `network.dss` and
//! `single-line.png` (the modules of [`crate::export`]) — for a lab to rebuild the network in its
//! own tool and check it against OpenDSS (`tests/python/opendss_check.py`).

use crate::exit::Status;
use crate::export::{diagram, dss, network::Network, steady};
use crate::scenario::Scenario;
use anyhow::Context;
use std::path::{Path, PathBuf};

/// The files `resync plant` writes into its `--out` directory.
pub const FILES: [&str; 4] = [
    "network.json",
    "steady.json",
    "network.dss",
    "single-line.png",
];

#[derive(clap::Args, Clone, Debug)]
pub struct PlantArgs {
    /// `paper` (embedded), another embedded scenario, or a scenario TOML file.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Output directory (made if missing).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Pretty JSON with a final newline.
fn json<T: serde::Serialize>(v: &T) -> anyhow::Result<String> {
    Ok(serde_json::to_string_pretty(v)? + "\n")
}

/// `resync plant`.
pub fn run(a: &PlantArgs) -> anyhow::Result<Status> {
    let s = Scenario::load(&a.scenario)?;
    let net = Network::from_params(&s.name, &s.plant)
        .with_context(|| format!("scenario `{}`: plant", a.scenario))?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let st =
        steady::settle(&s.plant, &net).with_context(|| format!("scenario `{}`", a.scenario))?;
    let script = dss::script(&net, &st).with_context(|| format!("scenario `{}`", a.scenario))?;
    write(&a.out.join(FILES[0]), &json(&net)?)?;
    write(&a.out.join(FILES[1]), &json(&st)?)?;
    write(&a.out.join(FILES[2]), &script)?;
    let png = a.out.join(FILES[3]);
    diagram::draw(&png, &net, &s.graph)
        .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", png.display()))?;
    outln!("{}: {}", s.name, net.element_counts())?;
    let (lo, hi) = st
        .buses
        .0
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), (_, b)| {
            (l.min(b.v_pu), h.max(b.v_pu))
        });
    outln!(
        "steady state (secondary control off, {:.1} s after the settle): f {:.5} Hz, bus |V| {:.4}–{:.4} pu, ΣP_DG {:.1} kW = loads {:.1} + series {:.2} + coupling {:.2} kW",
        st.extra_settle_s,
        st.f_hz,
        lo,
        hi,
        st.power.dg_w / 1e3,
        st.power.load_w / 1e3,
        st.power.series_w / 1e3,
        st.power.coupling_w / 1e3
    )?;
    for f in FILES {
        outln!("wrote {}", a.out.join(f).display())?;
    }
    Ok(Status::Ok)
}
