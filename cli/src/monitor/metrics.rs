//! `/metrics`: the monitor's [`State`] in the Prometheus text exposition format (version
//! 0.0.4): every family with its `# HELP` and `# TYPE` lines, names `resync_…` with the unit in
//! the name (seconds, hertz, volts, watts, vars; `_total` for counters). Every name is listed
//! in `docs/monitoring.md`.

use super::state::{DgPoint, State, WATCHDOG_STATES};
use std::fmt::Write;

/// The content type of the text format.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// Quantiles of the latency summaries.
const QUANTILES: [f64; 3] = [0.5, 0.99, 0.999];

/// A writer of metric families.
struct Out<'a>(&'a mut String);

impl Out<'_> {
    fn family(&mut self, name: &str, kind: &str, help: &str) {
        let _ = writeln!(self.0, "# HELP {name} {help}");
        let _ = writeln!(self.0, "# TYPE {name} {kind}");
    }

    fn sample(&mut self, name: &str, labels: &[(&str, &str)], v: f64) {
        self.0.push_str(name);
        if !labels.is_empty() {
            self.0.push('{');
            for (i, (k, val)) in labels.iter().enumerate() {
                if i > 0 {
                    self.0.push(',');
                }
                // Label values here are names of ours: no quote, backslash or newline.
                let _ = write!(self.0, "{k}=\"{val}\"");
            }
            self.0.push('}');
        }
        let _ = writeln!(self.0, " {}", number(v));
    }

    /// A family of one unlabelled sample.
    fn one(&mut self, name: &str, kind: &str, help: &str, v: f64) {
        self.family(name, kind, help);
        self.sample(name, &[], v);
    }

    /// A latency summary in seconds: quantiles of `q_ns` (ns), `_sum` and `_count`.
    fn summary(&mut self, name: &str, help: &str, q_ns: impl Fn(f64) -> u64, sum_s: f64, n: u64) {
        self.family(name, "summary", help);
        for q in QUANTILES {
            self.sample(name, &[("quantile", &q.to_string())], q_ns(q) as f64 / 1e9);
        }
        self.sample(&format!("{name}_sum"), &[], sum_s);
        self.sample(&format!("{name}_count"), &[], n as f64);
    }
}

/// A sample value as the text format writes it (`NaN`, `+Inf`, `-Inf`).
fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 { "+Inf" } else { "-Inf" }.into()
    } else {
        v.to_string()
    }
}

/// The per-DG gauges: (name, help, value of a point; `i` is the DG's index in the run).
type DgGauge = (
    &'static str,
    &'static str,
    fn(&State, usize, &DgPoint) -> f64,
);

const DG_GAUGES: [DgGauge; 11] = [
    (
        "resync_dg_frequency_hertz",
        "Frequency f_i = ω_i/2π of the DG at the newest law step.",
        |_, _, d| d.f_hz,
    ),
    (
        "resync_dg_vod_volts",
        "d-axis output voltage v_odi.",
        |_, _, d| d.vod,
    ),
    (
        "resync_dg_active_power_watts",
        "Active power P_i.",
        |_, _, d| d.p,
    ),
    (
        "resync_dg_reactive_power_vars",
        "Reactive power Q_i.",
        |_, _, d| d.q,
    ),
    (
        "resync_dg_mp_p_radians_per_second",
        "m_Pi·P_i: equal values mean proportional active-power sharing.",
        |s, i, d| s.info.m_p[i] * d.p,
    ),
    (
        "resync_dg_omega_n_radians_per_second",
        "Frequency setpoint ω_ni.",
        |_, _, d| d.omega_n,
    ),
    (
        "resync_dg_v_n_volts",
        "Voltage setpoint V_ni.",
        |_, _, d| d.v_n,
    ),
    (
        "resync_dg_u_f_radians_per_second_squared",
        "Rate u_fi the law sends (eqs 9/20), before any attack.",
        |_, _, d| d.u_f,
    ),
    (
        "resync_dg_u_v_volts_per_second",
        "Rate u_vi the law sends (eqs 11/21), before any attack.",
        |_, _, d| d.u_v,
    ),
    (
        "resync_dg_phi_f",
        "Adaptive estimate φ_fi of the frequency loop (eq 20), dimensionless.",
        |_, _, d| d.phi_f,
    ),
    (
        "resync_dg_phi_v",
        "Adaptive estimate φ_vi of the voltage loop (eq 21), dimensionless.",
        |_, _, d| d.phi_v,
    ),
];

/// Renders `st` into `out`. O(metrics + DGs).
pub fn render(st: &State, out: &mut String) {
    let mut o = Out(out);
    let live = st.live.as_ref();
    let c = live.map(|l| l.counts).unwrap_or_default();
    let link = live.map(|l| l.link).unwrap_or_default();
    o.one(
        "resync_run_finished",
        "gauge",
        "1 once the run has ended and the figures are final (summary.json written), else 0.",
        f64::from(u8::from(st.finished())),
    );
    o.one(
        "resync_run_steps",
        "gauge",
        "Law steps the run is asked for (its duration × rate).",
        st.info.steps as f64,
    );
    o.one(
        "resync_law_steps_total",
        "counter",
        "Law steps taken.",
        c.law_steps as f64,
    );
    o.one(
        "resync_law_time_seconds",
        "gauge",
        "Law time of the newest point.",
        st.last.map_or(0.0, |p| p.t),
    );
    o.one(
        "resync_law_clamp_events_total",
        "counter",
        "Engineering clamps of the law that changed a value.",
        c.clamp_events as f64,
    );
    o.one(
        "resync_cycles_total",
        "counter",
        "Cycles of the firmware run.",
        c.cycles as f64,
    );
    o.one(
        "resync_frames_accepted_total",
        "counter",
        "Plant frames accepted (new, answering us, finite, in range).",
        c.frames_ok as f64,
    );
    o.one(
        "resync_frames_rejected_total",
        "counter",
        "Plant frames refused (non-finite, out of range, foreign echo).",
        c.frames_rejected as f64,
    );
    o.one(
        "resync_cycles_without_frame_total",
        "counter",
        "Cycles with no new plant frame.",
        c.cycles_without_frame as f64,
    );
    o.one(
        "resync_overruns_total",
        "counter",
        "Deadlines the executor skipped (overruns).",
        live.map_or(0, |l| l.overruns) as f64,
    );
    o.summary(
        "resync_wakeup_latency_seconds",
        "Wake-up latency of the cycles (start − deadline), as the executor measures it.",
        |q| st.wake.quantile_ns(q),
        st.wake.sum_ns as f64 / 1e9,
        st.wake.hist.len(),
    );
    o.one(
        "resync_wakeup_latency_max_seconds",
        "gauge",
        "Largest wake-up latency so far.",
        st.wake.max_ns as f64 / 1e9,
    );

    let counters: [(&str, &str, u64); 11] = [
        (
            "resync_link_datagrams_total",
            "Datagrams read from the socket, from anyone.",
            link.datagrams,
        ),
        (
            "resync_link_received_total",
            "Plant frames from the remote that decoded.",
            link.received_ok,
        ),
        (
            "resync_link_lost_total",
            "Sequence numbers skipped and never seen late.",
            link.seq.lost,
        ),
        (
            "resync_link_duplicated_total",
            "Plant frames seen before.",
            link.seq.duplicated,
        ),
        (
            "resync_link_reordered_total",
            "Plant frames that arrived late within the window.",
            link.seq.reordered,
        ),
        (
            "resync_link_stale_total",
            "Plant frames too old to classify.",
            link.seq.stale,
        ),
        (
            "resync_link_peer_restarts_total",
            "Restarts of the plant's sequence.",
            link.seq.restarts,
        ),
        (
            "resync_link_foreign_total",
            "Datagrams from an address other than the plant's, dropped.",
            link.foreign,
        ),
        (
            "resync_link_source_mismatch_total",
            "Decoded frames from another dev_id, dropped.",
            link.source_mismatch,
        ),
        (
            "resync_link_superseded_total",
            "Frames overtaken by a newer one in the same drain.",
            link.superseded,
        ),
        (
            "resync_link_sent_total",
            "Controller frames sent.",
            link.sent,
        ),
    ];
    for (name, help, v) in counters {
        o.one(name, "counter", help, v as f64);
    }
    o.family(
        "resync_link_malformed_total",
        "counter",
        "Datagrams from the plant refused by the codec, by reason.",
    );
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(link.malformed) {
        for (reason, v) in m {
            o.sample(
                "resync_link_malformed_total",
                &[("reason", &reason)],
                v.as_f64().unwrap_or(0.0),
            );
        }
    }
    o.summary(
        "resync_link_rtt_seconds",
        "Round trip through the plant's echo slot: quantiles of each cycle's newest; sum and count of all the link measured.",
        |q| st.rtt.quantile_ns(q),
        link.rtt.sum_ns as f64 / 1e9,
        link.rtt.samples,
    );
    o.one(
        "resync_link_rtt_min_seconds",
        "gauge",
        "Shortest round trip so far.",
        link.rtt.min_ns as f64 / 1e9,
    );
    o.one(
        "resync_link_rtt_max_seconds",
        "gauge",
        "Longest round trip so far.",
        link.rtt.max_ns as f64 / 1e9,
    );

    o.family("resync_watchdog_state", "gauge", "1 for the watchdog's current state in each group (link, timing, authority), 0 for the others.");
    for (group, s) in WATCHDOG_STATES {
        let on = st.current.contains(&s);
        o.sample(
            "resync_watchdog_state",
            &[("group", group), ("state", s.name())],
            f64::from(u8::from(on)),
        );
    }
    o.family(
        "resync_watchdog_transitions_total",
        "counter",
        "Watchdog transitions, by the state entered.",
    );
    for (i, (_, s)) in WATCHDOG_STATES.iter().enumerate() {
        o.sample(
            "resync_watchdog_transitions_total",
            &[("to", s.name())],
            st.entered[i] as f64,
        );
    }

    for (name, help, value) in DG_GAUGES {
        o.family(name, "gauge", help);
        if let Some(p) = &st.last {
            for (i, d) in p.dg[..st.info.n].iter().enumerate() {
                let dg = format!("dg{}", st.info.first_dg + i + 1);
                o.sample(name, &[("dg", &dg)], value(st, i, d));
            }
        }
    }

    o.one(
        "resync_monitor_forwarded_total",
        "counter",
        "Records the recorder handed to the monitor's queue.",
        st.feed.forwarded() as f64,
    );
    o.one(
        "resync_monitor_dropped_total",
        "counter",
        "Records dropped because the monitor's queue was full (the run's files are complete).",
        st.feed.dropped() as f64,
    );
    o.one(
        "resync_monitor_points_total",
        "counter",
        "Points taken into the live page's series.",
        st.points_total as f64,
    );
}
