//! Signal maps: which named value sits in which slot of a frame, per direction.
//!
//! A map is a list of names, slot 0 first, loaded from configuration:
//!
//! ```toml
//! [signals]
//! plant_to_controller = ["seq", "t_sim", "echo_seq", "dg1.omega", "dg1.v_od", "dg1.p", "dg1.q",
//!                        "dg1.omega_n", "dg1.v_n"]
//! controller_to_plant = ["seq", "echo_seq", "dg1.u_f", "dg1.u_v", "mode"]
//! ```
//!
//! Names are resolved **once, at load**, into index layouts ([`PlantFrameLayout`],
//! [`ControllerFrameLayout`]) that the cycle uses without string work. Loading refuses, with
//! the key (`plant_to_controller[4]`) and the reason: unknown names, names of the other
//! direction, duplicates, more slots than the wire format allows, DG indices with gaps or
//! above [`MAX_DG`], and a DG missing a signal the law needs.
//!
//! Loading allocates (names, `Vec`s); the layouts are `heapless` and their accessors are
//! O(1), allocation-free.
//!
//! Three private parts, everything re-exported here (`hil_bridge::signals::X` is the one path):
//! `quantity` (what a name means: [`Quantity`], [`Signal`]), `map` (the validated maps, their
//! configuration forms and [`SignalError`]) and `layout` (the resolved slot indices the cycle
//! reads and writes).

use core::fmt;

use serde::{Deserialize, Serialize};

mod layout;
mod map;
mod quantity;

pub use layout::{
    echoed_seq, slot_u32, ControllerFrameLayout, DgCmdSlots, DgMeasurement, DgSlots,
    PlantFrameLayout, NO_ECHO,
};
pub use map::{SignalError, SignalMap, SignalMapConfig, SignalMaps, SignalMapsConfig};
pub use quantity::{Quantity, Signal};

/// Most DGs one map — and so one firmware instance — may serve: the default plant frame carries
/// `seq, t_sim, echo_seq` and six values per DG, and must fit the 64 values of an opal-asyncip
/// frame (3 + 6·10 = 63 ≤ 64). The firmware sizes its per-cycle arrays and its telemetry row by
/// it, so the whole crate stack has this one limit.
pub const MAX_DG: usize = 10;

/// Which way a frame travels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// OP5650 (or twin) → controller: measurements.
    PlantToController,
    /// Controller → OP5650: secondary-control rates.
    ControllerToPlant,
}

impl Direction {
    /// The configuration key of this direction's list.
    pub const fn key(self) -> &'static str {
        match self {
            Direction::PlantToController => "plant_to_controller",
            Direction::ControllerToPlant => "controller_to_plant",
        }
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::PlantToController => "plant→controller",
            Direction::ControllerToPlant => "controller→plant",
        })
    }
}
