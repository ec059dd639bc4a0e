//! `resync sil --distributed`: one `resync agent` process per DG, neighbours over Zenoh, each
//! agent on its own UDP link to the twin (issue 14's must-shows). The runs take real seconds;
//! they run one at a time.

use resync_tests::bands::assert_bands;
use resync_tests::run::one_at_a_time;
use serde_json::Value;
use std::path::Path;

const RESYNC: &str = env!("CARGO_BIN_EXE_resync");

fn resync(args: &[&str], out: &Path) -> Value {
    resync_tests::run::resync_ok(RESYNC, args, out)
}

/// Every agent's neighbour events for DG `dg` (from 1), over all its lives.
fn events_about(s: &Value, observer: &str, dg: u64) -> Vec<Value> {
    let agents = s["agents"].as_array().expect("an agents list");
    let a = agents
        .iter()
        .find(|a| a["dg"] == observer)
        .expect("the observer");
    a["lives"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|l| {
            l["neighbours"]["events"]
                .as_array()
                .cloned()
                .unwrap_or_default()
        })
        .filter(|e| e["dg"].as_u64() == Some(dg))
        .collect()
}

#[test]
fn lockstep_distributed_equals_sim_byte_for_byte() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (sim, dist) = (dir.path().join("sim"), dir.path().join("dist"));
    resync(&["sim"], &sim);
    let s = resync(&["sil", "--distributed", "--mode", "lockstep"], &dist);
    let a = std::fs::read(sim.join("timeseries.csv")).unwrap();
    let b = std::fs::read(dist.join("timeseries.csv")).unwrap();
    assert!(a.len() > 1_000_000, "a whole run: {} bytes", a.len());
    assert!(a == b, "the merged CSV differs from resync sim's");
    let agents = s["agents"].as_array().unwrap();
    assert_eq!(agents.len(), 4);
    for a in agents {
        let life = &a["lives"][0];
        assert!(a["pid"].as_u64().unwrap() > 0);
        assert_eq!(life["exit"]["code"], 0, "{a}");
        // Every law step had both neighbours' values of its period: none was ever stale
        // after the first message.
        let nb = life["neighbours"]["neighbours"].as_array().unwrap();
        assert_eq!(nb.len(), 2, "{a}");
        for n in nb {
            assert_eq!(n[1]["stale_events"], 0, "{a}");
        }
    }
}

#[test]
fn realtime_distributed_holds_the_bands() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let s = resync(&["sil", "--distributed"], dir.path());
    assert_bands(&s, 0.2, "distributed realtime SIL, 4 agents, 20 s");
    assert!(s["steps"].as_u64().unwrap() > 19_000, "{}", s["steps"]);
}

#[test]
fn a_cut_link_keeps_the_bands_the_ring_stays_connected() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let s = resync(
        &["sil", "--distributed", "--faults", "link=dg1-dg2:cut=8..10"],
        dir.path(),
    );
    assert_bands(&s, 0.2, "distributed realtime, dg1–dg2 cut for 2 s");
    // Both ends saw the other stale during the cut, with Assumption 1 holding, and back.
    for (observer, dg) in [("dg1", 2), ("dg2", 1)] {
        let ev = events_about(&s, observer, dg);
        let stale: Vec<&Value> = ev.iter().filter(|e| e["stale"] == true).collect();
        assert!(
            stale.iter().any(|e| {
                let t = e["t_s"].as_f64().unwrap();
                (8.0..8.01).contains(&t) && e["assumption1"] == true
            }),
            "{observer} about dg{dg}: {ev:?}"
        );
        assert!(
            ev.iter()
                .any(|e| e["stale"] == false && e["t_s"].as_f64().unwrap() >= 10.0),
            "{observer} about dg{dg}: back after the cut: {ev:?}"
        );
    }
}

#[test]
fn a_killed_agent_is_seen_stale_within_three_periods_and_taken_back() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let s = resync(
        &["sil", "--distributed", "--kill-agent", "dg2@8..12"],
        dir.path(),
    );
    // f and every DG's v_od in the band all along; DG2's until its kill, and again once its
    // new agent has taken it back. While it had no controller it was on primary droop (the
    // twin's watchdog opened its secondary input, and kept it open through the new agent's
    // fail-safe frames until its first step); no row of it exists then, and its v_od follows
    // the network: the other three, regulating without it, raise their V_n (~0.3 V in 4 s),
    // and DG2's v_od creeps up with them (measured: 352.8–353.2 V at its new agent's first
    // row, 12.05–12.15 s, at the 353 V band's edge; `docs/distributed.md`). The new agent
    // resumes its φ from its last life's record (`--resume-from`), so its compensation meets
    // Table 1's grown attack at once; it must have DG2 back in the band within
    // RESTART_SETTLE_S of its first row.
    const RESTART_SETTLE_S: f64 = 0.5;
    assert_eq!(s["diverged"], false);
    assert!(
        s["freq_dev_max_hz"].as_f64().unwrap() <= 0.2,
        "{}",
        s["freq_dev_max_hz"]
    );
    let (lo, hi) = resync_tests::bands::VOD_BAND_V;
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let vod: Vec<usize> = (1..=4).map(|i| col(&format!("dg{i}_vod"))).collect();
    let mut dg2_rows_in_outage = 0;
    let mut dg2_back: Option<f64> = None;
    let mut dg2_peak = (f64::MIN, 0.0);
    let mut dg2_first = f64::NAN;
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let t: f64 = cells[0].parse().unwrap();
        if t < 6.0 {
            continue;
        }
        for (i, &c) in vod.iter().enumerate() {
            if cells[c].is_empty() {
                // No row of that DG's agent for this period (it missed the frame, or was down).
                continue;
            }
            let v: f64 = cells[c].parse().unwrap();
            if i == 1 && (8.2..11.0).contains(&t) {
                dg2_rows_in_outage += 1;
            }
            if i == 1 && t >= 11.0 {
                let back = *dg2_back.get_or_insert_with(|| {
                    dg2_first = v;
                    t
                });
                if t < back + RESTART_SETTLE_S {
                    if v > dg2_peak.0 {
                        dg2_peak = (v, t);
                    }
                    continue;
                }
            }
            assert!(
                (lo..=hi).contains(&v),
                "dg{} v_od {v} V at t = {t} s (dg2's new agent's first row: {dg2_back:?} s)",
                i + 1
            );
        }
    }
    let back = dg2_back.expect("rows of dg2's new agent");
    assert!(
        (11.5..14.0).contains(&back),
        "dg2's new agent's first row at {back} s"
    );
    eprintln!(
        "dg2's restart: first row at {back} s (v_od {dg2_first} V), v_od peak {} V at {} s",
        dg2_peak.0, dg2_peak.1
    );
    // Nobody stepped DG2 while its agent was down.
    assert_eq!(dg2_rows_in_outage, 0, "rows of dg2 in its outage");
    let dg2 = s["agents"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["dg"] == "dg2")
        .unwrap();
    let lives = dg2["lives"].as_array().unwrap();
    assert_eq!(lives.len(), 2, "{dg2}");
    assert_eq!(lives[0]["killed"], true);
    assert_eq!(lives[0]["exit"]["signal"], 9);
    assert_eq!(lives[1]["exit"]["code"], 0);
    // The new life resumed its adaptive gains from the last one's record, not from phi0 = 1.
    let resumed = &lives[1]["resumed"];
    let t_r = resumed["t_s"].as_f64().unwrap_or_else(|| panic!("{dg2}"));
    assert!((7.0..=8.01).contains(&t_r), "resumed from t = {t_r} s");
    assert!(resumed["phi_v"].as_f64().unwrap() > 1.0, "{resumed}");
    assert_eq!(lives[0]["resumed"], Value::Null);
    // dg1 and dg3 listen to dg2 (dg4 does not, in the paper's ring: it hears dg1 and dg3).
    for observer in ["dg1", "dg3"] {
        let ev = events_about(&s, observer, 2);
        let o = s["agents"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["dg"] == observer);
        assert_eq!(
            o.unwrap()["lives"][0]["neighbours"]["events_not_kept"],
            0,
            "{observer}: events past the summary's room"
        );
        // The spell the kill caused: the one under way at t = 10 s, in the middle of the
        // outage (short spells of a busy machine elsewhere, and the restarted agent's own
        // start-up spell, are not it). It starts at the first change to stale after the last
        // change back before 10 s (a later stale event of the spell is its drop from ξ), and
        // ends at the first change back after 10 s.
        let t_of = |e: &Value| e["t_s"].as_f64().unwrap();
        let before: Vec<&Value> = ev.iter().filter(|e| t_of(e) < 10.0).collect();
        let from = before
            .iter()
            .rposition(|e| e["stale"] == false)
            .map_or(0, |i| i + 1);
        let gone = before[from..]
            .iter()
            .find(|e| e["stale"] == true)
            .unwrap_or_else(|| panic!("{observer}: dg2 not stale at 10 s: {ev:?}"));
        let back = ev
            .iter()
            .find(|e| e["stale"] == false && t_of(e) >= 10.0)
            .unwrap_or_else(|| panic!("{observer}: dg2 never back after 10 s: {ev:?}"));
        // The restart is at 12 s on the supervisor's clock, which the twin's plant time
        // follows within its start-up; dg2 cannot be heard again much before that.
        assert!(
            t_of(back) >= 11.5,
            "{observer}: dg2 back at {} s, before its restart: {ev:?}",
            t_of(back)
        );
        assert!(
            ev.iter()
                .any(|e| e["dropped"] == true && (t_of(gone)..t_of(back)).contains(&t_of(e))),
            "{observer}: dg2 dropped from ξ meanwhile: {ev:?}"
        );
        let t = gone["t_s"].as_f64().unwrap();
        assert!((7.9..8.5).contains(&t), "{observer}: dg2 stale at {t} s");
        // Seen within 3 periods of dg2's last message.
        let lag = t - gone["last_msg_t_s"].as_f64().unwrap();
        assert!(
            lag <= 0.003 + 1e-9,
            "{observer}: stale {lag} s after dg2's last message"
        );
        assert!(back["assumption1"] == true && gone["assumption1"] == true);
    }
    // The twin's model-side watchdog held DG2 on primary droop meanwhile.
    let ports = s["link"]["emulator"]["ports"].as_array().unwrap();
    assert!(
        ports[1]["watchdog_trips"].as_u64().unwrap() >= 1,
        "{}",
        ports[1]
    );
}
