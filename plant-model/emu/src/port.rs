//! A [`Port`]: one UDP link of the emulator and the plant DGs it carries — the single link
//! carrying every DG, or, with one link per DG, one of N links carrying one DG each. A port
//! owns its link, its two frame layouts, its buffers, its protocol state (the last seq taken,
//! the lockstep period it is ready for, its model-side watchdog) and its counters.

use std::net::SocketAddr;
use std::ops::Range;
use std::time::Instant;

use hil_bridge::link::{Link, LinkConfig, MAX_LINK_VALUES};
use hil_bridge::signals::{ControllerFrameLayout, PlantFrameLayout, SignalMap, SignalMaps};
use hil_bridge::wire::Format;

use crate::report::PortReport;
use crate::{EmuConfig, EmuError};

/// The ports `cfg` asks for: the single `link` carrying all DGs under the configured (or
/// default) maps, or one port per DG from `per_dg_links` (port i: DG i + 1 under the 1-DG
/// maps, `dev_id = i + 1`). Expects [`EmuConfig::check_per_dg_links`] passed.
pub(crate) fn open_ports(cfg: &EmuConfig) -> Result<Vec<Port>, EmuError> {
    let n = cfg.plant.dg.len();
    let Some(links) = &cfg.per_dg_links else {
        let pmap = cfg
            .plant_map
            .clone()
            .unwrap_or_else(|| SignalMap::plant_to_controller_default(n));
        let cmap = cfg
            .controller_map
            .clone()
            .unwrap_or_else(|| SignalMap::controller_to_plant_default(n));
        let maps = SignalMaps::new(pmap, cmap)?;
        return Ok(vec![Port::open(&cfg.link, cfg.dev_id, &maps, 0..n)?]);
    };
    let maps = SignalMaps::new(
        SignalMap::plant_to_controller_default(1),
        SignalMap::controller_to_plant_default(1),
    )?;
    let mut ports = Vec::with_capacity(links.len());
    for (i, link) in links.iter().enumerate() {
        // check_per_dg_links refused DG counts beyond an i16.
        let dev_id = i16::try_from(i + 1).unwrap_or(i16::MAX);
        ports.push(Port::open(link, dev_id, &maps, i..i + 1)?);
    }
    Ok(ports)
}

/// One link and the DGs it carries. See the module doc.
pub(crate) struct Port {
    pub(crate) link: Link,
    pub(crate) plant_layout: PlantFrameLayout,
    pub(crate) ctrl_layout: ControllerFrameLayout,
    /// Received controller values (capacity: see [`Port::open`]).
    pub(crate) rx: Box<[f64]>,
    /// Plant frame being sent.
    pub(crate) tx: Box<[f64]>,
    /// Last frame sent (lockstep duplicate answers).
    pub(crate) last_tx: Box<[f64]>,
    /// The plant DGs this port carries (indices into the plant's DGs, in the maps' order).
    pub(crate) dgs: Range<usize>,
    /// Plant frames sent (the next plant `seq`).
    pub(crate) sent: u64,
    /// Seq of the last valid controller frame taken.
    pub(crate) last_seq: Option<u32>,
    /// Lockstep: seq of the last frame that advanced the plant.
    pub(crate) last_advanced: Option<u32>,
    /// Lockstep: a run or fail-safe frame was taken for the coming period.
    pub(crate) ready: bool,
    /// Lockstep: the link's duplicate count already answered.
    pub(crate) dup_seen: u64,
    /// Lockstep: when the last valid frame or duplicate came (wall time; the reported-only
    /// watchdog).
    pub(crate) heard: Instant,
    /// Realtime: periods since the last valid frame; `None` before the first (the watchdog is
    /// not armed).
    pub(crate) since: Option<u64>,
    /// The model-side watchdog fired and no valid frame came since.
    pub(crate) tripped: bool,
    /// The held rates are zero by command (realtime: sync / fail-safe; lockstep: the frame
    /// taken for the coming period is a fail-safe).
    pub(crate) zero_cmd: bool,
    pub(crate) report: PortReport,
}

impl Port {
    /// Bind the link of `cfg` (its `dev_id` replaced by `dev_id`, echo and seq slots from the
    /// maps where unset) for the plant DGs `dgs`, and allocate the buffers. The maps must
    /// address exactly `dgs.len()` DGs.
    pub(crate) fn open(
        cfg: &LinkConfig,
        dev_id: i16,
        maps: &SignalMaps,
        dgs: Range<usize>,
    ) -> Result<Port, EmuError> {
        maps.check_format(&cfg.format)?;
        if maps.n_dg() != dgs.len() {
            return Err(EmuError::DgCount {
                maps: maps.n_dg(),
                plant: dgs.len(),
            });
        }
        let plant_layout = maps.plant_layout().clone();
        let ctrl_layout = maps.controller_layout().clone();
        let mut link_cfg = cfg.clone();
        link_cfg.dev_id = dev_id;
        if link_cfg.echo_slot.is_none() {
            link_cfg.echo_slot = ctrl_layout.echo_seq;
        }
        if link_cfg.seq_slot.is_none() {
            link_cfg.seq_slot = Some(ctrl_layout.seq);
        }
        link_cfg.rx_ints = ctrl_layout.int_slots();
        link_cfg.tx_ints = plant_layout.int_slots();
        // A restarted controller is answered at once: in lockstep it repeats its first number
        // until answered, so a confirming run could never form (hil_bridge::seq).
        link_cfg.confirm_restart = false;
        let link = Link::open(&link_cfg)?;
        // Raw frames decode exactly the map's count; the others get room for any legal frame,
        // so a too-long frame reaches us and is counted as a wrong length.
        let rx_cap = match cfg.format {
            Format::Raw { .. } => ctrl_layout.len,
            f => f.max_values().min(MAX_LINK_VALUES).max(ctrl_layout.len),
        };
        let report = PortReport::new(dgs.start + 1, link.local_addr().ok(), link.stats());
        Ok(Port {
            rx: vec![0.0; rx_cap].into_boxed_slice(),
            tx: vec![0.0; plant_layout.len].into_boxed_slice(),
            last_tx: vec![0.0; plant_layout.len].into_boxed_slice(),
            link,
            plant_layout,
            ctrl_layout,
            dgs,
            sent: 0,
            last_seq: None,
            last_advanced: None,
            ready: false,
            dup_seen: 0,
            heard: Instant::now(),
            since: None,
            tripped: false,
            zero_cmd: true,
            report,
        })
    }

    /// The bound local address.
    pub(crate) fn local_addr(&self) -> Option<SocketAddr> {
        self.report.local_addr
    }

    /// Duplicate controller frames the link counted so far. O(1).
    pub(crate) fn duplicates(&self) -> u64 {
        self.link.stats().seq.duplicated
    }

    /// The port's report as the run ends: its counters with the link's, the frames sent, the
    /// last seq taken and the watchdog's state filled in. O(1).
    pub(crate) fn finish(&mut self) -> &PortReport {
        let r = &mut self.report;
        r.frames_sent = self.sent;
        r.last_controller_seq = self.last_seq;
        r.watchdog_tripped_at_exit = self.tripped;
        r.link = self.link.stats();
        r
    }
}
