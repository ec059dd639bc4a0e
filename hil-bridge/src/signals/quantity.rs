//! What a slot carries: the [`Quantity`] behind a name, and a parsed name ([`Signal`]).

use serde::Serialize;

use super::Direction;

/// The quantity a slot carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Sender's frame sequence number.
    Seq,
    /// Simulation time of the plant.
    TSim,
    /// Last `seq` received from the other side (round-trip measurement).
    EchoSeq,
    /// Controller mode word (0 normal, others per controller docs).
    Mode,
    /// DG angular frequency ω_i.
    Omega,
    /// DG d-axis output voltage v_odi.
    VOd,
    /// DG active power P_i.
    P,
    /// DG reactive power Q_i.
    Q,
    /// DG frequency setpoint ω_ni.
    OmegaN,
    /// DG voltage setpoint V_ni.
    VN,
    /// Frequency rate u_fi = ω̇_ni.
    UF,
    /// Voltage rate u_vi = V̇_ni.
    UV,
}

impl Quantity {
    const ALL: [Quantity; 12] = [
        Quantity::Seq,
        Quantity::TSim,
        Quantity::EchoSeq,
        Quantity::Mode,
        Quantity::Omega,
        Quantity::VOd,
        Quantity::P,
        Quantity::Q,
        Quantity::OmegaN,
        Quantity::VN,
        Quantity::UF,
        Quantity::UV,
    ];

    /// Name in a map: the whole name for global quantities, the part after `dgK.` otherwise.
    pub const fn name(self) -> &'static str {
        match self {
            Quantity::Seq => "seq",
            Quantity::TSim => "t_sim",
            Quantity::EchoSeq => "echo_seq",
            Quantity::Mode => "mode",
            Quantity::Omega => "omega",
            Quantity::VOd => "v_od",
            Quantity::P => "p",
            Quantity::Q => "q",
            Quantity::OmegaN => "omega_n",
            Quantity::VN => "v_n",
            Quantity::UF => "u_f",
            Quantity::UV => "u_v",
        }
    }

    /// SI unit, for `resync opal-map`.
    pub const fn unit(self) -> &'static str {
        match self {
            Quantity::Seq | Quantity::EchoSeq | Quantity::Mode => "-",
            Quantity::TSim => "s",
            Quantity::Omega | Quantity::OmegaN => "rad/s",
            Quantity::VOd | Quantity::VN => "V",
            Quantity::P => "W",
            Quantity::Q => "var",
            Quantity::UF => "rad/s^2",
            Quantity::UV => "V/s",
        }
    }

    /// True for per-DG quantities (`dgK.name`).
    pub const fn per_dg(self) -> bool {
        !matches!(
            self,
            Quantity::Seq | Quantity::TSim | Quantity::EchoSeq | Quantity::Mode
        )
    }

    /// True if the quantity may appear in a frame travelling `d`.
    pub const fn allowed(self, d: Direction) -> bool {
        match self {
            Quantity::Seq | Quantity::EchoSeq => true,
            Quantity::TSim
            | Quantity::Omega
            | Quantity::VOd
            | Quantity::P
            | Quantity::Q
            | Quantity::OmegaN
            | Quantity::VN => matches!(d, Direction::PlantToController),
            Quantity::Mode | Quantity::UF | Quantity::UV => {
                matches!(d, Direction::ControllerToPlant)
            }
        }
    }

    fn global(name: &str) -> Option<Quantity> {
        Quantity::ALL
            .into_iter()
            .find(|q| !q.per_dg() && q.name() == name)
    }

    fn of_dg(name: &str) -> Option<Quantity> {
        Quantity::ALL
            .into_iter()
            .find(|q| q.per_dg() && q.name() == name)
    }
}

/// One slot of a map.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Signal {
    /// Name as configured (`dg2.v_od`).
    pub name: String,
    /// What it carries.
    pub quantity: Quantity,
    /// 1-based DG index for per-DG quantities.
    pub dg: Option<u8>,
    /// SI unit.
    pub unit: &'static str,
}

impl Signal {
    /// Parse a name. `None` if it names nothing we know.
    pub fn parse(name: &str) -> Option<Signal> {
        let (quantity, dg) = if let Some(q) = Quantity::global(name) {
            (q, None)
        } else {
            let rest = name.strip_prefix("dg")?;
            let (idx, q) = rest.split_once('.')?;
            if idx.starts_with('0') || !idx.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            let k: u8 = idx.parse().ok()?;
            (Quantity::of_dg(q)?, Some(k))
        };
        Some(Signal {
            name: name.to_owned(),
            quantity,
            dg,
            unit: quantity.unit(),
        })
    }
}

/// The per-DG quantities of a plant → controller frame, in the default order.
pub(super) const PLANT_DG: [Quantity; 6] = [
    Quantity::Omega,
    Quantity::VOd,
    Quantity::P,
    Quantity::Q,
    Quantity::OmegaN,
    Quantity::VN,
];
/// The per-DG quantities of a controller → plant frame, in the default order.
pub(super) const CONTROLLER_DG: [Quantity; 2] = [Quantity::UF, Quantity::UV];
