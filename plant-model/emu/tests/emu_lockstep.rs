//! Lockstep: the emulator over loopback UDP reproduces an in-process `Plant` driven the same
//! way (the order of `resync sim`), bit for bit.

mod emu_common;

use std::time::Duration;

use emu_common::{assert_bits, start};
use op5650_emu::{EmuMode, ExitReason, MODE_FAILSAFE, MODE_RUN, MODE_SYNC};
use plant_model::attack::{Attack, AttackConfig, Channel, Shape, Signal};
use plant_model::{DgMeasurement, Plant, PlantParams};

const H: f64 = 1e-3;

fn reference() -> (Plant, Vec<DgMeasurement>) {
    let p = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let n = p.n_dg();
    (p, vec![DgMeasurement::default(); n])
}

#[test]
fn constant_rates_bit_for_bit() {
    let mut emu = start(|c| c.mode = EmuMode::Lockstep);
    let ctrl = &mut emu.ctrl;
    let (mut plant, mut m) = reference();
    let n = plant.n_dg();
    let rates: Vec<(f64, f64)> = (0..n)
        .map(|i| (0.3 * (i as f64 + 1.0), -2.0 + i as f64))
        .collect();

    // Sync: the measurement at t = 0, nothing advanced.
    ctrl.send(0, MODE_SYNC, &rates);
    let f = ctrl.recv_echo(0);
    plant.measure(&mut m);
    assert_eq!(f.hdr_seq, 0, "the emulator's own counter starts at 0");
    assert_eq!(ctrl.plant.seq(&f.values), 0);
    assert_eq!(ctrl.t_sim(&f), 0.0);
    assert_bits(ctrl, &f, &m, "sync reply");

    // A second sync does not advance either.
    ctrl.send(1, MODE_SYNC, &rates);
    let f = ctrl.recv_echo(1);
    assert_eq!(f.hdr_seq, 1);
    assert_bits(ctrl, &f, &m, "second sync reply");

    let u_f: Vec<f64> = rates.iter().map(|r| r.0).collect();
    let u_v: Vec<f64> = rates.iter().map(|r| r.1).collect();
    const N: u32 = 300;
    for k in 1..=N {
        let seq = k + 1;
        ctrl.send(seq, MODE_RUN, &rates);
        let f = ctrl.recv_echo(seq);
        plant.set_rates(&u_f, &u_v);
        plant.advance(H).unwrap();
        plant.measure(&mut m);
        assert_eq!(f.hdr_seq, seq, "one reply per frame");
        assert_eq!(ctrl.t_sim(&f).to_bits(), (k as f64 * H).to_bits());
        assert_bits(ctrl, &f, &m, &format!("run frame {k}"));
    }
    // The setpoints did move (the rates were applied).
    assert!((m[0].omega_n - 2.0 * std::f64::consts::PI * 60.0 - 0.3 * N as f64 * H).abs() < 1e-9);

    let (_, r) = emu.stop_and_join();
    assert_eq!(r.exit, ExitReason::Stopped);
    assert_eq!(r.frames_applied, u64::from(N));
    assert_eq!(r.sync_frames, 2);
    assert_eq!(r.periods, u64::from(N));
    assert_eq!(r.frames_sent, u64::from(N) + 2);
    assert_eq!(r.rejected, 0);
    assert_eq!(r.final_time_s.to_bits(), (N as f64 * H).to_bits());
    assert_eq!(r.final_setpoints[0].0.to_bits(), m[0].omega_n.to_bits());
}

/// Varying rates, an actuator-side attack starting mid-run, a fail-safe frame and a duplicate:
/// the emulator follows `resync sim`'s order (ū = u + μ(k·h), then advance).
#[test]
fn attack_failsafe_and_duplicate() {
    let attack = AttackConfig {
        preset: None,
        signals: vec![
            Signal {
                dg: 2,
                channel: Channel::F,
                from: 0.05,
                to: f64::INFINITY,
                shape: Shape::Exponential { rho: 0.25, b: 0.8 },
            },
            Signal {
                dg: 4,
                channel: Channel::V,
                from: 0.02,
                to: 0.1,
                shape: Shape::Polynomial { a: 0.35, b: 2.1 },
            },
        ],
        ..Default::default()
    };
    let a2 = attack.clone();
    let mut emu = start(move |c| {
        c.mode = EmuMode::Lockstep;
        c.attack = a2;
    });
    let ctrl = &mut emu.ctrl;
    let (mut plant, mut m) = reference();
    let n = plant.n_dg();
    let att = Attack::new(&attack, n).unwrap();
    let mut mu = vec![(0.0, 0.0); n];
    let mut u_f = vec![0.0; n];
    let mut u_v = vec![0.0; n];

    ctrl.send(0, MODE_SYNC, &[]);
    ctrl.recv_echo(0);
    const N: u64 = 150;
    let mut seq = 0u32;
    let mut applied = 0;
    let mut last = None;
    for k in 0..N {
        seq += 1;
        let t = k as f64 * H;
        let failsafe = k == 60;
        let rates: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                (
                    (k as f64 * 0.01).sin() * (i + 1) as f64,
                    0.5 - i as f64 * 0.2,
                )
            })
            .collect();
        let mode = if failsafe { MODE_FAILSAFE } else { MODE_RUN };
        ctrl.send(seq, mode, &rates);
        let f = ctrl.recv_echo(seq);
        att.eval(t, &mut mu);
        for i in 0..n {
            let (uf, uv) = if failsafe { (0.0, 0.0) } else { rates[i] };
            u_f[i] = uf + mu[i].0;
            u_v[i] = uv + mu[i].1;
        }
        if !failsafe {
            applied += 1;
        }
        plant.set_rates(&u_f, &u_v);
        plant.advance(H).unwrap();
        plant.measure(&mut m);
        assert_bits(ctrl, &f, &m, &format!("step {k}"));
        if k == 100 {
            // Repeat the frame: answered again with the same measurement, not advanced.
            ctrl.send(seq, MODE_RUN, &rates);
            let again = ctrl
                .recv(Duration::from_secs(10))
                .expect("duplicate answered");
            assert_eq!(ctrl.plant.echo_seq(&again.values), Some(seq));
            assert_eq!(again.hdr_seq, f.hdr_seq + 1, "a new plant seq");
            assert_eq!(again.values[1..], f.values[1..], "same content");
        }
        last = Some(f);
    }
    let last = last.unwrap();
    assert_eq!(ctrl.t_sim(&last).to_bits(), (N as f64 * H).to_bits());
    let (_, r) = emu.stop_and_join();
    assert_eq!(r.frames_applied, applied);
    assert_eq!(r.failsafe_frames, 1);
    assert_eq!(r.duplicates_replied, 1);
    assert_eq!(r.periods, N);
    assert_eq!(r.link.seq.duplicated, 1);
}

/// `duration_s` ends a lockstep run after exactly that many periods; idle exit otherwise.
#[test]
fn duration_and_idle_exit() {
    let mut emu = start(|c| {
        c.mode = EmuMode::Lockstep;
        c.duration_s = Some(0.005);
    });
    let ctrl = &mut emu.ctrl;
    ctrl.send(0, MODE_SYNC, &[]);
    ctrl.recv_echo(0);
    for seq in 1..=5 {
        ctrl.send(seq, MODE_RUN, &[]);
        ctrl.recv_echo(seq);
    }
    let r = emu.handle.join().unwrap();
    assert_eq!(r.exit, ExitReason::Duration);
    assert_eq!(r.periods, 5);

    let emu = start(|c| {
        c.mode = EmuMode::Lockstep;
        c.idle_exit_s = 0.2;
        c.watchdog_after_s = 0.05;
    });
    let mut ctrl = emu.ctrl;
    ctrl.send(0, MODE_SYNC, &[]);
    ctrl.recv_echo(0);
    let r = emu.handle.join().unwrap();
    assert_eq!(r.exit, ExitReason::Idle);
    assert_eq!(
        r.watchdog_trips, 1,
        "the silence is reported by the watchdog"
    );
    assert!(r.watchdog_tripped_at_exit);
    assert_eq!(r.periods, 0);
}
