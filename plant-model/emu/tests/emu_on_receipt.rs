//! Lockstep with `Reply::OnReceipt`: each run frame is answered at once with the state as it
//! stands (its rates not yet applied, `echo_seq` = its seq), and the period is advanced after
//! the answer; the next answer shows those rates. Checked bit for bit against an in-process
//! `Plant`.

mod emu_common;

use std::time::Duration;

use emu_common::{assert_bits, start};
use hil_bridge::link::LinkConfig;
use hil_bridge::wire::Format;
use op5650_emu::{EmuConfig, EmuError, EmuMode, Emulator, Reply, MODE_RUN, MODE_SYNC};
use plant_model::{DgMeasurement, Plant, PlantParams};

const H: f64 = 1e-3;

#[test]
fn answer_carries_the_state_before_the_frame_then_the_rates_show() {
    let mut emu = start(|c| {
        c.mode = EmuMode::Lockstep;
        c.reply = Reply::OnReceipt;
    });
    let ctrl = &mut emu.ctrl;
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let n = plant.n_dg();
    let mut m = vec![DgMeasurement::default(); n];
    let rates = |k: u32| -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| (0.4 * f64::from(k) * (i as f64 + 1.0), 1.5 - i as f64))
            .collect()
    };
    let apply = |plant: &mut Plant, r: &[(f64, f64)]| {
        let u_f: Vec<f64> = r.iter().map(|x| x.0).collect();
        let u_v: Vec<f64> = r.iter().map(|x| x.1).collect();
        plant.set_rates(&u_f, &u_v);
        plant.advance(H).unwrap();
    };

    ctrl.send(0, MODE_SYNC, &[]);
    let f = ctrl.recv_echo(0);
    plant.measure(&mut m);
    assert_bits(ctrl, &f, &m, "sync reply");

    // The first run frame: answered with the state at t = 0 (its rates have not acted).
    ctrl.send(1, MODE_RUN, &rates(1));
    let f = ctrl.recv_echo(1);
    assert_eq!(ctrl.echo_raw(&f), 1.0, "echo_seq is the frame's seq");
    assert_eq!(ctrl.t_sim(&f), 0.0, "the time before the step");
    assert_bits(ctrl, &f, &m, "answer to run frame 1 (pre-step state)");

    // Each later answer shows the previous frame's rates, one period on.
    for k in 2..=40u32 {
        ctrl.send(k, MODE_RUN, &rates(k));
        let f = ctrl.recv_echo(k);
        apply(&mut plant, &rates(k - 1));
        plant.measure(&mut m);
        assert_eq!(
            ctrl.t_sim(&f).to_bits(),
            (f64::from(k - 1) * H).to_bits(),
            "frame {k}"
        );
        assert_bits(ctrl, &f, &m, &format!("answer to run frame {k}"));
    }
    let omega_n_before = m[0].omega_n;

    // A duplicate is answered again with the same content and does not advance.
    ctrl.send(40, MODE_RUN, &rates(40));
    let again = ctrl
        .recv(Duration::from_secs(10))
        .expect("duplicate answered");
    assert_eq!(ctrl.echo_raw(&again), 40.0);
    assert_bits(ctrl, &again, &m, "duplicate");

    // The rates of frame 40 show in the next answer.
    ctrl.send(41, MODE_RUN, &rates(41));
    let f = ctrl.recv_echo(41);
    apply(&mut plant, &rates(40));
    plant.measure(&mut m);
    assert_bits(ctrl, &f, &m, "answer to run frame 41");
    assert!(
        m[0].omega_n > omega_n_before,
        "the setpoint moved with u_f > 0"
    );

    let (_, r) = emu.stop_and_join();
    assert_eq!(r.frames_applied, 41);
    assert_eq!(
        r.periods, 41,
        "one period per run frame, none for the duplicate"
    );
    assert_eq!(r.duplicates_replied, 1);
    assert_eq!(r.final_time_s.to_bits(), (41.0 * H).to_bits());
}

/// With `paced_controller` the emulator sleeps after an answer; a frame that comes during the
/// sleep is answered when it ends, not lost.
#[test]
fn paced_controller_answers_every_frame() {
    let mut emu = start(|c| {
        c.mode = EmuMode::Lockstep;
        c.reply = Reply::OnReceipt;
        c.paced_controller = true;
        c.period_s = 0.01;
        c.spin_s = 0.002;
    });
    let ctrl = &mut emu.ctrl;
    for seq in 0..5u32 {
        // Back to back: all but the first arrive while the emulator sleeps.
        ctrl.send(seq, MODE_RUN, &[]);
        ctrl.recv_echo(seq);
    }
    let (_, r) = emu.stop_and_join();
    assert_eq!(r.frames_applied, 5);
    assert_eq!(r.periods, 5);
}

#[test]
fn realtime_refuses_the_lockstep_options() {
    let link = LinkConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        "127.0.0.1:9".parse().unwrap(),
        Format::OpalAsyncIp,
    );
    let mut cfg = EmuConfig::new(PlantParams::paper_4dg(), link);
    cfg.reply = Reply::OnReceipt;
    assert!(matches!(
        Emulator::open(&cfg),
        Err(EmuError::LockstepOnly { key: "reply" })
    ));
    cfg.reply = Reply::AfterStep;
    cfg.paced_controller = true;
    assert!(matches!(
        Emulator::open(&cfg),
        Err(EmuError::LockstepOnly {
            key: "paced_controller"
        })
    ));
}
