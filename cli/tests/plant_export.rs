//! `resync plant` through the real binary: what it writes for the paper's microgrid, the IEEE
//! 34-bus feeder and a small feeder with every element the export knows
//! (`cli/tests/data/feeder-plant.toml`), and the OpenDSS check (`tests/python/opendss_check.py`,
//! dss-python) on each.
//!
//! The OpenDSS tests need a Python with `dss` (dss-python): `RESYNC_PYTHON`, else the venv that
//! `.ci/run` makes (`.ci/venv`). Without one they say why and pass, except under CI (`CI` set),
//! where they fail.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn resync_plant(scenario: &str, out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(["plant", "--scenario", scenario, "--out"])
        .arg(out)
        .output()
        .unwrap()
}

fn export(scenario: &str, out: &Path) {
    let o = resync_plant(scenario, out);
    assert!(
        o.status.success(),
        "resync plant --scenario {scenario}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The paper scenario with `plant` replaced by `plant_file` (written into `dir` with `text`).
fn scenario_with_plant(dir: &Path, name: &str, plant_file: &str, text: &str) -> String {
    std::fs::write(dir.join(plant_file), text).unwrap();
    let s = std::fs::read_to_string(root().join("scenarios/paper.toml"))
        .unwrap()
        .replacen(
            "plant = \"paper-plant.toml\"",
            &format!("plant = \"{plant_file}\""),
            1,
        )
        .replacen("name = \"paper\"", &format!("name = \"{name}\""), 1);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, s).unwrap();
    path.to_string_lossy().into_owned()
}

/// The feeder of `cli/tests/data/feeder-plant.toml` as a scenario in `dir`.
fn feeder(dir: &Path) -> String {
    let text = std::fs::read_to_string(root().join("cli/tests/data/feeder-plant.toml")).unwrap();
    scenario_with_plant(dir, "feeder", "feeder-plant.toml", &text)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Equal up to the JSON reader's rounding (serde_json's float parsing may differ in the last
/// place).
fn close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300), "{a} vs {b}");
}

// ---- OpenDSS ----

/// A Python that imports `dss`, or why there is none.
fn dss_python() -> Result<PathBuf, String> {
    let python = match std::env::var_os("RESYNC_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => {
            let venv = root().join(".ci/venv/bin/python");
            if !venv.exists() {
                return Err(format!(
                    "RESYNC_PYTHON is not set and there is no {}",
                    venv.display()
                ));
            }
            venv
        }
    };
    match Command::new(&python)
        .args(["-c", "import dss; print(dss.__version__)"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(python),
        Ok(o) => Err(format!(
            "{} cannot import dss: {}",
            python.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("cannot run {}: {e}", python.display())),
    }
}

/// Runs the OpenDSS check on `dir`; without dss-python says why and returns `None` (panics
/// under CI).
fn opendss_check(dir: &Path) -> Option<String> {
    let python = match dss_python() {
        Ok(p) => p,
        Err(why) if std::env::var_os("CI").is_some() => {
            panic!("CI is set, and the OpenDSS check needs dss-python: {why}")
        }
        Err(why) => {
            eprintln!("skipping the OpenDSS check: {why} (pip install dss-python)");
            return None;
        }
    };
    let o = Command::new(python)
        .arg(root().join("tests/python/opendss_check.py"))
        .arg(dir)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    println!("{out}");
    assert!(
        o.status.success(),
        "opendss_check failed ({}):\n{out}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains(": pass"), "{out}");
    Some(out)
}

#[test]
fn the_paper_microgrid_matches_opendss() {
    let dir = tempfile::tempdir().unwrap();
    export("paper", dir.path());
    opendss_check(dir.path());
}

#[test]
fn the_ieee34_feeder_matches_opendss() {
    let dir = tempfile::tempdir().unwrap();
    export("ieee34", dir.path());
    opendss_check(dir.path());
}

#[test]
fn the_feeder_matches_opendss() {
    let dir = tempfile::tempdir().unwrap();
    let s = feeder(dir.path());
    let out = dir.path().join("out");
    export(&s, &out);
    opendss_check(&out);
}

// ---- network.json and steady.json ----

#[test]
fn network_json_carries_the_plant_values() {
    let dir = tempfile::tempdir().unwrap();
    export("paper", dir.path());
    let n = json(&dir.path().join("network.json"));
    assert_eq!(n["scenario"], "paper");
    assert_eq!(f(&n["f_nominal_hz"]), 60.0);
    let buses = n["buses"].as_array().unwrap();
    assert_eq!(buses.len(), 4);
    assert_eq!(buses[0]["name"], "1");
    assert_eq!(f(&buses[0]["kv"]), 0.416);
    let lines = n["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 3);
    // line23: 0.35 Ω, 0.58 Ω at 50 Hz → 0.696 Ω at 60 Hz.
    assert_eq!(
        (lines[1]["from"].as_str(), lines[1]["to"].as_str()),
        (Some("2"), Some("3"))
    );
    assert!((f(&lines[1]["x_ohm"]) - 0.696).abs() < 1e-12);
    assert_eq!(f(&lines[1]["r_ohm"]), 0.35);
    let loads = n["loads"].as_array().unwrap();
    assert_eq!(loads.len(), 2);
    // load3: 2 Ω + j1 Ω at 50 Hz = 2 + j1.2 Ω at 60 Hz; S = V²/conj(Z) at 416 V.
    let (r, x) = (2.0, 1.2);
    let k = 416.0f64.powi(2) / (r * r + x * x);
    assert_eq!(loads[1]["model"], "impedance");
    assert_eq!(loads[1]["bus"], "3");
    assert!((f(&loads[1]["p_w"]) - r * k).abs() < 1e-6);
    assert!((f(&loads[1]["q_var"]) - x * k).abs() < 1e-6);
    assert!(n["transformers"].as_array().unwrap().is_empty());
    assert!(n["capacitors"].as_array().unwrap().is_empty());
    let dgs = n["dgs"].as_array().unwrap();
    assert_eq!(dgs.len(), 4);
    assert_eq!(dgs[0]["name"], "DG1");
    assert_eq!(dgs[0]["bus"], "1");
    assert_eq!(dgs[0]["terminal"], "dg1_t");
    assert!(
        (f(&dgs[0]["coupling"]["x_ohm"]) - 2.0 * std::f64::consts::PI * 60.0 * 3.5e-4).abs()
            < 1e-12
    );
    assert_eq!(f(&dgs[0]["coupling"]["r_ohm"]), 0.03);
    assert_eq!(f(&dgs[2]["m_p"]), 1.88e-4);
    assert_eq!(f(&dgs[2]["n_q"]), 2.6e-3);
}

#[test]
fn the_paper_steady_state_is_primary_control_alone() {
    let dir = tempfile::tempdir().unwrap();
    export("paper", dir.path());
    let s = json(&dir.path().join("steady.json"));
    // docs/plant.md: 59.67990 Hz, P shared 2:2:1:1 (21396 W and 10698 W of the model's v·i).
    assert!((f(&s["f_hz"]) - 59.6799).abs() < 1e-4, "{}", s["f_hz"]);
    let dgs = s["dgs"].as_object().unwrap();
    let p: Vec<f64> = ["DG1", "DG2", "DG3", "DG4"]
        .iter()
        .map(|d| f(&dgs[*d]["p_w"]))
        .collect();
    assert!((p[0] - 1.5 * 21396.0).abs() < 1.5 * 1.0, "{p:?}");
    assert!((p[0] / p[2] - 2.0).abs() < 1e-6 && (p[1] / p[3] - 2.0).abs() < 1e-6);
    for d in dgs.values() {
        assert!((f(&d["f_hz"]) - f(&s["f_hz"])).abs() < 1e-8);
        // v_od in the paper's 330–350 V band, the terminal |V| near 1 pu of 416 V.
        assert!((330.0..350.0).contains(&f(&d["v_od_v"])), "{d}");
        assert!((f(&d["v_pu"]) - 1.0).abs() < 0.03, "{d}");
    }
    // DG1 is the frame: its terminal voltage is (almost) on the d axis.
    assert!(f(&dgs["DG1"]["angle_deg"]).abs() < 1e-3);
    let buses = s["buses"].as_object().unwrap();
    assert_eq!(buses.len(), 4);
    // docs/plant.md: bus |v| 333.8, 338.1, 325.6, 337.2 V (peak phase) of 339.66 V.
    let base = 416.0 * (2.0f64 / 3.0).sqrt();
    for (b, v) in [("1", 333.8), ("2", 338.1), ("3", 325.6), ("4", 337.2)] {
        assert!((f(&buses[b]["v_pu"]) * base - v).abs() < 0.1, "bus {b}");
    }
}

/// A complex number, enough for the phasor checks.
#[derive(Clone, Copy, Debug)]
struct C(f64, f64);

impl C {
    fn polar(m: f64, deg: f64) -> C {
        let a = deg.to_radians();
        C(m * a.cos(), m * a.sin())
    }
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
    fn conj(self) -> C {
        C(self.0, -self.1)
    }
    fn scale(self, k: f64) -> C {
        C(self.0 * k, self.1 * k)
    }
}

impl std::ops::Add for C {
    type Output = C;
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
}
impl std::ops::Sub for C {
    type Output = C;
    fn sub(self, o: C) -> C {
        C(self.0 - o.0, self.1 - o.1)
    }
}
impl std::ops::Mul for C {
    type Output = C;
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
}
impl std::ops::Div for C {
    type Output = C;
    fn div(self, o: C) -> C {
        let d = o.0 * o.0 + o.1 * o.1;
        C(
            (self.0 * o.0 + self.1 * o.1) / d,
            (self.1 * o.0 - self.0 * o.1) / d,
        )
    }
}

/// Kirchhoff's current law at every bus, from steady.json's phasors and network.json's
/// impedances at the steady frequency (per phase, rms line-to-neutral volts), and each DG's
/// output from its terminal and coupling current: an independent power flow residual.
fn check_kcl(dir: &Path) {
    let n = json(&dir.join("network.json"));
    let s = json(&dir.join("steady.json"));
    let fr = f(&s["f_hz"]) / f(&n["f_nominal_hz"]);
    let kv: std::collections::HashMap<String, f64> = n["buses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| (b["name"].as_str().unwrap().to_string(), f(&b["kv"])))
        .collect();
    let v_of = |bus: &str, st: &Value| {
        C::polar(
            f(&st["v_pu"]) * kv[bus] * 1e3 / 3f64.sqrt(),
            f(&st["angle_deg"]),
        )
    };
    let v: std::collections::HashMap<String, C> = kv
        .keys()
        .map(|b| (b.clone(), v_of(b, &s["buses"][b])))
        .collect();
    // Σ current leaving each bus, and the largest current at it (the scale of the residual).
    let mut out: std::collections::HashMap<String, (C, f64)> =
        kv.keys().map(|b| (b.clone(), (C(0.0, 0.0), 0.0))).collect();
    let mut add = |bus: &str, i: C| {
        let e = out.get_mut(bus).unwrap();
        e.0 = e.0 + i;
        e.1 = e.1.max(i.abs());
    };
    for l in n["lines"].as_array().unwrap() {
        let (a, b) = (l["from"].as_str().unwrap(), l["to"].as_str().unwrap());
        let i = (v[a] - v[b]) / C(f(&l["r_ohm"]), f(&l["x_ohm"]) * fr);
        add(a, i);
        add(b, i.scale(-1.0));
    }
    for t in n["transformers"].as_array().unwrap() {
        let (a, b) = (t["from"].as_str().unwrap(), t["to"].as_str().unwrap());
        let w = f(&t["kv_to"]) * f(&t["tap"]) / f(&t["kv_from"]);
        let i = (v[a].scale(w) - v[b]) / C(f(&t["r_ohm"]), f(&t["x_ohm"]) * fr);
        add(a, i.scale(w));
        add(b, i.scale(-1.0));
    }
    let (lo, hi) = (
        n["load_vmin_pu"].as_f64().unwrap_or(0.0),
        n["load_vmax_pu"].as_f64().unwrap_or(f64::INFINITY),
    );
    let mut p_load = 0.0;
    for l in n["loads"].as_array().unwrap() {
        let b = l["bus"].as_str().unwrap();
        let vb = v[b];
        let v_pu = f(&s["buses"][b]["v_pu"]);
        let i = match l["model"].as_str().unwrap() {
            "impedance" => vb / C(f(&l["r_ohm"]), f(&l["x_ohm"]) * fr),
            m => {
                assert!(v_pu > lo && v_pu < hi, "{b} outside the load band");
                let k = if m == "current" { v_pu } else { 1.0 };
                // Per phase: S/3 = V·conj(I).
                (C(f(&l["p_w"]), f(&l["q_var"])).scale(k / 3.0) / vb).conj()
            }
        };
        p_load += 3.0 * (vb * i.conj()).0;
        add(b, i);
    }
    for c in n["capacitors"].as_array().unwrap() {
        let b = c["bus"].as_str().unwrap();
        let x_c = (f(&c["kv"]) * 1e3).powi(2) / (f(&c["kvar"]) * 1e3);
        let z = C(0.0, f(&c["reactor_x_ohm"]) * fr - x_c / fr);
        add(b, v[b] / z);
    }
    for d in n["dgs"].as_array().unwrap() {
        let b = d["bus"].as_str().unwrap();
        let st = &s["dgs"][d["name"].as_str().unwrap()];
        let vt = C::polar(
            f(&st["v_pu"]) * f(&d["kv"]) * 1e3 / 3f64.sqrt(),
            f(&st["angle_deg"]),
        );
        let i = (vt - v[b]) / C(f(&d["coupling"]["r_ohm"]), f(&d["coupling"]["x_ohm"]) * fr);
        add(b, i.scale(-1.0));
        // The DG's output is what its terminal drives into the coupling inductor.
        let sd = (vt * i.conj()).scale(3.0);
        let (p, q) = (f(&st["p_w"]), f(&st["q_var"]));
        let scale = p.hypot(q);
        assert!(
            (sd.0 - p).abs() < 1e-6 * scale && (sd.1 - q).abs() < 1e-6 * scale,
            "{}: 3·V·conj(I) = {sd:?}, steady.json {p} W, {q} var",
            d["name"]
        );
    }
    for (b, (sum, scale)) in &out {
        assert!(
            sum.abs() <= 1e-6 * scale,
            "KCL at bus {b}: residual {} A of {scale} A",
            sum.abs()
        );
    }
    let load_w = f(&s["power"]["load_w"]);
    assert!(
        (p_load - load_w).abs() < 1e-6 * load_w,
        "{p_load} vs {load_w}"
    );
}

/// Σ DG output = loads + series losses + coupling losses (the plant's power balance), and the
/// DGs' outputs add up to it.
fn check_power_balance(dir: &Path) {
    let s = json(&dir.join("steady.json"));
    let p = &s["power"];
    let dg = f(&p["dg_w"]);
    let parts = f(&p["load_w"]) + f(&p["series_w"]) + f(&p["coupling_w"]);
    assert!((dg - parts).abs() < 1e-6 * dg, "{dg} W vs {parts} W");
    let sum: f64 = s["dgs"]
        .as_object()
        .unwrap()
        .values()
        .map(|d| f(&d["p_w"]))
        .sum();
    assert!((sum - dg).abs() < 1e-6 * dg, "{sum} vs {dg}");
}

#[test]
fn the_steady_state_obeys_kirchhoff_and_balances_power() {
    let dir = tempfile::tempdir().unwrap();
    export("paper", &dir.path().join("paper"));
    check_kcl(&dir.path().join("paper"));
    check_power_balance(&dir.path().join("paper"));
    let s = feeder(dir.path());
    export(&s, &dir.path().join("feeder"));
    check_kcl(&dir.path().join("feeder"));
    check_power_balance(&dir.path().join("feeder"));
    export("ieee34", &dir.path().join("ieee34"));
    check_kcl(&dir.path().join("ieee34"));
    check_power_balance(&dir.path().join("ieee34"));
}

// ---- network.dss ----

/// One command of the script: its verb, its object (`Line.l12`) and its `key=value`s (values
/// in brackets kept whole).
#[derive(Debug)]
struct Cmd {
    verb: String,
    object: String,
    props: Vec<(String, String)>,
}

fn tokens(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth) = (Vec::new(), String::new(), 0);
    for c in line.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            _ => {}
        }
        if c.is_whitespace() && depth == 0 {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
        } else {
            cur.push(c);
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

fn parse_dss(text: &str) -> Vec<Cmd> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('!'))
        .map(|l| {
            let t = tokens(l);
            let verb = t[0].to_lowercase();
            let (object, rest) = if verb == "new" {
                (t[1].clone(), &t[2..])
            } else {
                (String::new(), &t[1..])
            };
            let props = rest
                .iter()
                .map(|kv| {
                    let (k, v) = kv
                        .split_once('=')
                        .unwrap_or_else(|| panic!("`{kv}` in `{l}` is not key=value"));
                    (k.to_lowercase(), v.to_string())
                })
                .collect();
            Cmd {
                verb,
                object,
                props,
            }
        })
        .collect()
}

impl Cmd {
    fn get(&self, k: &str) -> &str {
        self.props
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
            .unwrap_or_else(|| panic!("{} has no {k}", self.object))
    }
    fn num(&self, k: &str) -> f64 {
        self.get(k).parse().unwrap()
    }
}

#[test]
fn the_dss_script_holds_the_expected_elements() {
    let dir = tempfile::tempdir().unwrap();
    let s = feeder(dir.path());
    let out = dir.path().join("out");
    export(&s, &out);
    let n = json(&out.join("network.json"));
    let st = json(&out.join("steady.json"));
    let cmds = parse_dss(&std::fs::read_to_string(out.join("network.dss")).unwrap());
    let verbs: Vec<&str> = cmds.iter().map(|c| c.verb.as_str()).collect();
    assert_eq!(verbs[0], "clear");
    assert_eq!(verbs.last(), Some(&"solve"));
    let pos = |v: &str| verbs.iter().position(|x| *x == v).unwrap();
    let set = |k: &str| {
        cmds.iter()
            .position(|c| c.verb == "set" && c.props.iter().any(|(key, _)| key == k))
            .unwrap_or_else(|| panic!("no Set {k}"))
    };
    assert!(set("frequency") < pos("calcvoltagebases"));
    let f_s = f(&st["f_hz"]);
    close(cmds[set("frequency")].num("frequency"), f_s);
    assert_eq!(
        cmds[set("defaultbasefrequency")].num("defaultbasefrequency"),
        60.0
    );
    let of = |class: &str| -> Vec<&Cmd> {
        cmds.iter()
            .filter(|c| {
                c.verb == "new" && c.object.to_lowercase().starts_with(&format!("{class}."))
            })
            .collect()
    };
    let count = |k: &str| n[k].as_array().unwrap().len();
    let circuit = of("circuit");
    assert_eq!(circuit.len(), 1);
    let dg1 = &st["dgs"]["DG1"];
    assert_eq!(circuit[0].get("bus1"), "dg1_t");
    close(circuit[0].num("pu"), f(&dg1["v_pu"]));
    close(circuit[0].num("angle"), f(&dg1["angle_deg"]));
    close(circuit[0].num("frequency"), f_s);
    let lines = of("line");
    assert_eq!(lines.len(), count("lines") + count("dgs"));
    for l in n["lines"].as_array().unwrap() {
        let c = lines
            .iter()
            .find(|c| c.object == format!("Line.{}", l["name"].as_str().unwrap()))
            .unwrap();
        assert_eq!(c.get("bus1"), l["from"]);
        assert_eq!(c.get("bus2"), l["to"]);
        close(c.num("r1"), f(&l["r_ohm"]));
        close(c.num("x1"), f(&l["x_ohm"]));
        close(c.num("x0"), f(&l["x_ohm"]));
        assert_eq!((c.get("length"), c.get("units")), ("1", "none"));
        assert_eq!((c.get("c1"), c.get("c0")), ("0", "0"));
    }
    let xf = of("transformer");
    assert_eq!(xf.len(), count("transformers"));
    for t in n["transformers"].as_array().unwrap() {
        let c = xf
            .iter()
            .find(|c| c.object == format!("Transformer.{}", t["name"].as_str().unwrap()))
            .unwrap();
        let tap = f(&t["tap"]);
        assert_eq!(c.get("windings"), "2");
        assert_eq!(c.get("conns"), "[wye wye]");
        assert_eq!(c.get("taps"), format!("[1 {tap}]"));
        for k in ["%noloadloss", "%imag", "ppm_antifloat"] {
            assert_eq!(c.get(k), "0", "no shunt at a transformer in the model");
        }
        assert!((c.num("xhl") * tap * tap - f(&t["x_pct"])).abs() < 1e-12);
    }
    let loads = of("load");
    assert_eq!(loads.len(), count("loads"));
    for l in n["loads"].as_array().unwrap() {
        let c = loads
            .iter()
            .find(|c| c.object == format!("Load.{}", l["name"].as_str().unwrap()))
            .unwrap();
        let model = l["model"].as_str().unwrap();
        let want = match model {
            "impedance" => "2",
            "current" => "5",
            _ => "1",
        };
        assert_eq!(c.get("model"), want, "{}", l["name"]);
        assert_eq!(c.num("vminpu"), 0.85);
        assert_eq!(c.num("vmaxpu"), 1.15);
        if model != "impedance" {
            assert!((c.num("kw") * 1e3 - f(&l["p_w"])).abs() < 1e-9);
            assert!((c.num("kvar") * 1e3 - f(&l["q_var"])).abs() < 1e-9);
        } else {
            // At the steady frequency: the same R, X scaled by f_s/f_n.
            let z = C(f(&l["r_ohm"]), f(&l["x_ohm"]) * f_s / 60.0);
            let v2 = (c.num("kv") * 1e3).powi(2);
            let s = C(v2, 0.0) / z.conj();
            assert!((c.num("kw") * 1e3 - s.0).abs() < 1e-6 * s.0);
            assert!((c.num("kvar") * 1e3 - s.1).abs() < 1e-6 * s.0);
        }
    }
    assert_eq!(of("capacitor").len(), count("capacitors"));
    let caps = of("capacitor");
    // c3: 10 kvar at 4.16 kV behind 6 %: XL = 0.06 · 4160²/10e3 Ω.
    assert!((caps[0].num("xl") - 0.06 * 4160.0f64.powi(2) / 1e4).abs() < 1e-9);
    assert_eq!(
        caps[0].get("r"),
        "0",
        "a lossless reactor (OpenDSS's default R is XL/1000)"
    );
    let gens = of("generator");
    assert_eq!(gens.len(), count("dgs") - 1);
    for g in gens {
        let name = g.object.split_once('.').unwrap().1;
        let d = &st["dgs"][name];
        assert_eq!(g.get("model"), "1");
        assert_eq!(g.get("bus1"), format!("{}_t", name.to_lowercase()));
        assert!((g.num("kw") * 1e3 - f(&d["p_w"])).abs() < 1e-9);
        assert!((g.num("kvar") * 1e3 - f(&d["q_var"])).abs() < 1e-9);
    }
    // Every bus an element names is a bus or a DG terminal.
    let mut known: Vec<String> = n["buses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["name"].as_str().unwrap().to_string())
        .collect();
    known.extend(
        n["dgs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d["terminal"].as_str().unwrap().to_string()),
    );
    for c in cmds.iter().filter(|c| c.verb == "new") {
        for (k, v) in &c.props {
            let named: Vec<&str> = match k.as_str() {
                "bus1" | "bus2" => vec![v.as_str()],
                "buses" => v
                    .trim_matches(|c| c == '[' || c == ']')
                    .split(' ')
                    .collect(),
                _ => continue,
            };
            for b in named {
                assert!(
                    known.iter().any(|x| x == b),
                    "{}: unknown bus {b}",
                    c.object
                );
            }
        }
    }
}

// ---- single-line.png ----

#[test]
fn the_single_line_diagram_is_a_picture_with_the_graph_on_it() {
    let dir = tempfile::tempdir().unwrap();
    export("paper", dir.path());
    let file = std::fs::File::open(dir.path().join("single-line.png")).unwrap();
    let mut decoder = png::Decoder::new(file);
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(
        info.width >= 900 && info.height >= 300,
        "{}×{}",
        info.width,
        info.height
    );
    let px = info.color_type.samples();
    assert!(px >= 3);
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(px).collect();
    let inked = pixels
        .iter()
        .filter(|p| p[0] < 200 || p[1] < 200 || p[2] < 200)
        .count();
    let share = inked as f64 / pixels.len() as f64;
    assert!(
        share > 0.01 && share < 0.5,
        "{:.3} of the pixels drawn",
        share
    );
    // The communication graph (orange), the leaders (red) and the DGs (green) are drawn.
    let has = |r: u8, g: u8, b: u8| pixels.iter().any(|p| p[0] == r && p[1] == g && p[2] == b);
    assert!(has(230, 120, 10), "no communication arc");
    assert!(has(200, 30, 40), "no leader");
    assert!(has(30, 130, 50), "no DG");
}

// ---- errors ----

#[test]
fn an_unknown_scenario_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = resync_plant("no-such-scenario", &dir.path().join("out"));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-scenario"), "{err}");
    assert!(!dir.path().join("out").exists());
}

#[test]
fn an_unwritable_out_dir_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    let o = resync_plant("paper", &file.join("out"));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cannot create") && err.contains("a-file/out"),
        "{err}"
    );
}

#[test]
fn a_plant_without_bus_voltages_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = plant_model::PlantParams::paper_4dg();
    p.bus.clear();
    p.n_bus = 4;
    let s = scenario_with_plant(dir.path(), "nokv", "nokv-plant.toml", &p.to_toml_string());
    let out = dir.path().join("out");
    let o = resync_plant(&s, &out);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bus \"1\" has no nominal voltage"), "{err}");
    assert!(err.contains("[[bus]]"), "{err}");
    assert!(!out.exists(), "nothing is written");
}
