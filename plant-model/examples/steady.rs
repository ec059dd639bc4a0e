//! Print the steady state of a plant at t = 0 (after the settle phase).
//! `cargo run -p plant-model --example steady --release [-- PLANT.toml] [V_n0(DG1,DG2) V_n0(DG3,DG4)]`
//! (default: the paper plant).
use plant_model::{DgMeasurement, Plant, PlantParams};

fn main() -> Result<(), plant_model::PlantError> {
    // Optional: `-- V_n0(DG1,DG2) V_n0(DG3,DG4)` to explore the voltage level.
    let mut p = match std::env::args().nth(1).filter(|a| a.ends_with(".toml")) {
        Some(path) => PlantParams::from_toml_str(&std::fs::read_to_string(path).expect("read"))?,
        None => PlantParams::paper_4dg(),
    };
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    if args.len() == 2 {
        for (i, d) in p.dg.iter_mut().enumerate() {
            d.v_n0_v = if i < 2 { args[0] } else { args[1] };
        }
    }
    let plant = Plant::new(&p)?;
    let mut m = vec![DgMeasurement::default(); plant.n_dg()];
    plant.measure(&mut m);
    println!("h = {} s, states = {}", plant.step_size(), plant.n_states());
    println!(
        "{:>4} {:>10} {:>9} {:>9} {:>10} {:>10} {:>9}",
        "DG", "f [Hz]", "v_od [V]", "v_oq [V]", "P [W]", "Q [var]", "m_P·P"
    );
    for (i, (x, d)) in m.iter().zip(&p.dg).enumerate() {
        println!(
            "{:>4} {:>10.5} {:>9.3} {:>9.4} {:>10.1} {:>10.1} {:>9.5}",
            i + 1,
            x.f_hz,
            x.v_od,
            x.v_oq,
            x.p,
            x.q,
            d.m_p * x.p
        );
    }
    let pb = plant.power_balance();
    println!("{pb:?}, KCL residual {:e} A", plant.kcl_residual());
    let mut v = vec![[0.0; 2]; p.bus_count()];
    plant.bus_voltages(&mut v);
    for (b, x) in v.iter().enumerate() {
        let pu = p
            .bus_nominal_kv(b)
            .map(|kv| {
                format!(
                    "{:.4} pu",
                    x[0].hypot(x[1]) / plant_model::params::base_peak_phase_v(kv)
                )
            })
            .unwrap_or_default();
        println!(
            "bus {}: |v| = {:.3} V {pu} {:.3}°",
            p.bus_name(b),
            x[0].hypot(x[1]),
            x[1].atan2(x[0]).to_degrees()
        );
    }
    Ok(())
}
