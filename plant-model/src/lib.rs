//! `plant-model`: the averaged inverter-based microgrid that stands in for the OPAL-RT OP5650.
//!
//! * [`PlantParams`] — the serde schema of `scenarios/paper-plant.toml`, validated on load;
//!   [`PlantParams::paper_4dg`] is the 4-DG microgrid of Bidram et al. at 60 Hz with the paper's
//!   droop gains.
//! * [`Plant`] — N DGs with 13 averaged states each (Pogaku et al. 2007), lines, transformers,
//!   loads and capacitor banks (the 4-DG microgrid, or a radial feeder such as
//!   [`PlantParams::ieee34`]), the bus voltages solved algebraically (no virtual resistor, see [`network`]), integrated by
//!   fixed-step RK4 ([`solver`]). The secondary controller talks to it through
//!   [`Plant::set_rates`] (ω̇_n = ū_f, V̇_n = ū_v, paper eqs 3–4) and [`Plant::measure`].
//!
//! See `docs/plant.md` for the equations, the step-size argument and the measured figures.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod actuation;
pub mod attack;
pub mod dg;
mod error;
pub mod network;
pub mod params;
mod plant;
pub mod solver;

pub use error::PlantError;
pub use params::{
    DgParams, LineParams, LoadParams, PlantParams, IEEE34_PLANT_TOML, MESH16_PLANT_TOML,
    MESH64_PLANT_TOML, PAPER_PLANT_TOML,
};
pub use plant::{DgMeasurement, Plant, PowerBalance};
pub use solver::{Rk4, System};
