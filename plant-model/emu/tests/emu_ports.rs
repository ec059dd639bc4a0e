//! One link per DG (`EmuConfig::per_dg_links`): four ports, each driven by its own test
//! socket with the 1-DG maps. Lockstep equals an in-process `Plant` bit for bit and advances
//! only once every port sent its frame for the period; in realtime a silent port's watchdog
//! zeroes its DG alone and a restarted controller is taken back; the configurations the
//! ports do not support are refused at `open`. Waits are on events, with generous deadlines.

mod emu_common;

use std::time::{Duration, Instant};

use emu_common::{assert_bits, start, start_ports, Frame, TestCtrl};
use hil_bridge::link::LinkConfig;
use hil_bridge::signals::SignalMap;
use hil_bridge::wire::Format;
use op5650_emu::{
    EmuConfig, EmuError, EmuMode, Emulator, ExitReason, PerDgLinksError, Reply, MODE_RUN, MODE_SYNC,
};
use plant_model::actuation::ActuationFaults;
use plant_model::attack::{Attack, AttackConfig, Channel, Shape, Signal};
use plant_model::{DgMeasurement, Plant, PlantParams};

const H: f64 = 1e-3;

/// The reply echoing `echo` on a port; its plant seq must be `got`, the frames that port
/// received so far (counted here).
fn recv(ctrl: &mut TestCtrl, echo: u32, got: &mut u32) -> Frame {
    let f = ctrl.recv_echo(echo);
    assert_eq!(f.hdr_seq, *got, "plant seq counted per port");
    assert_eq!(ctrl.plant.seq(&f.values), *got);
    *got += 1;
    f
}

/// Assert a port's frame carries DG `dg` (0-based) of the reference, alone, as `dg1`.
fn assert_port_frame(ctrl: &TestCtrl, f: &Frame, m: &[DgMeasurement], dg: usize, what: &str) {
    assert_eq!(i32::from(f.source), dg as i32 + 1, "{what}: dev_id");
    assert_eq!(f.values.len(), ctrl.plant.len, "{what}: a 1-DG frame");
    assert_bits(ctrl, f, &m[dg..=dg], &format!("{what}, DG {}", dg + 1));
}

fn attack() -> AttackConfig {
    AttackConfig {
        preset: None,
        signals: vec![Signal {
            dg: 2,
            channel: Channel::F,
            from: 0.03,
            to: f64::INFINITY,
            shape: Shape::Exponential { rho: 0.25, b: 0.8 },
        }],
        ..Default::default()
    }
}

/// The rates port `p` sends for period `k`: constant for the first `CONSTANT` periods, then
/// new every period (so a period advanced before every port's frame came would use a stale
/// rate and differ from the reference).
fn rates(k: u64, p: usize) -> (f64, f64) {
    const CONSTANT: u64 = 100;
    let base = (0.3 * (p as f64 + 1.0), -2.0 + p as f64);
    if k < CONSTANT {
        base
    } else {
        (base.0 + 0.01 * k as f64, base.1 - 0.02 * k as f64)
    }
}

#[test]
fn lockstep_four_ports_bit_for_bit_and_waits_for_every_port() {
    let att_cfg = attack();
    let a2 = att_cfg.clone();
    let mut emu = start_ports(move |c| {
        c.mode = EmuMode::Lockstep;
        c.attack = a2;
    });
    let ctrls = &mut emu.ctrls;
    let n = ctrls.len();
    assert_eq!(n, 4);
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let att = Attack::new(&att_cfg, n).unwrap();
    let mut m = vec![DgMeasurement::default(); n];
    let mut mu = vec![(0.0, 0.0); n];
    let (mut u_f, mut u_v) = (vec![0.0; n], vec![0.0; n]);
    // Per port: the next controller seq, the plant frames it received (its plant seq).
    let mut seq = vec![0u32; n];
    let mut got = vec![0u32; n];

    // Sync on every port: the measurement at t = 0, nothing advanced.
    plant.measure(&mut m);
    for (p, ctrl) in ctrls.iter_mut().enumerate() {
        ctrl.send(0, MODE_SYNC, &[]);
        let f = recv(ctrl, 0, &mut got[p]);
        assert_eq!(ctrl.t_sim(&f), 0.0);
        assert_port_frame(ctrl, &f, &m, p, "sync");
    }

    const K: u64 = 120;
    for k in 0..K {
        let t = k as f64 * H;
        // Every port but `last` sends its run frame; `last` sends a sync first.
        let last = (k % n as u64) as usize;
        for (p, ctrl) in ctrls.iter_mut().enumerate().filter(|(p, _)| *p != last) {
            seq[p] += 1;
            ctrl.send(seq[p], MODE_RUN, &[rates(k, p)]);
        }
        let probe = &mut ctrls[last];
        seq[last] += 1;
        probe.send(seq[last], MODE_SYNC, &[]);
        let f = recv(probe, seq[last], &mut got[last]);
        assert_eq!(
            ctrls[last].t_sim(&f).to_bits(),
            t.to_bits(),
            "advanced early"
        );
        assert_port_frame(&ctrls[last], &f, &m, last, &format!("probe {k}"));
        for (p, ctrl) in ctrls.iter_mut().enumerate().filter(|(p, _)| *p != last) {
            assert!(ctrl.nothing_queued(), "period {k}: port {p} answered early");
        }
        seq[last] += 1;
        ctrls[last].send(seq[last], MODE_RUN, &[rates(k, last)]);

        att.eval(t, &mut mu);
        for p in 0..n {
            u_f[p] = rates(k, p).0 + mu[p].0;
            u_v[p] = rates(k, p).1 + mu[p].1;
        }
        plant.set_rates(&u_f, &u_v);
        plant.advance(H).unwrap();
        plant.measure(&mut m);
        for (p, ctrl) in ctrls.iter_mut().enumerate() {
            let f = recv(ctrl, seq[p], &mut got[p]);
            assert_eq!(ctrl.t_sim(&f).to_bits(), ((k + 1) as f64 * H).to_bits());
            assert_port_frame(ctrl, &f, &m, p, &format!("period {k}"));
            if k == 50 && p == 0 {
                // Its reply lost: the repeat is answered again on that port, not advanced.
                ctrl.send(seq[p], MODE_RUN, &[rates(k, p)]);
                let again = recv(ctrl, seq[p], &mut got[p]);
                assert_eq!(again.values[1..], f.values[1..], "same content");
            }
        }
    }

    let (ctrls, r) = emu.stop_and_join();
    assert_eq!(r.exit, ExitReason::Stopped);
    assert_eq!(r.periods, K);
    assert_eq!(r.final_time_s.to_bits(), (K as f64 * H).to_bits());
    assert_eq!(r.ports.len(), n);
    for (p, pr) in r.ports.iter().enumerate() {
        let probes = (0..K).filter(|k| (k % n as u64) as usize == p).count() as u64;
        assert_eq!(pr.dg, p + 1);
        assert_eq!(pr.local_addr, Some(ctrls[p].emu), "the port's own socket");
        assert_eq!(pr.frames_applied, K);
        assert_eq!(pr.frames_received, 1 + K + probes);
        assert_eq!(pr.frames_sent, u64::from(got[p]));
        assert_eq!(pr.link.sent, pr.frames_sent);
        assert_eq!(pr.rejected, 0);
        assert_eq!(pr.duplicates_replied, u64::from(p == 0));
        assert_eq!(pr.last_controller_seq, Some(seq[p]));
    }
    assert_eq!(r.frames_applied, n as u64 * K);
    assert_eq!(r.duplicates_replied, 1);
    assert_eq!(
        r.frames_sent,
        got.iter().map(|&g| u64::from(g)).sum::<u64>()
    );
    assert_eq!(r.link.sent, r.frames_sent);
    assert_eq!(r.final_setpoints[3].0.to_bits(), m[3].omega_n.to_bits());
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["ports"].as_array().map(Vec::len), Some(n));
    assert_eq!(json["ports"][2]["dg"], 3);
}

/// The (ω_n, V_n) bits of the port's DG in one of its frames.
fn setpoint(ctrl: &TestCtrl, f: &Frame) -> (u64, u64) {
    let m = ctrl.dg(f)[0];
    (m.omega_n.to_bits(), m.v_n.to_bits())
}

#[test]
fn realtime_silent_port_trips_alone_and_a_restart_is_taken_back() {
    let mut emu = start_ports(|c| {
        c.mode = EmuMode::Realtime;
        c.period_s = H;
        c.watchdog_after_s = 0.05;
    });
    let ctrls = &mut emu.ctrls;
    let n = ctrls.len();
    const SILENT: usize = 1; // port 2
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seq = vec![0u32; n];
    // One round: a frame from every port, answered with a run frame by the ports in `talk`.
    let round = |ctrls: &mut [TestCtrl], seq: &mut [u32], talk: &dyn Fn(usize) -> bool| {
        assert!(Instant::now() < deadline, "the test's deadline passed");
        let mut frames = Vec::with_capacity(ctrls.len());
        for (p, ctrl) in ctrls.iter_mut().enumerate() {
            let f = ctrl
                .recv(Duration::from_secs(10))
                .expect("the port keeps sending");
            assert_eq!(i32::from(f.source), p as i32 + 1, "dev_id");
            // Frame s of a port is sent after s + 1 periods, on every port alike.
            let t = ((f.hdr_seq + 1) as f64 * H).to_bits();
            assert_eq!(ctrl.t_sim(&f).to_bits(), t, "t_sim of port {p}");
            if talk(p) {
                ctrl.send(seq[p], MODE_RUN, &[(1.0, 2.0)]);
                seq[p] += 1;
            }
            frames.push(setpoint(ctrl, &f));
        }
        frames
    };

    // Everyone talks for 100 rounds at least (so a restart at 0 is a jump back the link
    // sees), until every DG's setpoints moved.
    let first = round(ctrls, &mut seq, &|_| true);
    loop {
        let now = round(ctrls, &mut seq, &|_| true);
        if seq[0] >= 100 && now.iter().zip(&first).all(|(a, b)| a.0 != b.0) {
            break;
        }
    }

    // Port 2 goes silent: its DG's setpoints freeze (20 frames alike) while the others' move.
    let talk = |p: usize| p != SILENT;
    let mut frozen = round(ctrls, &mut seq, &talk);
    let (mut same, mut start_others) = (1, frozen.clone());
    loop {
        let now = round(ctrls, &mut seq, &talk);
        if now[SILENT] == frozen[SILENT] {
            same += 1;
        } else {
            (same, frozen, start_others) = (1, now.clone(), now.clone());
        }
        let others_moved = (0..n)
            .filter(|&p| p != SILENT)
            .all(|p| now[p].0 != start_others[p].0);
        if same >= 20 && others_moved {
            break;
        }
    }

    // The controller of port 2 restarts: seq from 0 again. Its DG moves again.
    seq[SILENT] = 0;
    loop {
        let now = round(ctrls, &mut seq, &|_| true);
        if now[SILENT] != frozen[SILENT] {
            break;
        }
    }

    let (_, r) = emu.stop_and_join();
    assert_eq!(r.exit, ExitReason::Stopped);
    let silent = &r.ports[SILENT];
    assert!(silent.watchdog_trips >= 1, "{silent:?}");
    assert!(silent.watchdog_recoveries >= 1);
    assert!(silent.watchdog_periods >= 20, "{}", silent.watchdog_periods);
    assert_eq!(silent.link.seq.restarts, 1, "the restart was seen");
    for (p, pr) in r.ports.iter().enumerate() {
        assert_eq!(pr.dg, p + 1);
        assert!(pr.frames_applied > 0);
        assert_eq!(pr.frames_sent, r.periods, "every port is sent every period");
    }
    let sum = |f: fn(&op5650_emu::PortReport) -> u64| r.ports.iter().map(f).sum::<u64>();
    assert_eq!(r.watchdog_trips, sum(|p| p.watchdog_trips));
    assert_eq!(r.watchdog_periods, sum(|p| p.watchdog_periods));
    assert_eq!(r.frames_applied, sum(|p| p.frames_applied));
    assert_eq!(r.frames_sent, n as u64 * r.periods);
    assert_eq!(r.link.sent, r.frames_sent);
}

fn per_dg_config(links: usize) -> EmuConfig {
    let any = "127.0.0.1:0".parse().unwrap();
    let link = LinkConfig::new(any, any, Format::OpalAsyncIp);
    let mut cfg = EmuConfig::new(PlantParams::paper_4dg(), link.clone());
    cfg.mode = EmuMode::Lockstep;
    cfg.per_dg_links = Some(vec![link; links]);
    cfg
}

fn refusal(cfg: &EmuConfig) -> PerDgLinksError {
    match Emulator::open(cfg) {
        Err(EmuError::PerDgLinks(why)) => why,
        other => panic!("expected a per_dg_links refusal, got {other:?}"),
    }
}

#[test]
fn configurations_per_dg_links_do_not_support_are_refused() {
    assert_eq!(
        refusal(&per_dg_config(3)),
        PerDgLinksError::Count { links: 3, dgs: 4 }
    );
    assert_eq!(
        refusal(&per_dg_config(5)),
        PerDgLinksError::Count { links: 5, dgs: 4 }
    );
    let mut c = per_dg_config(4);
    c.plant_map = Some(SignalMap::plant_to_controller_default(4));
    assert_eq!(refusal(&c), PerDgLinksError::Maps);
    let mut c = per_dg_config(4);
    c.controller_map = Some(SignalMap::controller_to_plant_default(4));
    assert_eq!(refusal(&c), PerDgLinksError::Maps);
    let mut c = per_dg_config(4);
    c.reply = Reply::OnReceipt;
    assert_eq!(refusal(&c), PerDgLinksError::OnReceipt);
    let mut c = per_dg_config(4);
    c.actuation = ActuationFaults {
        delay_periods: 1,
        ..Default::default()
    };
    assert_eq!(refusal(&c), PerDgLinksError::Actuation);
    let msg = Emulator::open(&c).unwrap_err().to_string();
    assert!(
        msg.contains("per_dg_links") && msg.contains("not supported"),
        "{msg}"
    );
    let msg = Emulator::open(&per_dg_config(3)).unwrap_err().to_string();
    assert!(msg.contains("3 links") && msg.contains("4 DGs"), "{msg}");

    // Four links are served: one bound address each.
    let emu = Emulator::open(&per_dg_config(4)).expect("one link per DG");
    let addrs = emu.local_addrs();
    assert_eq!(addrs.len(), 4);
    assert!(addrs.iter().all(Option::is_some));
    assert_eq!(emu.local_addr(), addrs[0]);
}

/// The single link's report has no `ports` (its JSON is unchanged).
#[test]
fn single_link_report_lists_no_ports() {
    let emu = start(|c| c.mode = EmuMode::Lockstep);
    let (_, r) = emu.stop_and_join();
    assert!(r.ports.is_empty());
    let json = serde_json::to_value(&r).unwrap();
    assert!(json.get("ports").is_none(), "{json}");
    assert!(json.get("link").is_some());
}
