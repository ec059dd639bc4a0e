//! Controller frames that are not finite, of the wrong length or with an unknown mode are
//! refused and counted, never applied.

mod emu_common;

use emu_common::{assert_bits, start};
use op5650_emu::{EmuMode, MODE_RUN, MODE_SYNC};
use plant_model::{DgMeasurement, Plant, PlantParams};

#[test]
fn nan_and_malformed_frames_are_rejected_not_applied() {
    let mut emu = start(|c| c.mode = EmuMode::Lockstep);
    let ctrl = &mut emu.ctrl;
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let n = plant.n_dg();
    let mut m = vec![DgMeasurement::default(); n];
    plant.measure(&mut m);

    ctrl.send(0, MODE_SYNC, &[]);
    let f = ctrl.recv_echo(0);
    assert_bits(ctrl, &f, &m, "sync");

    let big = vec![(5.0, 50.0); n];
    let len = ctrl.ctrl.len;
    let mut v = vec![0.0; len];
    let mut bad = |ctrl: &mut emu_common::TestCtrl, seq: u32, edit: &dyn Fn(&mut [f64])| {
        ctrl.ctrl.write(&mut v, seq, None, MODE_RUN, &big);
        edit(&mut v);
        ctrl.send_values(seq, &v);
        // Answered unchanged: still echoing the last valid frame (0), time not advanced.
        let f = ctrl.recv_echo(0);
        assert_eq!(ctrl.t_sim(&f), 0.0, "frame {seq} advanced the plant");
        assert_bits(ctrl, &f, &m, &format!("after refused frame {seq}"));
    };
    let uf1 = ctrl.ctrl.dg[0].u_f;
    let uv3 = ctrl.ctrl.dg[2].u_v;
    let mode = ctrl.ctrl.mode.unwrap();
    bad(ctrl, 1, &|v| v[uf1] = f64::NAN);
    bad(ctrl, 2, &|v| v[uv3] = f64::INFINITY);
    bad(ctrl, 3, &|v| v[mode] = 7.0);
    bad(ctrl, 4, &|v| v[mode] = f64::NAN);
    // Wrong lengths: one value short, one too many.
    ctrl.ctrl.write(&mut v, 5, None, MODE_RUN, &big);
    ctrl.send_values(5, &v[..len - 1]);
    ctrl.recv_echo(0);
    // The seq slot is the sequence that counts (docs/protocol.md): frame 6 carries 6 there.
    ctrl.ctrl.write(&mut v, 6, None, MODE_RUN, &big);
    let mut long = v.clone();
    long.push(0.0);
    ctrl.send_values(6, &long);
    ctrl.recv_echo(0);

    // A valid frame is applied as usual, from the untouched state.
    let rates = vec![(0.25, -1.0); n];
    ctrl.send(7, MODE_RUN, &rates);
    let f = ctrl.recv_echo(7);
    plant.set_rates(&[0.25; 4], &[-1.0; 4]);
    plant.advance(1e-3).unwrap();
    plant.measure(&mut m);
    assert_bits(ctrl, &f, &m, "valid frame after the refused ones");

    let (_, r) = emu.stop_and_join();
    assert_eq!(r.rejected, 6);
    assert_eq!(r.rejected_nonfinite, 3, "NaN, inf, NaN mode");
    assert_eq!(r.rejected_mode, 1);
    assert_eq!(r.rejected_length, 2);
    assert_eq!(r.frames_applied, 1);
    assert_eq!(r.periods, 1);
    assert_eq!(r.last_controller_seq, Some(7));
}
