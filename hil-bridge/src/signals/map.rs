//! The validated signal maps ([`SignalMap`] per direction, [`SignalMaps`] for both), their
//! configuration forms and the [`SignalError`]s of loading.

use core::fmt;

use serde::{Deserialize, Serialize};

use super::layout::{ControllerFrameLayout, DgCmdSlots, DgSlots, PlantFrameLayout};
use super::quantity::{Quantity, Signal, CONTROLLER_DG, PLANT_DG};
use super::{Direction, MAX_DG};
use crate::wire::Format;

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

impl SignalError {
    /// The configuration key the error names (`plant_to_controller[4]`, `controller_to_plant`;
    /// `""` for a mismatch between the two lists), relative to the `[signals]` table.
    pub fn key(&self) -> &str {
        match self {
            SignalError::Unknown { key, .. }
            | SignalError::WrongDirection { key, .. }
            | SignalError::Duplicate { key, .. }
            | SignalError::TooManySlots { key, .. }
            | SignalError::TooManyDgs { key, .. }
            | SignalError::Missing { key, .. } => key,
            SignalError::DgCountMismatch { .. } => "",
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

    /// Resolve a plant → controller map: `seq` and, for every DG 1..=n_dg, what the law reads
    /// (`omega, v_od, omega_n, v_n`) are required; `t_sim`, `echo_seq` and each DG's `p`, `q`
    /// (reported only, NaN in the row when absent) are optional.
    pub fn plant_layout(&self) -> Result<PlantFrameLayout, SignalError> {
        self.expect_direction(Direction::PlantToController)?;
        let mut dg = heapless::Vec::new();
        for k in 1..=self.n_dg as u8 {
            let k = Some(k);
            let slots = DgSlots {
                omega: self.require(Quantity::Omega, k)?,
                v_od: self.require(Quantity::VOd, k)?,
                p: self.slot_q(Quantity::P, k),
                q: self.slot_q(Quantity::Q, k),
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
        names.retain(|n| n != "dg2.v_od");
        let m = SignalMap::new(Direction::PlantToController, &names).unwrap();
        assert_eq!(
            m.plant_layout().unwrap_err(),
            SignalError::Missing {
                key: "plant_to_controller".into(),
                name: "dg2.v_od".into()
            }
        );
        // P and Q are reported, not read by the law: a map without them is complete.
        names.push("dg2.v_od".into());
        names.retain(|n| n != "dg2.q" && n != "dg1.p");
        let l = SignalMap::new(Direction::PlantToController, &names)
            .unwrap()
            .plant_layout()
            .unwrap();
        assert_eq!((l.dg[0].p, l.dg[1].q), (None, None));
        assert!(l.dg[1].read(&[0.0; 15]).q.is_nan());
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
