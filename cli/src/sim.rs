//! `resync sim`: the law against the averaged plant in one thread, no sockets, faster than real
//! time and deterministic (the same scenario gives the same bytes).
//!
//! One controller step k at t = k·h: measure the plant → law step (eqs 9/11 or 20–21) →
//! actuator adds the attack (eq 5+) → the plant integrates ū over [t, t + h] (eqs 3–4).

use crate::report::{DgRow, Recorder, Series, StepRow, Summary};
use crate::scenario::Scenario;
use anyhow::Context;
use controller::law::Law;
use hil_bridge::signals::DgMeasurement as Measurement;
use plant_model::actuation::{ActuationFaults, DelayLine};
use plant_model::attack::Attack;
use plant_model::Plant;
use std::path::Path;
use std::time::Instant;

/// ‖e_f‖_∞, ‖e_v‖_∞ of eqs 14–15 from one set of measurements. The leader value seen by a
/// pinned follower is ω_nk = ω_k + m_Pi·P_i = ω_k + (ω_ni − ω_i) (text after eq 11); for a
/// leader pinning several followers their mean is used. Allocates; reporting only.
pub fn containment_errors(law: &Law, meas: &[Measurement]) -> (f64, f64) {
    let g = law.graph();
    let n = g.len();
    let mut lf = Vec::new();
    let mut lv = Vec::new();
    for (k, leader) in g.leaders().iter().enumerate() {
        let pinned: Vec<usize> = (0..n)
            .filter(|&i| g.pins(i).iter().any(|p| p.leader == k))
            .collect();
        let mean = |f: &dyn Fn(&Measurement) -> f64| {
            pinned.iter().map(|&i| f(&meas[i])).sum::<f64>() / pinned.len().max(1) as f64
        };
        lf.push(vec![leader.omega_ref + mean(&|m| m.omega_n - m.omega); n]);
        lv.push(vec![leader.v_ref + mean(&|m| m.v_n - m.v_od); n]);
    }
    let wn: Vec<f64> = meas.iter().map(|m| m.omega_n).collect();
    let vn: Vec<f64> = meas.iter().map(|m| m.v_n).collect();
    let ef = g.containment_error(&wn, &lf).amax();
    let ev = g.containment_error(&vn, &lv).amax();
    (ef, ev)
}

/// The outcome of a run.
pub struct SimOutcome {
    pub summary: Summary,
    pub series: Series,
}

/// Runs the scenario, writing `timeseries.csv` and `summary.json` into `out`. `progress`
/// draws a bar when stderr is a terminal (`crate::progress`).
pub fn run(s: &Scenario, out: &Path, progress: bool) -> anyhow::Result<SimOutcome> {
    run_faulty(s, out, progress, ActuationFaults::default())
}

/// [`run`] with the controller's frames reaching the plant through a [`DelayLine`] with
/// `faults` (delay, jitter, loss by seed; `plant_model::actuation`): frame k is the law's
/// step k, the law is told each step which frame the plant applied (its `echo_seq`,
/// [`Law::note_applied`]). A clean line is bit for bit the direct step.
pub fn run_faulty(
    s: &Scenario,
    out: &Path,
    progress: bool,
    faults: ActuationFaults,
) -> anyhow::Result<SimOutcome> {
    let n = s.graph.followers.len();
    let mut plant = Plant::new(&s.plant)?;
    let mut line = DelayLine::new(faults, &plant, s.period_s())?;
    let mut law = s.build_law();
    let attack: Attack = s.build_attack();
    let h = s.period_s();
    let steps = s.steps();
    let m_p: Vec<f64> = s.plant.dg.iter().map(|d| d.m_p).collect();
    crate::report::prepare_out_dir(out)?;
    let mut rec = Recorder::create(out, &m_p, &s.report, s.duration_s, steps)
        .with_context(|| format!("cannot create {}", out.join("timeseries.csv").display()))?;

    let mut meas = vec![plant_model::DgMeasurement::default(); n];
    let mut law_in = vec![Measurement::default(); n];
    let mut rates = vec![(0.0, 0.0); n];
    let mut mu = vec![(0.0, 0.0); n];
    let mut summary = Summary::start(s);
    // SIGINT/SIGTERM (once `cmd::sim` installed the handlers): stop after the step in hand.
    let stop = controller::rtsys::shutdown_flag();
    let bar = progress
        .then(|| crate::progress::bar("sim", steps))
        .flatten();
    let wall = Instant::now();
    for k in 0..steps {
        let t = k as f64 * h;
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            summary.interrupted = true;
            break;
        }
        plant.measure(&mut meas);
        if let Some(d) = s
            .report
            .envelope()
            .check(meas.iter().map(|m| (m.f_hz, m.v_od)))
        {
            summary.diverged = true;
            summary.diverged_reason = Some(d.to_string());
            summary.diverged_at_s = Some(t);
            break;
        }
        for (dst, m) in law_in.iter_mut().zip(&meas) {
            *dst = op5650_emu::measurement(m);
        }
        // As the firmware does on every plant frame, the first included (no echo yet: L = 0).
        law.note_applied(controller::delay::lag(
            (k as u32).wrapping_sub(1),
            line.echo(),
            k as u32,
        ));
        let r = law.step(t, h, &law_in, &mut rates);
        summary.clamp_events += r.clamps as u64;
        if r.clamps > 0 {
            summary.last_clamp_s = Some(t);
        }
        if let Some(e) = r.authority {
            summary.authority_exceeded.push(e);
        }
        summary.nonfinite_law_values += r.nonfinite as u64;
        attack.eval(t, &mut mu);
        let mut row = StepRow::new(t, n);
        for i in 0..n {
            row.dg[i] = DgRow::new(&law_in[i], law.output(i), mu[i]);
        }
        if !rec.record(&row)? {
            summary.nonfinite_frames += 1;
            summary.diverged = true;
            summary.diverged_reason =
                Some("a non-finite value appeared in the controller step".into());
            summary.diverged_at_s = Some(t);
            break;
        }
        line.offer(k, k as u32, &rates);
        if let Err(e) = line.advance(&mut plant, k, &mu) {
            summary.diverged = true;
            summary.diverged_reason = Some(format!("plant: {e}"));
            summary.diverged_at_s = Some(t + h);
            break;
        }
        crate::progress::update(&bar, k, t);
    }
    crate::progress::finish(bar);
    let elapsed = wall.elapsed().as_secs_f64();
    summary.plant_saturation_events = plant.saturation_events();
    let simulated = rec.rows() as f64 * h;
    summary.realtime_factor = if elapsed > 0.0 {
        simulated / elapsed
    } else {
        0.0
    };
    if let Some(last) = rec.last() {
        let m: Vec<Measurement> = (0..n)
            .map(|i| Measurement {
                omega: 2.0 * std::f64::consts::PI * last.dg[i].f_hz,
                v_od: last.dg[i].vod,
                omega_n: last.dg[i].omega_n,
                v_n: last.dg[i].v_n,
                ..Measurement::default()
            })
            .collect();
        let (ef, ev) = containment_errors(&law, &m);
        summary.containment_error_f = if ef.is_finite() { ef } else { 0.0 };
        summary.containment_error_v = if ev.is_finite() { ev } else { 0.0 };
    }
    let series = rec.finish(&mut summary)?;
    summary.covered_s = summary.steps as f64 * h;
    if summary.interrupted {
        summary.warn(format!(
            "interrupted after {:.3} s of {} s",
            summary.covered_s, s.duration_s
        ));
    }
    summary.clamp_saturated = summary.steps > 0 && summary.clamp_events >= summary.steps;
    crate::report::write_summary(out, &summary)?;
    Ok(SimOutcome { summary, series })
}
