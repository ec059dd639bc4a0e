//! Unit tests of scenario loading, validation and composition.
use super::*;

#[test]
fn embedded_paper_scenario_loads() {
    let s = Scenario::paper();
    assert_eq!(s.graph.followers.len(), 4);
    assert_eq!(s.plant, PlantParams::paper_4dg());
    assert_eq!(s.law.kind, LawKind::Resilient);
    assert_eq!(s.graph.leaders.len(), 2);
    assert_eq!(s.steps(), 20_000);
}

#[test]
fn bad_values_are_refused_with_their_key() {
    let bad = PAPER_SCENARIO_TOML.replace("c = 20.0", "c = -1.0");
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert_eq!(e.key, "law.frequency.c", "{e}");
    let bad = PAPER_SCENARIO_TOML.replace("rate_hz = 1000.0", "rate_hz = 3000.0");
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert_eq!(e.key, "rate_hz", "{e}");
    let bad = PAPER_SCENARIO_TOML.replace("log_every = 1", "log_every = 1\nbogus = 2");
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert!(e.to_string().contains("bogus"), "{e}");
    let bad = PAPER_SCENARIO_TOML.replace("dg1 = 1.0", "dg2 = 1.0");
    let bad = bad.replace("dg3 = 1.0", "dg2 = 1.0");
    // Every follower is still reachable via dg2, so this one loads …
    Scenario::from_toml(&bad, "t", None).unwrap();
    // … but cutting dg4's inputs leaves it unreachable, named in the error.
    let bad = PAPER_SCENARIO_TOML.replace("[1.0, 0.0, 1.0, 0.0],\n]", "[0.0, 0.0, 0.0, 0.0],\n]");
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert!(e.reason.contains("dg4"), "{e}");
}

#[test]
fn silently_accepted_values_are_refused_with_their_key() {
    let refused = |from: &str, to: &str| {
        let bad = PAPER_SCENARIO_TOML.replacen(from, to, 1);
        assert_ne!(bad, PAPER_SCENARIO_TOML, "{from} not in the paper scenario");
        Scenario::from_toml(&bad, "t", None).unwrap_err()
    };
    let e = refused("band = [57.0, 63.0]", "band = [57.0, 60.0, 63.0]");
    assert_eq!(e.key, "law.frequency.band", "{e}");
    assert!(e.reason.contains("two numbers"), "{e}");
    let e = refused("f_hz = 60.0", "f_hz = 70.0");
    assert!(
        e.key.contains("graph.leader") && e.key.ends_with(".f_hz"),
        "{e}"
    );
    assert!(e.reason.contains("law.frequency.band"), "{e}");
    let e = refused("pins = { dg3 = 1.0 }", "pins = {}");
    assert!(e.reason.contains("pins: empty"), "{e}");
    let second = PAPER_SCENARIO_TOML
        .match_indices("name = \"leader")
        .nth(1)
        .expect("two leaders")
        .0;
    let mut dup = PAPER_SCENARIO_TOML.to_string();
    dup.replace_range(
        second..second + "name = \"leader6\"".len(),
        "name = \"leader5\"",
    );
    let e = Scenario::from_toml(&dup, "t", None).unwrap_err();
    assert!(e.reason.contains("duplicate name `leader5`"), "{e}");
}

#[test]
fn a_toml_error_names_the_key_path_and_the_line() {
    let bad = PAPER_SCENARIO_TOML.replacen("beta = 350.0", "beta = \"x\"", 1);
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert_eq!(e.key, "law.frequency.beta", "{e}");
    let line = PAPER_SCENARIO_TOML
        .lines()
        .position(|l| l.starts_with("beta = 350.0"))
        .unwrap()
        + 1;
    assert!(e.reason.contains(&format!("line {line}")), "{e}");
    let bad = PAPER_SCENARIO_TOML.replacen("beta = 350.0", "", 1);
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert_eq!(e.key, "law.frequency", "{e}");
    assert!(e.reason.contains("beta"), "{e}");
}

#[test]
fn more_dgs_than_a_run_holds_are_refused_at_load() {
    let mut s = Scenario::paper();
    s.graph.followers = (1..=MAX_RUN_DG + 1).map(|i| format!("dg{i}")).collect();
    let (key, reason) = s.validate().unwrap_err();
    assert_eq!(key, "graph.followers");
    assert!(
        reason.contains(&format!("at most {MAX_RUN_DG}")),
        "{reason}"
    );
}

#[test]
fn more_dgs_than_one_frame_carries_are_refused_on_one_link() {
    let s = Scenario::load("mesh16").unwrap();
    assert!(s.signals.is_none());
    let e = s.maps().unwrap_err();
    assert_eq!(e.key, "graph.followers", "{e}");
    assert!(e.reason.contains(&format!("at most {MAX_DG}")), "{e}");
    assert!(e.reason.contains("--distributed"), "{e}");
    assert!(Scenario::paper().maps().is_ok());
}

/// The mesh scenarios: N copies of the paper's cell, the graph by the `[cells]` rule, the
/// plant by its `[cells]` file, Table 1 on every fourth DG.
#[test]
fn mesh_scenarios_expand_the_paper_cell() {
    let paper = Scenario::paper();
    for (name, cells) in [("mesh16", 4), ("mesh64", 16)] {
        let s = Scenario::load(name).unwrap();
        let n = 4 * cells;
        assert_eq!(s.name, name);
        assert_eq!(s.graph.followers.len(), n);
        assert_eq!(s.plant.dg.len(), n);
        assert_eq!(
            s.plant.line.len(),
            3 * cells + (cells - 1),
            "{name}: lines and ties"
        );
        assert_eq!(s.law, paper.law);
        let g = controller::graph::Graph::new(&s.graph).unwrap();
        for c in 0..cells {
            for i in 0..4 {
                let k = 4 * c + i;
                // The paper's ring inside the cell …
                for j in 0..4 {
                    assert_eq!(s.graph.adjacency[k][4 * c + j], paper.graph.adjacency[i][j]);
                }
                // … and dg2 of cell c ↔ dg4 of cell c + 1.
                let ins: Vec<usize> = g.neighbours(k).iter().map(|e| e.from).collect();
                let expect =
                    2 + usize::from(i == 1 && c + 1 < cells) + usize::from(i == 3 && c > 0);
                assert_eq!(ins.len(), expect, "{name}: dg{}: {ins:?}", k + 1);
            }
            // The paper's pins in every other cell.
            let pinned = c % 2 == 0;
            assert_eq!(!g.pins(4 * c).is_empty(), pinned, "{name} cell {}", c + 1);
            assert_eq!(
                !g.pins(4 * c + 2).is_empty(),
                pinned,
                "{name} cell {}",
                c + 1
            );
            assert_eq!(s.plant.dg[4 * c + 2].kpc, paper.plant.dg[2].kpc);
        }
        assert_eq!(s.attack.every, Some(4));
        let mut mu = vec![(0.0, 0.0); n];
        s.build_attack().eval(6.0, &mut mu);
        let attacked: Vec<usize> = (0..n).filter(|&i| mu[i] != (0.0, 0.0)).collect();
        assert_eq!(attacked, (0..n).step_by(4).collect::<Vec<_>>(), "{name}");
    }
}

#[test]
fn a_bad_cells_table_names_its_key() {
    let bad = [
        ("count = 0", "cells.count"),
        ("count = 2\npinned_every = 0", "cells.pinned_every"),
        ("count = 2\nlinks = [[\"dg2\", \"dg9\"]]", "cells.links[0]"),
    ];
    for (table, key) in bad {
        let text = format!("extends = \"paper\"\n[cells]\n{table}\n");
        let e = Scenario::from_toml(&text, "t", None).unwrap_err();
        assert_eq!(e.key, key, "{table}: {e}");
    }
    // Two cells of the paper's graph and its 4-DG plant: the counts disagree.
    let text = "extends = \"paper\"\n[cells]\ncount = 2\nlinks = [[\"dg2\", \"dg4\"]]\n";
    let e = Scenario::from_toml(text, "t", None).unwrap_err();
    assert_eq!(e.key, "graph.followers", "{e}");
    // Without a link the second cell is cut off from the leaders: Assumption 1 fails.
    let text = "extends = \"paper\"\nplant = \"mesh16-plant.toml\"\n[cells]\ncount = 4\npinned_every = 2\n";
    let e = Scenario::from_toml(text, "t", None).unwrap_err();
    assert!(e.reason.contains("Assumption 1"), "{e}");
}

#[test]
fn overrides_apply() {
    let s = Scenario::paper()
        .with(&Overrides {
            law: Some(LawKind::Conventional),
            attack: Some(Preset::ExpOnly),
            rate_hz: Some(10_000.0),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(s.law.kind, LawKind::Conventional);
    assert_eq!(s.attack_label(), "exp-only");
    assert_eq!(s.steps(), 200_000);
}

/// `opalrt/lab.toml` names the paper scenario and adds the lab's tables: its law, graph,
/// attack and report are the embedded scenario's, not a copy.
#[test]
fn the_lab_file_composes_the_paper_scenario() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../opalrt");
    let lab = Scenario::load(&format!("{dir}/lab.toml")).unwrap();
    let paper = Scenario::paper();
    assert_eq!(lab.name, "lab");
    assert_eq!((lab.law, lab.graph), (paper.law, paper.graph));
    assert_eq!((lab.attack, lab.report), (paper.attack, paper.report));
    assert_eq!(
        (lab.rate_hz, lab.duration_s),
        (paper.rate_hz, paper.duration_s)
    );
    let link = lab.link.expect("[link]");
    assert_eq!(link.dev_id, 1);
    let e = lab.executor.expect("[executor]");
    assert_eq!((e.period_us, e.cpu), (1000, Some(1)));
    assert!(lab.watchdog.is_some());
}

fn lab_in(dir: &Path, text: &str) -> Result<Scenario, ScenarioError> {
    let path = dir.join("lab.toml");
    std::fs::write(&path, text).unwrap();
    Scenario::load(path.to_str().unwrap())
}

#[test]
fn a_lab_file_is_refused_with_the_key_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    // The period set twice, differently.
    let e = lab_in(
        dir.path(),
        "scenario = \"paper\"\n[executor]\nperiod_us = 500\n",
    )
    .unwrap_err();
    assert_eq!(e.key, "executor.period_us", "{e}");
    assert!(e.reason.contains("set twice"), "{e}");
    // … set twice, the same: accepted, and the period follows rate_hz.
    let ok = lab_in(
        dir.path(),
        "scenario = \"paper\"\n[executor]\nperiod_us = 1000\n",
    );
    assert_eq!(ok.unwrap().executor.unwrap().period_us, 1000);
    // Only the lab's own keys: the law belongs to the scenario.
    let e = lab_in(
        dir.path(),
        "scenario = \"paper\"\n[law]\nkind = \"resilient\"\n",
    )
    .unwrap_err();
    assert!(e.reason.contains("law"), "{e}");
    // A lab file naming a lab file.
    std::fs::write(dir.path().join("inner.toml"), "scenario = \"paper\"\n").unwrap();
    let e = lab_in(dir.path(), "scenario = \"inner.toml\"\n").unwrap_err();
    assert_eq!(e.key, "scenario", "{e}");
    // A scenario file that does not exist, named with its path.
    let e = lab_in(dir.path(), "scenario = \"missing.toml\"\n").unwrap_err();
    assert!(e.reason.contains("missing.toml"), "{e}");
    // Overrides are validated like the command line's.
    let e = lab_in(dir.path(), "scenario = \"paper\"\nduration_s = -1.0\n").unwrap_err();
    assert_eq!(e.key, "duration_s", "{e}");
}

#[test]
fn a_rate_override_moves_the_executor_period_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let lab = lab_in(
        dir.path(),
        "scenario = \"paper\"\n[executor]\nmode = \"on-frame\"\n",
    )
    .unwrap()
    .with(&Overrides {
        rate_hz: Some(10_000.0),
        ..Default::default()
    })
    .unwrap();
    assert_eq!(lab.executor.unwrap().period_us, 100);
}

/// `ieee34` names only what differs from `paper`: everything else is the paper's.
#[test]
fn the_feeder_scenarios_extend_the_paper_one() {
    let paper = Scenario::paper();
    let s = Scenario::load("ieee34").unwrap();
    assert_eq!(s.name, "ieee34");
    assert_eq!(s.plant, PlantParams::ieee34());
    assert_eq!(
        (&s.graph, &s.law, &s.attack),
        (&paper.graph, &paper.law, &paper.attack)
    );
    assert_eq!((s.duration_s, s.rate_hz), (paper.duration_s, paper.rate_hz));
    let hil = Scenario::load("ieee34-hil").unwrap();
    assert_eq!((hil.duration_s, hil.report.assess_from_s), (10.0, 5.5));
    assert_eq!(hil.attack.preset, Some(Preset::ExpOnly));
    // Merged key by key: the HIL case keeps the paper's report keys it does not name.
    assert_eq!(hil.report.log_every, paper.report.log_every);
    assert_eq!(hil.plant, s.plant);
}

#[test]
fn extends_from_a_file_merges_tables_and_refuses_a_loop() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
    write(
        "fast.toml",
        "extends = \"ieee34\"\nname = \"fast\"\n[law.frequency]\nbeta = 400.0\n",
    );
    let s = Scenario::load(dir.path().join("fast.toml").to_str().unwrap()).unwrap();
    assert_eq!(s.law.frequency.beta, 400.0);
    assert_eq!(s.law.frequency.c, Scenario::paper().law.frequency.c);
    assert_eq!(
        s.plant,
        PlantParams::ieee34(),
        "the shipped plant, found without a file"
    );
    write("a.toml", "extends = \"b.toml\"\n");
    write("b.toml", "extends = \"a.toml\"\n");
    let e = Scenario::load(dir.path().join("a.toml").to_str().unwrap()).unwrap_err();
    assert_eq!(e.key, "extends", "{e}");
    assert!(e.reason.contains("levels"), "{e}");
    write("c.toml", "extends = \"nowhere.toml\"\n");
    let e = Scenario::load(dir.path().join("c.toml").to_str().unwrap()).unwrap_err();
    assert_eq!(e.key, "extends", "{e}");
    write(
        "d.toml",
        "extends = \"paper\"\nplant = \"nowhere-plant.toml\"\n",
    );
    let e = Scenario::load(dir.path().join("d.toml").to_str().unwrap()).unwrap_err();
    assert_eq!(e.key, "plant", "{e}");
    assert!(
        e.reason.contains("ieee34-plant.toml"),
        "names the shipped plants: {e}"
    );
}

#[test]
fn a_lab_file_may_name_any_shipped_scenario() {
    let lab = "scenario = \"ieee34-hil\"\nname = \"lab\"\n";
    let s = Scenario::from_toml(lab, "lab.toml", None).unwrap();
    assert_eq!((s.name.as_str(), s.duration_s), ("lab", 10.0));
    assert_eq!(s.plant, PlantParams::ieee34());
}
