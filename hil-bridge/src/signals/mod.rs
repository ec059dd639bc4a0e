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

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::wire::Format;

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

/// A configuration error in a signal map, with the key and the reason.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SignalError {
    /// A name that is not a known signal.
    Unknown {
        /// `plant_to_controller[3]`.
        key: String,
        /// The name.
        name: String,
    },
    /// A known signal that travels the other way.
    WrongDirection {
        /// `plant_to_controller[3]`.
        key: String,
        /// The name.
        name: String,
        /// The list it was found in.
        direction: Direction,
    },
    /// The same name twice.
    Duplicate {
        /// Key of the second occurrence.
        key: String,
        /// The name.
        name: String,
        /// Slot of the first occurrence.
        first: usize,
    },
    /// More slots than the wire format carries.
    TooManySlots {
        /// `plant_to_controller`.
        key: String,
        /// Slots configured.
        slots: usize,
        /// Most the format allows.
        max: usize,
        /// The format.
        format: Format,
    },
    /// DG index above [`MAX_DG`].
    TooManyDgs {
        /// Key of the offending name.
        key: String,
        /// The DG index.
        dg: usize,
    },
    /// A signal the law (or the link) needs is absent.
    Missing {
        /// `plant_to_controller`.
        key: String,
        /// The missing name (`dg2.q`, `seq`).
        name: String,
    },
    /// The two directions address different numbers of DGs.
    DgCountMismatch {
        /// DGs in `plant_to_controller`.
        plant_to_controller: usize,
        /// DGs in `controller_to_plant`.
        controller_to_plant: usize,
    },
}

impl fmt::Display for SignalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SignalError::Unknown { key, name } => write!(
                f,
                "{key}: unknown signal {name:?} (known: seq, t_sim, echo_seq, mode, \
                 dgK.{{omega, v_od, p, q, omega_n, v_n, u_f, u_v}} with K in 1..={MAX_DG})"
            ),
            SignalError::WrongDirection {
                key,
                name,
                direction,
            } => write!(f, "{key}: signal {name:?} does not travel {direction}"),
            SignalError::Duplicate { key, name, first } => {
                write!(
                    f,
                    "{key}: duplicate signal {name:?} (first at slot {first})"
                )
            }
            SignalError::TooManySlots {
                key,
                slots,
                max,
                format,
            } => write!(
                f,
                "{key}: {slots} slots, format {format} carries at most {max}"
            ),
            SignalError::TooManyDgs { key, dg } => {
                write!(f, "{key}: DG index {dg} above the maximum {MAX_DG}")
            }
            SignalError::Missing { key, name } => write!(f, "{key}: missing signal {name:?}"),
            SignalError::DgCountMismatch {
                plant_to_controller,
                controller_to_plant,
            } => write!(
                f,
                "plant_to_controller addresses {plant_to_controller} DGs but \
                 controller_to_plant addresses {controller_to_plant}"
            ),
        }
    }
}

impl std::error::Error for SignalError {}

/// Serde form of a single map.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalMapConfig {
    /// Direction of the frames.
    pub direction: Direction,
    /// Names, slot 0 first.
    pub signals: Vec<String>,
}

/// A validated map for one direction: names resolved, no duplicates, every DG from 1 to
/// [`n_dg`](Self::n_dg) addressed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "SignalMapConfig", into = "SignalMapConfig")]
pub struct SignalMap {
    direction: Direction,
    signals: Vec<Signal>,
    n_dg: usize,
}

impl From<SignalMap> for SignalMapConfig {
    fn from(m: SignalMap) -> Self {
        SignalMapConfig {
            direction: m.direction,
            signals: m.signals.into_iter().map(|s| s.name).collect(),
        }
    }
}

impl TryFrom<SignalMapConfig> for SignalMap {
    type Error = SignalError;
    fn try_from(c: SignalMapConfig) -> Result<Self, SignalError> {
        SignalMap::new(c.direction, &c.signals)
    }
}

impl SignalMap {
    /// Validate a list of names (slot 0 first) for `direction`: unknown, wrong-direction and
    /// duplicate names and DG indices above [`MAX_DG`] are refused with their key.
    pub fn new<S: AsRef<str>>(direction: Direction, names: &[S]) -> Result<SignalMap, SignalError> {
        let prefix = direction.key();
        let mut signals: Vec<Signal> = Vec::with_capacity(names.len());
        let mut n_dg = 0;
        for (i, name) in names.iter().enumerate() {
            let name = name.as_ref();
            let key = || format!("{prefix}[{i}]");
            let sig = Signal::parse(name).ok_or_else(|| SignalError::Unknown {
                key: key(),
                name: name.to_owned(),
            })?;
            if !sig.quantity.allowed(direction) {
                return Err(SignalError::WrongDirection {
                    key: key(),
                    name: name.to_owned(),
                    direction,
                });
            }
            if let Some(dg) = sig.dg {
                let dg = usize::from(dg);
                if dg > MAX_DG {
                    return Err(SignalError::TooManyDgs { key: key(), dg });
                }
                n_dg = n_dg.max(dg);
            }
            if let Some(first) = signals.iter().position(|s| s.name == name) {
                return Err(SignalError::Duplicate {
                    key: key(),
                    name: name.to_owned(),
                    first,
                });
            }
            signals.push(sig);
        }
        Ok(SignalMap {
            direction,
            signals,
            n_dg,
        })
    }

    /// The default plant → controller order for `n_dg` DGs (clamped to [`MAX_DG`]):
    /// `seq, t_sim, echo_seq`, then per DG `omega, v_od, p, q, omega_n, v_n`.
    pub fn plant_to_controller_default(n_dg: usize) -> SignalMap {
        let mut names = vec!["seq".to_owned(), "t_sim".into(), "echo_seq".into()];
        for k in 1..=n_dg.min(MAX_DG) {
            for q in PLANT_DG {
                names.push(format!("dg{k}.{}", q.name()));
            }
        }
        SignalMap::new(Direction::PlantToController, &names)
            .unwrap_or_else(|_| unreachable!("default map is valid"))
    }

    /// The default controller → plant order for `n_dg` DGs (clamped to [`MAX_DG`]):
    /// `seq, echo_seq`, then per DG `u_f, u_v`, then `mode`.
    pub fn controller_to_plant_default(n_dg: usize) -> SignalMap {
        let mut names = vec!["seq".to_owned(), "echo_seq".into()];
        for k in 1..=n_dg.min(MAX_DG) {
            for q in CONTROLLER_DG {
                names.push(format!("dg{k}.{}", q.name()));
            }
        }
        names.push("mode".into());
        SignalMap::new(Direction::ControllerToPlant, &names)
            .unwrap_or_else(|_| unreachable!("default map is valid"))
    }

    /// Direction of the frames.
    pub const fn direction(&self) -> Direction {
        self.direction
    }

    /// Slots, slot 0 first.
    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }

    /// Number of slots.
    pub fn len(&self) -> usize {
        self.signals.len()
    }

    /// True if the map has no slot.
    pub fn is_empty(&self) -> bool {
        self.signals.is_empty()
    }

    /// Highest DG index addressed (0 if none).
    pub const fn n_dg(&self) -> usize {
        self.n_dg
    }

    /// Slot of a name. O(slots) with string compares: call at load, not in the cycle.
    pub fn slot_of(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    fn slot_q(&self, q: Quantity, dg: Option<u8>) -> Option<usize> {
        self.signals
            .iter()
            .position(|s| s.quantity == q && s.dg == dg)
    }

    fn require(&self, q: Quantity, dg: Option<u8>) -> Result<usize, SignalError> {
        self.slot_q(q, dg).ok_or_else(|| SignalError::Missing {
            key: self.direction.key().to_owned(),
            name: match dg {
                Some(k) => format!("dg{k}.{}", q.name()),
                None => q.name().to_owned(),
            },
        })
    }

    /// Refuse a map with more slots than `format` carries.
    pub fn check_format(&self, format: &Format) -> Result<(), SignalError> {
        let max = format.max_values();
        if self.len() > max {
            return Err(SignalError::TooManySlots {
                key: self.direction.key().to_owned(),
                slots: self.len(),
                max,
                format: *format,
            });
        }
        Ok(())
    }

    /// Resolve a plant → controller map: `seq` and, for every DG 1..=n_dg, all of
    /// `omega, v_od, p, q, omega_n, v_n` are required; `t_sim` and `echo_seq` are optional.
    pub fn plant_layout(&self) -> Result<PlantFrameLayout, SignalError> {
        self.expect_direction(Direction::PlantToController)?;
        let mut dg = heapless::Vec::new();
        for k in 1..=self.n_dg as u8 {
            let k = Some(k);
            let slots = DgSlots {
                omega: self.require(Quantity::Omega, k)?,
                v_od: self.require(Quantity::VOd, k)?,
                p: self.require(Quantity::P, k)?,
                q: self.require(Quantity::Q, k)?,
                omega_n: self.require(Quantity::OmegaN, k)?,
                v_n: self.require(Quantity::VN, k)?,
            };
            // n_dg ≤ MAX_DG was checked in `new`.
            let _ = dg.push(slots);
        }
        Ok(PlantFrameLayout {
            len: self.len(),
            seq: self.require(Quantity::Seq, None)?,
            t_sim: self.slot_q(Quantity::TSim, None),
            echo_seq: self.slot_q(Quantity::EchoSeq, None),
            dg,
        })
    }

    /// Resolve a controller → plant map: `seq` and, for every DG, `u_f, u_v` are required;
    /// `echo_seq` and `mode` are optional.
    pub fn controller_layout(&self) -> Result<ControllerFrameLayout, SignalError> {
        self.expect_direction(Direction::ControllerToPlant)?;
        let mut dg = heapless::Vec::new();
        for k in 1..=self.n_dg as u8 {
            let k = Some(k);
            let slots = DgCmdSlots {
                u_f: self.require(Quantity::UF, k)?,
                u_v: self.require(Quantity::UV, k)?,
            };
            let _ = dg.push(slots);
        }
        Ok(ControllerFrameLayout {
            len: self.len(),
            seq: self.require(Quantity::Seq, None)?,
            echo_seq: self.slot_q(Quantity::EchoSeq, None),
            mode: self.slot_q(Quantity::Mode, None),
            dg,
        })
    }

    fn expect_direction(&self, d: Direction) -> Result<(), SignalError> {
        if self.direction == d {
            return Ok(());
        }
        Err(SignalError::WrongDirection {
            key: self.direction.key().to_owned(),
            name: format!("<map of direction {}>", self.direction.key()),
            direction: d,
        })
    }
}

const PLANT_DG: [Quantity; 6] = [
    Quantity::Omega,
    Quantity::VOd,
    Quantity::P,
    Quantity::Q,
    Quantity::OmegaN,
    Quantity::VN,
];
const CONTROLLER_DG: [Quantity; 2] = [Quantity::UF, Quantity::UV];

#[inline]
fn get(values: &[f64], slot: usize) -> f64 {
    values.get(slot).copied().unwrap_or(f64::NAN)
}

#[inline]
fn put(out: &mut [f64], slot: usize, v: f64) {
    if let Some(d) = out.get_mut(slot) {
        *d = v;
    }
}

/// Slots of one DG's measurements in a plant → controller frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[allow(missing_docs)]
pub struct DgSlots {
    pub omega: usize,
    pub v_od: usize,
    pub p: usize,
    pub q: usize,
    pub omega_n: usize,
    pub v_n: usize,
}

/// One DG's measurements read from a frame.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
#[allow(missing_docs)]
pub struct DgMeasurement {
    pub omega: f64,
    pub v_od: f64,
    pub p: f64,
    pub q: f64,
    pub omega_n: f64,
    pub v_n: f64,
}

impl DgSlots {
    /// Read this DG's values (NaN for a slot past `values`, which a validated layout and a
    /// frame of `layout.len` values never produce). O(1), no allocation.
    #[inline]
    pub fn read(&self, values: &[f64]) -> DgMeasurement {
        DgMeasurement {
            omega: get(values, self.omega),
            v_od: get(values, self.v_od),
            p: get(values, self.p),
            q: get(values, self.q),
            omega_n: get(values, self.omega_n),
            v_n: get(values, self.v_n),
        }
    }
}

/// `echo_seq` of a plant frame sent before the plant took any controller frame.
pub const NO_ECHO: f64 = -1.0;

/// The sequence number an `echo_seq` slot value names: `None` for a negative value (−1 is
/// "no frame taken yet"), a fraction, or a value beyond `u32`. O(1).
#[inline]
pub fn echoed_seq(v: f64) -> Option<u32> {
    (v >= 0.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0).then_some(v as u32)
}

/// A plant → controller map resolved to slot indices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlantFrameLayout {
    /// Values per frame.
    pub len: usize,
    /// Slot of `seq`.
    pub seq: usize,
    /// Slot of `t_sim`, if mapped.
    pub t_sim: Option<usize>,
    /// Slot of `echo_seq`, if mapped.
    pub echo_seq: Option<usize>,
    /// Per DG, index 0 = `dg1`.
    pub dg: heapless::Vec<DgSlots, MAX_DG>,
}

impl PlantFrameLayout {
    /// `seq` as carried in its slot (saturating float → u32 conversion). O(1).
    #[inline]
    pub fn seq(&self, values: &[f64]) -> u32 {
        get(values, self.seq) as u32
    }

    /// `echo_seq`, if mapped and it names a frame ([`echoed_seq`]: not −1, "none taken
    /// yet"). O(1).
    #[inline]
    pub fn echo_seq(&self, values: &[f64]) -> Option<u32> {
        self.echo_seq.and_then(|s| echoed_seq(get(values, s)))
    }

    /// `t_sim`, if mapped. O(1).
    #[inline]
    pub fn t_sim(&self, values: &[f64]) -> Option<f64> {
        self.t_sim.map(|s| get(values, s))
    }
}

/// Slots of one DG's rates in a controller → plant frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[allow(missing_docs)]
pub struct DgCmdSlots {
    pub u_f: usize,
    pub u_v: usize,
}

/// A controller → plant map resolved to slot indices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ControllerFrameLayout {
    /// Values per frame.
    pub len: usize,
    /// Slot of `seq`.
    pub seq: usize,
    /// Slot of `echo_seq`, if mapped.
    pub echo_seq: Option<usize>,
    /// Slot of `mode`, if mapped.
    pub mode: Option<usize>,
    /// Per DG, index 0 = `dg1`.
    pub dg: heapless::Vec<DgCmdSlots, MAX_DG>,
}

impl ControllerFrameLayout {
    /// Fill `out` (at least `len` values) with one frame: `seq`, `echo_seq` and `mode` where
    /// mapped, and `(u_f, u_v)` per DG from `rates` (missing DGs get 0). O(slots), no
    /// allocation.
    pub fn write(&self, out: &mut [f64], seq: u32, echo_seq: u32, mode: f64, rates: &[(f64, f64)]) {
        put(out, self.seq, f64::from(seq));
        if let Some(s) = self.echo_seq {
            put(out, s, f64::from(echo_seq));
        }
        if let Some(s) = self.mode {
            put(out, s, mode);
        }
        for (i, slots) in self.dg.iter().enumerate() {
            let (u_f, u_v) = rates.get(i).copied().unwrap_or((0.0, 0.0));
            put(out, slots.u_f, u_f);
            put(out, slots.u_v, u_v);
        }
    }
}

/// Serde form of both maps, as in the `[signals]` table of a configuration.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalMapsConfig {
    /// Names of the plant → controller slots.
    pub plant_to_controller: Vec<String>,
    /// Names of the controller → plant slots.
    pub controller_to_plant: Vec<String>,
}

/// Both directions, validated together and resolved.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "SignalMapsConfig", into = "SignalMapsConfig")]
pub struct SignalMaps {
    plant: SignalMap,
    controller: SignalMap,
    plant_layout: PlantFrameLayout,
    controller_layout: ControllerFrameLayout,
}

impl From<SignalMaps> for SignalMapsConfig {
    fn from(m: SignalMaps) -> Self {
        let name = |s: &SignalMap| s.signals.iter().map(|s| s.name.clone()).collect();
        SignalMapsConfig {
            plant_to_controller: name(&m.plant),
            controller_to_plant: name(&m.controller),
        }
    }
}

impl TryFrom<SignalMapsConfig> for SignalMaps {
    type Error = SignalError;
    fn try_from(c: SignalMapsConfig) -> Result<Self, SignalError> {
        SignalMaps::new(
            SignalMap::new(Direction::PlantToController, &c.plant_to_controller)?,
            SignalMap::new(Direction::ControllerToPlant, &c.controller_to_plant)?,
        )
    }
}

impl SignalMaps {
    /// Join and resolve two maps; they must address the same number of DGs.
    pub fn new(plant: SignalMap, controller: SignalMap) -> Result<SignalMaps, SignalError> {
        let plant_layout = plant.plant_layout()?;
        let controller_layout = controller.controller_layout()?;
        if plant.n_dg != controller.n_dg {
            return Err(SignalError::DgCountMismatch {
                plant_to_controller: plant.n_dg,
                controller_to_plant: controller.n_dg,
            });
        }
        Ok(SignalMaps {
            plant,
            controller,
            plant_layout,
            controller_layout,
        })
    }

    /// Load from configuration and check against the link's format in one step: what a
    /// configuration loader calls (serde alone cannot know the format, so
    /// `Deserialize` checks everything but the slot limit).
    pub fn load(cfg: SignalMapsConfig, format: &Format) -> Result<SignalMaps, SignalError> {
        let maps = SignalMaps::try_from(cfg)?;
        maps.check_format(format)?;
        Ok(maps)
    }

    /// The default maps for `n_dg` DGs.
    pub fn default_for(n_dg: usize) -> SignalMaps {
        SignalMaps::new(
            SignalMap::plant_to_controller_default(n_dg),
            SignalMap::controller_to_plant_default(n_dg),
        )
        .unwrap_or_else(|_| unreachable!("default maps are valid"))
    }

    /// Refuse maps with more slots than `format` carries.
    pub fn check_format(&self, format: &Format) -> Result<(), SignalError> {
        self.plant.check_format(format)?;
        self.controller.check_format(format)
    }

    /// The plant → controller map.
    pub fn plant_to_controller(&self) -> &SignalMap {
        &self.plant
    }

    /// The controller → plant map.
    pub fn controller_to_plant(&self) -> &SignalMap {
        &self.controller
    }

    /// Resolved plant → controller layout.
    pub fn plant_layout(&self) -> &PlantFrameLayout {
        &self.plant_layout
    }

    /// Resolved controller → plant layout.
    pub fn controller_layout(&self) -> &ControllerFrameLayout {
        &self.controller_layout
    }

    /// Number of DGs.
    pub fn n_dg(&self) -> usize {
        self.plant.n_dg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults() {
        let p = SignalMap::plant_to_controller_default(2);
        let names: Vec<&str> = p.signals().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names[..10],
            [
                "seq",
                "t_sim",
                "echo_seq",
                "dg1.omega",
                "dg1.v_od",
                "dg1.p",
                "dg1.q",
                "dg1.omega_n",
                "dg1.v_n",
                "dg2.omega"
            ]
        );
        assert_eq!(p.len(), 15);
        assert_eq!(p.slot_of("dg2.v_od"), Some(10));
        assert_eq!(p.slot_of("dg3.v_od"), None);
        let c = SignalMap::controller_to_plant_default(2);
        let names: Vec<&str> = c.signals().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            ["seq", "echo_seq", "dg1.u_f", "dg1.u_v", "dg2.u_f", "dg2.u_v", "mode"]
        );
        let maps = SignalMaps::default_for(4);
        assert_eq!(maps.n_dg(), 4);
        let l = maps.plant_layout();
        assert_eq!((l.seq, l.t_sim, l.echo_seq), (0, Some(1), Some(2)));
        assert_eq!(l.dg[3].v_n, 3 + 6 * 3 + 5);
        assert_eq!(maps.controller_layout().mode, Some(10));
        assert_eq!(p.signals()[3].unit, "rad/s");
    }

    #[test]
    fn layouts_read_and_write() {
        let maps = SignalMaps::default_for(2);
        let l = maps.plant_layout();
        let v: Vec<f64> = (0..l.len).map(|i| i as f64).collect();
        assert_eq!(l.seq(&v), 0);
        assert_eq!(l.echo_seq(&v), Some(2));
        let m = l.dg[1].read(&v);
        assert_eq!((m.omega, m.v_n), (9.0, 14.0));
        let c = maps.controller_layout();
        let mut out = [f64::NAN; 7];
        c.write(&mut out, 7, 5, 1.0, &[(0.1, 0.2), (0.3, 0.4)]);
        assert_eq!(out, [7.0, 5.0, 0.1, 0.2, 0.3, 0.4, 1.0]);
    }

    fn p2c(names: &[&str]) -> Result<SignalMap, SignalError> {
        SignalMap::new(Direction::PlantToController, names)
    }

    #[test]
    fn refusals_carry_the_key() {
        let e = p2c(&["seq", "t_sim", "dg1.omgea"]).unwrap_err();
        assert_eq!(
            e,
            SignalError::Unknown {
                key: "plant_to_controller[2]".into(),
                name: "dg1.omgea".into()
            }
        );
        assert!(e
            .to_string()
            .starts_with("plant_to_controller[2]: unknown signal"));
        for bad in ["dg0.p", "dg01.p", "dg.p", "dg1", "p", "dg+1.p", "dg300.p"] {
            assert!(
                matches!(p2c(&[bad]), Err(SignalError::Unknown { .. })),
                "{bad}"
            );
        }
        assert_eq!(
            p2c(&["seq", "dg17.p"]).unwrap_err(),
            SignalError::TooManyDgs {
                key: "plant_to_controller[1]".into(),
                dg: 17
            }
        );
        assert_eq!(
            p2c(&["seq", "dg1.p", "dg1.p"]).unwrap_err(),
            SignalError::Duplicate {
                key: "plant_to_controller[2]".into(),
                name: "dg1.p".into(),
                first: 1
            }
        );
        assert_eq!(
            p2c(&["seq", "dg1.u_f"]).unwrap_err(),
            SignalError::WrongDirection {
                key: "plant_to_controller[1]".into(),
                name: "dg1.u_f".into(),
                direction: Direction::PlantToController
            }
        );
    }

    #[test]
    fn missing_dg_signal() {
        let mut names: Vec<String> = SignalMap::plant_to_controller_default(2)
            .signals()
            .iter()
            .map(|s| s.name.clone())
            .collect();
        names.retain(|n| n != "dg2.q");
        let m = SignalMap::new(Direction::PlantToController, &names).unwrap();
        assert_eq!(
            m.plant_layout().unwrap_err(),
            SignalError::Missing {
                key: "plant_to_controller".into(),
                name: "dg2.q".into()
            }
        );
        // dg1 absent entirely while dg2 present: dg1 signals are missing.
        let m = p2c(&[
            "seq",
            "dg2.omega",
            "dg2.v_od",
            "dg2.p",
            "dg2.q",
            "dg2.omega_n",
            "dg2.v_n",
        ])
        .unwrap();
        assert!(matches!(
            m.plant_layout(),
            Err(SignalError::Missing { name, .. }) if name == "dg1.omega"
        ));
        let m = p2c(&["t_sim"]).unwrap();
        assert!(matches!(
            m.plant_layout(),
            Err(SignalError::Missing { name, .. }) if name == "seq"
        ));
    }

    #[test]
    fn ten_dgs_fill_an_opal_frame_and_an_eleventh_is_refused_for_every_format() {
        let names = |m: &SignalMap| m.signals().iter().map(|s| s.name.clone()).collect();
        let cfg = |n| SignalMapsConfig {
            plant_to_controller: names(&SignalMap::plant_to_controller_default(n)),
            controller_to_plant: names(&SignalMap::controller_to_plant_default(n)),
        };
        let ten = SignalMap::plant_to_controller_default(MAX_DG);
        assert_eq!(ten.len(), 63);
        assert!(ten.check_format(&Format::OpalAsyncIp).is_ok());
        assert!(SignalMaps::load(cfg(10), &Format::OpalAsyncIp).is_ok());
        let mut eleven = cfg(10);
        eleven
            .plant_to_controller
            .extend(PLANT_DG.iter().map(|q| format!("dg11.{}", q.name())));
        for format in [Format::OpalAsyncIp, Format::VillasBinary] {
            let e = SignalMaps::load(eleven.clone(), &format).unwrap_err();
            assert!(matches!(e, SignalError::TooManyDgs { dg: 11, .. }), "{e:?}");
        }
    }

    #[test]
    fn serde_load() {
        let json = r#"{"plant_to_controller": ["seq","t_sim","echo_seq","dg1.omega","dg1.v_od",
            "dg1.p","dg1.q","dg1.omega_n","dg1.v_n"],
            "controller_to_plant": ["seq","echo_seq","dg1.u_f","dg1.u_v","mode"]}"#;
        let m: SignalMaps = serde_json::from_str(json).unwrap();
        assert_eq!(m, SignalMaps::default_for(1));
        let back = serde_json::to_string(&m).unwrap();
        let again: SignalMaps = serde_json::from_str(&back).unwrap();
        assert_eq!(again, m);
        let bad = json.replace("\"dg1.u_v\",", "");
        let e = serde_json::from_str::<SignalMaps>(&bad).unwrap_err();
        assert!(
            e.to_string()
                .contains("controller_to_plant: missing signal \"dg1.u_v\""),
            "{e}"
        );
        let one: SignalMap = serde_json::from_str(
            r#"{"direction":"controller-to-plant","signals":["seq","dg1.u_f","dg1.u_v"]}"#,
        )
        .unwrap();
        assert_eq!(one.controller_layout().unwrap().dg[0].u_v, 2);
    }
}
