//! The configurable signal map (`[signals]`, `docs/protocol.md`): a lab's own slot order and
//! subset runs lockstep SIL to the same `timeseries.csv` as the default map, both ends speak
//! it (the emulator reads the scenario's maps), and the record holds the frames in that order.

mod common;

use common::paper_for;
use controller::record::{Direction, RecordReader};
use hil_bridge::wire::Format;
use resync::cmd::hil::{run_sil, SilMode};
use resync::scenario::{Scenario, PAPER_SCENARIO_TOML};
use resync_tests::one_at_a_time;
use std::io::BufReader;
use std::path::Path;

/// The paper scenario with a `[signals]` table, `duration_s` seconds long.
fn with_signals(table: &str, duration_s: f64) -> Scenario {
    let text = format!("{PAPER_SCENARIO_TOML}\n{table}\n");
    Scenario::from_toml(&text, "permuted", None)
        .unwrap()
        .with(&resync::scenario::Overrides {
            duration_s: Some(duration_s),
            ..Default::default()
        })
        .unwrap()
}

/// The Mux order of a lab that puts the DGs backwards, the counters last, and leaves out
/// the powers the law does not read (P of every DG, Q of DG 2).
const PERMUTED: &str = r#"
[signals]
plant_to_controller = [
  "dg4.v_n", "dg4.omega_n", "dg4.q", "dg4.v_od", "dg4.omega",
  "dg3.omega", "dg3.v_od", "dg3.q", "dg3.omega_n", "dg3.v_n",
  "dg2.v_od", "dg2.omega", "dg2.v_n", "dg2.omega_n",
  "dg1.q", "dg1.omega_n", "dg1.v_n", "dg1.omega", "dg1.v_od",
  "t_sim", "echo_seq", "seq",
]
controller_to_plant = ["mode", "dg4.u_v", "dg4.u_f", "dg3.u_f", "dg3.u_v", "dg2.u_f",
                       "dg2.u_v", "dg1.u_v", "dg1.u_f", "echo_seq", "seq"]
"#;

/// The columns of `timeseries.csv` (header, rows), split at commas.
fn csv(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = text.lines();
    let split = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
    let header = split(lines.next().unwrap());
    (header, lines.map(split).collect())
}

/// The powers [`PERMUTED`] leaves out: every DG's P, and DG 2's Q.
fn not_carried(column: &str) -> bool {
    column.ends_with("_p") || column == "dg2_q"
}

#[test]
fn a_permuted_subset_map_runs_lockstep_sil_to_the_same_law_results() {
    let _one = one_at_a_time();
    let default = paper_for(1.0);
    let permuted = with_signals(PERMUTED, 1.0);
    assert_eq!(permuted.maps().unwrap().plant_layout().seq, 21);
    assert_eq!(permuted.maps().unwrap().plant_layout().dg[0].p, None);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run_sil(&default, SilMode::Lockstep, a.path(), false).unwrap();
    run_sil(&permuted, SilMode::Lockstep, b.path(), false).unwrap();

    let ((ha, ra), (hb, rb)) = (csv(a.path()), csv(b.path()));
    assert_eq!(ha, hb);
    assert_eq!((ra.len(), rb.len()), (1000, 1000));
    // Every column the permuted map carries is the same, bit for bit (the law reads no
    // power); a power it leaves out is an empty field, never a NaN.
    for (k, (x, y)) in ra.iter().zip(&rb).enumerate() {
        for (c, h) in ha.iter().enumerate() {
            if not_carried(h) {
                assert_eq!(y[c], "", "row {k}: {h}");
            } else {
                assert_eq!(x[c], y[c], "row {k}: {h}");
            }
        }
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.path().join("summary.json")).unwrap())
            .unwrap();
    assert!(
        summary["sharing_spread_pct"].is_null(),
        "no P, no sharing spread"
    );
    assert_eq!(summary["steps"], 1000);

    // The record holds the frames in the permuted order, exactly as on the wire: the first
    // plant frame carries seq 0 in its last slot; the first controller frame (the sync) its
    // seq last and echo_seq −1 (no plant frame taken yet) before it.
    let file = std::fs::File::open(b.path().join("session.rec")).unwrap();
    let reader = RecordReader::new(BufReader::new(file)).unwrap();
    assert_eq!(
        reader.header().format,
        "opal-asyncip",
        "the format's own name"
    );
    let mut v = [0.0; 64];
    let mut first = [None, None];
    for e in reader.map(Result::unwrap) {
        let i = e.direction as usize;
        if first[i].is_none() {
            let h = Format::OpalAsyncIp.decode(&e.bytes, &mut v).unwrap();
            first[i] = Some((h.seq, v[..h.count].to_vec()));
        }
    }
    let (seq, ctrl) = first[Direction::ControllerToPlant as usize]
        .clone()
        .unwrap();
    assert_eq!(seq, Some(0));
    assert_eq!(ctrl.len(), 11);
    assert_eq!(
        (ctrl[0], ctrl[9], ctrl[10]),
        (0.0, -1.0, 0.0),
        "mode sync, echo −1, seq 0"
    );
    let (_, plant) = first[Direction::PlantToController as usize]
        .clone()
        .unwrap();
    assert_eq!(
        (plant.len(), plant[21], plant[20]),
        (22, 0.0, 0.0),
        "seq 0 answers our 0"
    );
}

/// Each refusal names the entry (`signals.<list>[i]`) and the reason.
#[test]
fn bad_maps_are_refused_naming_the_entry() {
    let load = |table: &str| {
        let text = format!("{PAPER_SCENARIO_TOML}\n{table}\n");
        Scenario::from_toml(&text, "t", None).unwrap_err()
    };
    let ctrl = r#"controller_to_plant = ["seq", "echo_seq", "dg1.u_f", "dg1.u_v", "dg2.u_f",
        "dg2.u_v", "dg3.u_f", "dg3.u_v", "dg4.u_f", "dg4.u_v", "mode"]"#;
    let dgs = |skip: &str| {
        let mut names = vec!["\"seq\"".to_string(), "\"t_sim\"".into()];
        for k in 1..=4 {
            for q in ["omega", "v_od", "p", "q", "omega_n", "v_n"] {
                let n = format!("dg{k}.{q}");
                if n != skip {
                    names.push(format!("\"{n}\""));
                }
            }
        }
        names
    };
    let table = |names: &[String]| {
        format!(
            "[signals]\nplant_to_controller = [{}]\n{ctrl}",
            names.join(", ")
        )
    };
    // Unknown name.
    let mut names = dgs("");
    names[1] = "\"t_simm\"".into();
    let e = load(&table(&names));
    assert_eq!(e.key, "signals.plant_to_controller[1]", "{e}");
    assert!(e.reason.contains("unknown signal \"t_simm\""), "{e}");
    // Duplicate.
    let mut names = dgs("");
    names.push("\"dg2.p\"".into());
    let e = load(&table(&names));
    assert_eq!(
        e.key,
        format!("signals.plant_to_controller[{}]", names.len() - 1)
    );
    assert!(e.reason.contains("duplicate signal \"dg2.p\""), "{e}");
    // A signal the law needs, missing.
    let e = load(&table(&dgs("dg3.v_n")));
    assert_eq!(e.key, "signals.plant_to_controller", "{e}");
    assert!(e.reason.contains("missing signal \"dg3.v_n\""), "{e}");
    // The other direction's name.
    let mut names = dgs("");
    names.push("\"dg1.u_f\"".into());
    let e = load(&table(&names));
    assert!(e.reason.contains("does not travel"), "{e}");
    // A map for more DGs than the plant has: 10, the most a map may address (3 + 6·10 = 63
    // values, within opal-asyncip's 64).
    let mut p: Vec<String> = dgs("");
    let mut c: Vec<String> = vec!["\"seq\"".into(), "\"echo_seq\"".into(), "\"mode\"".into()];
    for k in 1..=10 {
        if k > 4 {
            for q in ["omega", "v_od", "p", "q", "omega_n", "v_n"] {
                p.push(format!("\"dg{k}.{q}\""));
            }
        }
        c.push(format!("\"dg{k}.u_f\""));
        c.push(format!("\"dg{k}.u_v\""));
    }
    p.push("\"echo_seq\"".into());
    assert_eq!(p.len(), 63);
    let maps = |p: &[String]| {
        format!(
            "[signals]\nplant_to_controller = [{}]\ncontroller_to_plant = [{}]",
            p.join(", "),
            c.join(", ")
        )
    };
    let e = load(&maps(&p));
    assert_eq!(e.key, "signals", "{e}");
    assert!(e.reason.contains("10 DGs but the plant has 4"), "{e}");
    // Over the format's limit: an 11th DG would make 69 values, more than opal-asyncip's 64.
    // With distinct names only a DG index past 10 can get there, and that entry is refused.
    p.push("\"dg11.omega\"".into());
    let e = load(&maps(&p));
    assert_eq!(e.key, "signals.plant_to_controller[63]", "{e}");
    assert!(e.reason.contains("DG index 11 above the maximum 10"), "{e}");
}
