//! `network.dss`: the exported network as a standalone OpenDSS script, with each DG as a fixed
//! source at its steady output, so that the reference distribution-feeder tool can solve it and
//! a lab can load it into its own.
//!
//! What the script is (its header says the same to whoever opens it):
//! * Values per phase of the balanced network as in `network.json`: ohms, line-to-line kV,
//!   three-phase kW and kvar, reactances at the nominal frequency (`DefaultBaseFrequency`).
//! * DG1, the model's reference, is the circuit's source: a stiff `Vsource` at its terminal bus
//!   with the steady |V| and angle. DG2…N are `Generator`s of `model=1` (constant kW, kvar) at
//!   their terminals with their steady output. Each DG's coupling inductor is a line from its
//!   terminal to its bus. Lines carry no charging (C1 = C0 = 0), as in the model.
//! * It is solved at the steady frequency. The model's reactances are ω_com·L, and OpenDSS's
//!   `Set Frequency=` scales the reactances of lines, transformers, capacitors and reactors and
//!   the source's impedance with f/f_base in a snapshot power flow (checked with dss-python
//!   0.15.7 against hand-solved circuits). Two things it does not do, handled here:
//!   - a `Vsource` injects only at its own `frequency` (elsewhere OpenDSS treats it as a harmonic
//!     source and the network goes dead), so the source is given `frequency=` the steady one,
//!     and `Set Frequency` comes before `CalcVoltageBases` (whose zero-load solution would
//!     otherwise see no source and pick wrong bases);
//!   - a constant-impedance `Load` (`model=2`) keeps the impedance of its kW and kvar at the base
//!     frequency, while the model's impedance loads are R + jω_com·L; their kW and kvar are
//!     written at the steady frequency (the nominal values in a comment above each).
//!     Constant-current and constant-power loads (`model=5`, `model=1`) do not depend on the
//!     frequency, in OpenDSS as in the model.
//! * A capacitor bank's reactor is lossless in the model: `R=0` is written, since OpenDSS gives
//!   a bank with an `XL` and no `R` a resistance of XL/1000.
//! * Transformers have no magnetising branch and no shunt at all in the model: `%noloadloss=0
//!   %imag=0 ppm_antifloat=0` (OpenDSS's default 1 ppm anti-floating capacitance moved the
//!   feeders' voltages by 4e-4 %).
//! * A transformer's `%Rs` and `XHL` are divided by tap²: the model holds the leakage
//!   impedance at `r_pct`, `x_pct` of kv_to²/kva ohms whatever the tap, while OpenDSS takes a
//!   percentage on the tapped winding voltage (kv_to·tap)²/kva.

use super::network::{ExportError, Network};
use super::steady::Steady;

/// A number as OpenDSS reads it: Rust's shortest round-trip form (no exponent).
fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{x}")
    }
}

/// Characters OpenDSS's parser gives a meaning to (or that end a name).
const RESERVED: &[char] = &[
    '.', '=', '"', '\'', '[', ']', '(', ')', '{', '}', ',', '!', '/', '\\', '|', ';',
];

fn check_name(what: &'static str, name: &str) -> Result<(), ExportError> {
    let bad = |reason: String| ExportError::Name {
        what,
        name: name.to_string(),
        reason,
    };
    if name.is_empty() {
        return Err(bad("an empty name".into()));
    }
    if let Some(c) = name
        .chars()
        .find(|c| c.is_whitespace() || RESERVED.contains(c))
    {
        return Err(bad(format!("OpenDSS cannot read a name with `{c}` in it")));
    }
    Ok(())
}

/// Names OpenDSS compares without case: each must be valid and none may repeat.
fn check_unique<'a>(
    what: &'static str,
    names: impl IntoIterator<Item = &'a str>,
) -> Result<(), ExportError> {
    let mut seen: Vec<String> = Vec::new();
    for n in names {
        check_name(what, n)?;
        let lower = n.to_lowercase();
        if seen.contains(&lower) {
            return Err(ExportError::Name {
                what,
                name: n.to_string(),
                reason: "named twice (OpenDSS does not tell upper from lower case)".into(),
            });
        }
        seen.push(lower);
    }
    Ok(())
}

/// The OpenDSS model number of a load model name.
fn load_model(model: &str) -> u8 {
    match model {
        "current" => 5,
        "power" => 1,
        _ => 2,
    }
}

/// The script. Errors name a bus or element that OpenDSS could not tell from another or read.
pub fn script(net: &Network, steady: &Steady) -> Result<String, ExportError> {
    check_unique(
        "bus",
        net.buses
            .iter()
            .map(|b| b.name.as_str())
            .chain(net.dgs.iter().map(|d| d.terminal.as_str())),
    )?;
    let coupling: Vec<String> = net.dgs.iter().map(|d| coupling_name(&d.name)).collect();
    check_unique(
        "line",
        net.lines
            .iter()
            .map(|l| l.name.as_str())
            .chain(coupling.iter().map(String::as_str)),
    )?;
    check_unique(
        "transformer",
        net.transformers.iter().map(|t| t.name.as_str()),
    )?;
    check_unique("load", net.loads.iter().map(|l| l.name.as_str()))?;
    check_unique("capacitor", net.capacitors.iter().map(|c| c.name.as_str()))?;
    check_unique("dg", net.dgs.iter().map(|d| d.name.as_str()))?;
    let dg1 = net.dgs.first().expect("a validated plant has a DG");
    let s1 = steady.dgs.get(&dg1.name).expect("settled with every DG");
    let f_s = steady.f_hz;
    let f_n = net.f_nominal_hz;
    let circuit: String = net
        .scenario
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();

    let mut s = String::new();
    put(
        &mut s,
        format!(
            "! network.dss: scenario `{}`, written by `resync plant` (resync {}).",
            net.scenario,
            env!("CARGO_PKG_VERSION")
        ),
    );
    put(&mut s, "! The plant's balanced network, standalone: `Redirect network.dss` compiles and solves it.");
    put(
        &mut s,
        "! Per phase: ohms, line-to-line kV, three-phase kW and kvar; reactances at the nominal",
    );
    put(
        &mut s,
        format!(
        "! frequency {} Hz (as network.json). Steady state of primary control alone (steady.json):",
        num(f_n)
    ),
    );
    put(
        &mut s,
        format!(
        "! f = {} Hz. {} is the source (stiff, at its terminal {} with the steady |V| and angle),",
        num(f_s),
        dg1.name,
        dg1.terminal
    ),
    );
    put(&mut s, "! the other DGs constant-kW/kvar generators at their terminals, each DG's coupling inductor");
    put(&mut s, "! a line from its terminal to its bus. Solved at the steady frequency: `Set Frequency` scales");
    put(&mut s, "! the reactances of lines, transformers, capacitors and the source, as the model's w*L; the");
    put(&mut s, "! source's `frequency` must be the same (OpenDSS injects a Vsource at its own frequency only).");
    put(&mut s, "! A model=2 load keeps its base-frequency impedance in OpenDSS: impedance loads' kW/kvar are");
    put(&mut s, "! written at the steady frequency. Transformers' %Rs and XHL are divided by tap^2 (the model");
    put(
        &mut s,
        "! holds the leakage ohms on kv_to^2/kva; OpenDSS takes percent on (kv_to*tap)^2/kva).",
    );
    put(&mut s, "Clear");
    put(&mut s, format!("Set DefaultBaseFrequency={}", num(f_n)));
    put(
        &mut s,
        format!(
            "New Circuit.{circuit} phases=3 bus1={} basekv={} pu={} angle={} frequency={} \
         Z1=[0.000001 0.000001] Z0=[0.000001 0.000001]",
            dg1.terminal,
            num(dg1.kv),
            num(s1.v_pu),
            num(s1.angle_deg),
            num(f_s)
        ),
    );
    let line = |name: &str, from: &str, to: &str, r: f64, x: f64| {
        format!(
            "New Line.{name} phases=3 bus1={from} bus2={to} length=1 units=none R1={r} X1={x} \
             R0={r} X0={x} C1=0 C0=0",
            r = num(r),
            x = num(x)
        )
    };
    if !net.lines.is_empty() {
        put(
            &mut s,
            "! Lines: R and X per phase in ohms (length=1 units=none), no charging.",
        );
    }
    for l in &net.lines {
        put(&mut s, line(&l.name, &l.from, &l.to, l.r_ohm, l.x_ohm));
    }
    if !net.transformers.is_empty() {
        put(
            &mut s,
            "! Transformers and regulators: wye-wye, the tap on winding 2.",
        );
    }
    for t in &net.transformers {
        let t2 = t.tap * t.tap;
        let half_r = t.r_pct / 2.0 / t2;
        put(
            &mut s,
            format!(
                "New Transformer.{} phases=3 windings=2 buses=[{} {}] conns=[wye wye] kvs=[{} {}] \
             kvas=[{kva} {kva}] %Rs=[{r} {r}] XHL={} taps=[1 {}] %noloadloss=0 %imag=0 \
             ppm_antifloat=0",
                t.name,
                t.from,
                t.to,
                num(t.kv_from),
                num(t.kv_to),
                num(t.x_pct / t2),
                num(t.tap),
                kva = num(t.kva),
                r = num(half_r),
            ),
        );
    }
    if !net.loads.is_empty() {
        put(
            &mut s,
            "! Loads: model=2 constant impedance, 5 constant current, 1 constant power.",
        );
    }
    let band = match (net.load_vmin_pu, net.load_vmax_pu) {
        (Some(lo), Some(hi)) => format!(" vminpu={} vmaxpu={}", num(lo), num(hi)),
        _ => String::new(),
    };
    for l in &net.loads {
        let kv = net.bus_kv(&l.bus).expect("a load's bus is a bus");
        let m = load_model(&l.model);
        let (p_w, q_var) = if m == 2 {
            // The impedance at ω_com: X ∝ ω. S = V²/conj(Z) at 1 pu.
            let x = l.x_ohm * f_s / f_n;
            let v2 = (kv * 1e3).powi(2);
            let z2 = l.r_ohm * l.r_ohm + x * x;
            put(
                &mut s,
                format!(
                    "! {}: {} kW, {} kvar at {} Hz; here at the steady {} Hz",
                    l.name,
                    num(l.p_w / 1e3),
                    num(l.q_var / 1e3),
                    num(f_n),
                    num(f_s)
                ),
            );
            (v2 * l.r_ohm / z2, v2 * x / z2)
        } else {
            (l.p_w, l.q_var)
        };
        put(
            &mut s,
            format!(
                "New Load.{} phases=3 conn=wye bus1={} kv={} kW={} kvar={} model={m}{band}",
                l.name,
                l.bus,
                num(kv),
                num(p_w / 1e3),
                num(q_var / 1e3)
            ),
        );
    }
    if !net.capacitors.is_empty() {
        put(
            &mut s,
            "! Capacitor banks behind their reactor (XL in ohms).",
        );
    }
    for c in &net.capacitors {
        put(
            &mut s,
            format!(
                "New Capacitor.{} phases=3 conn=wye bus1={} kv={} kvar={} XL={} R=0",
                c.name,
                c.bus,
                num(c.kv),
                num(c.kvar),
                num(c.reactor_x_ohm)
            ),
        );
    }
    put(&mut s, "! The DGs' coupling inductors, terminal to bus.");
    for (d, name) in net.dgs.iter().zip(&coupling) {
        put(
            &mut s,
            line(
                name,
                &d.terminal,
                &d.bus,
                d.coupling.r_ohm,
                d.coupling.x_ohm,
            ),
        );
    }
    if net.dgs.len() > 1 {
        put(
            &mut s,
            "! DG2..N at their steady output (constant kW, kvar).",
        );
    }
    for d in net.dgs.iter().skip(1) {
        let st = steady.dgs.get(&d.name).expect("settled with every DG");
        put(
            &mut s,
            format!(
            "New Generator.{} phases=3 conn=wye bus1={} kv={} kW={} kvar={} model=1 vminpu=0.5 \
             vmaxpu=1.5",
            d.name,
            d.terminal,
            num(d.kv),
            num(st.p_w / 1e3),
            num(st.q_var / 1e3)
        ),
        );
    }
    let mut bases: Vec<f64> = net.buses.iter().map(|b| b.kv).collect();
    bases.sort_by(|a, b| b.total_cmp(a));
    bases.dedup();
    let bases: Vec<String> = bases.into_iter().map(num).collect();
    put(&mut s, format!("Set VoltageBases=[{}]", bases.join(" ")));
    put(
        &mut s,
        "! The steady frequency before CalcVoltageBases: its zero-load solution needs the source.",
    );
    put(&mut s, format!("Set Frequency={}", num(f_s)));
    put(&mut s, "CalcVoltageBases");
    put(&mut s, "Set Mode=Snapshot");
    put(&mut s, "Set Tolerance=0.0000001");
    put(&mut s, "Set MaxIterations=100");
    put(&mut s, "Solve");
    Ok(s)
}

/// Appends `line` and a newline.
fn put(s: &mut String, line: impl AsRef<str>) {
    s.push_str(line.as_ref());
    s.push('\n');
}

/// The name of DG `name`'s coupling-inductor line (`dg1_coupling`).
pub fn coupling_name(name: &str) -> String {
    format!("{}_coupling", name.to_lowercase())
}
