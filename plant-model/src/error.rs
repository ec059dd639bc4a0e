//! The one error type of the plant: configuration errors name the key and the reason;
//! run-time errors carry the numbers.

use thiserror::Error;

/// Everything that can go wrong in `plant-model`. Configuration problems are reported when the
/// parameters are loaded or the plant is built; run-time problems by [`crate::Plant::advance`].
#[derive(Clone, Debug, Error, PartialEq)]
pub enum PlantError {
    /// The TOML text did not parse into [`crate::PlantParams`] (message from `toml`, with its
    /// line and key).
    #[error("plant parameters: {0}")]
    Toml(String),
    /// A parameter is out of range or inconsistent. `key` is its path in the TOML
    /// (e.g. `dg[2].kpc`, 0-based array index), `reason` says what is wrong.
    #[error("plant parameter `{key}`: {reason}")]
    Invalid {
        /// The key's path in the TOML (`dg[2].kpc`).
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `dt` is not an integer multiple of the fixed step `h` (relative tolerance 1e-9).
    #[error("dt = {dt} s is not an integer multiple of the plant step h = {h} s")]
    StepMismatch {
        /// The interval asked for [s].
        dt: f64,
        /// The plant's fixed step [s].
        h: f64,
    },
    /// A slice passed to `set_rates`/`set_setpoints`/`measure` has the wrong length.
    #[error("{what}: expected {expected} entries (one per DG), got {got}")]
    Length {
        /// The argument (e.g. `u_f`).
        what: &'static str,
        /// Entries expected: the number of DGs.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A rate or setpoint given to the plant was NaN or infinite; it was not applied.
    #[error("non-finite {what} for DG {dg} (index from 0): {value}")]
    NonFiniteInput {
        /// The argument (e.g. `u_f`).
        what: &'static str,
        /// The DG, 0-based.
        dg: usize,
        /// The value refused.
        value: f64,
    },
    /// A state became NaN or infinite during integration (the model blew up); the plant is
    /// poisoned and every later `advance` returns this error again.
    #[error("state {index} ({name}) became non-finite at t = {t} s")]
    NonFinite {
        /// Plant time at the end of the step where it appeared [s].
        t: f64,
        /// Index into the plant's state vector.
        index: usize,
        /// The state's name ([`crate::dg::NAMES`], or `branch i_d` / `branch i_q` for a line or
        /// load current).
        name: &'static str,
    },
}
