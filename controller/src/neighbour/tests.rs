use super::faults::parse_link_faults;
use super::*;
use crate::graph::Graph;

const H: f64 = 1e-3;
const AGES: AgeBounds = AgeBounds {
    period_s: H,
    stale_after_periods: 2,
    drop_after_periods: 5,
};

fn agent(own: usize, faults: &str) -> (Neighbours, InboxTx, OutboxRx) {
    let g = Graph::new(&crate::paper::graph()).unwrap();
    let ex = exchange();
    let names = ["dg1", "dg2", "dg3", "dg4"];
    let idx = |n: &str| names.iter().position(|x| *x == n).unwrap();
    let faults: Vec<(usize, LinkFault)> = parse_link_faults(faults)
        .unwrap()
        .into_iter()
        .flat_map(|it| {
            let mut v = vec![];
            if idx(&it.to) == own {
                v.push((idx(&it.from), it.fault));
            }
            if it.both && idx(&it.from) == own {
                v.push((idx(&it.to), it.fault));
            }
            v
        })
        .collect();
    let n = Neighbours::new(&g, own, AGES, ex.inbox_rx, ex.outbox, &faults).unwrap();
    (n, ex.inbox_tx, ex.outbox_rx)
}

fn msg(from: u16, k: u64) -> StateMsg {
    StateMsg {
        from,
        k,
        t_s: k as f64 * H,
        omega_n: 300.0 + f64::from(from),
        v_n: 340.0 + f64::from(from),
    }
}

/// Agent dg1 (index 0) listens to dg2 and dg4 (indices 1 and 3) in the paper's ring.
#[test]
fn ages_staleness_and_the_mask() {
    let (mut nb, tx, _out) = agent(0, "");
    let mut meas = [DgMeasurement::default(); 4];
    // Nothing heard: both stale, both bits clear.
    nb.drain(0.0);
    let p = nb.fill(0.0, &mut meas);
    assert_eq!(p & 0b1010, 0);
    for k in 0..5 {
        tx.deliver(msg(1, k));
        tx.deliver(msg(3, k));
    }
    tx.deliver(msg(2, 4)); // dg3 is no in-neighbour of dg1
    tx.deliver(msg(1, 3)); // older than the newest
    nb.drain(4.0 * H);
    assert!(nb.ready_for(4) && !nb.ready_for(5));
    let p = nb.fill(4.0 * H, &mut meas);
    assert_eq!(p & 0b1010, 0b1010);
    assert_eq!((meas[1].omega_n, meas[3].v_n), (301.0, 343.0));
    // dg2 falls silent after k = 4; dg4 goes on. Stale on the third period without news
    // (its value held: still in ξ), dropped on the sixth.
    let mut dropped_at = None;
    for k in 5..20 {
        tx.deliver(msg(3, k));
        nb.drain(k as f64 * H);
        let p = nb.fill(k as f64 * H, &mut meas);
        assert_ne!(p & 0b1000, 0);
        if p & 0b10 == 0 && dropped_at.is_none() {
            dropped_at = Some(k);
        }
        if k < 10 {
            assert_eq!(meas[1].omega_n, 301.0, "held");
        }
    }
    assert_eq!(
        dropped_at,
        Some(10),
        "4 + 5 periods held, dropped on the sixth"
    );
    // dg2 back.
    tx.deliver(msg(1, 20));
    tx.deliver(msg(3, 20));
    nb.drain(20.0 * H);
    assert_ne!(nb.fill(20.0 * H, &mut meas) & 0b10, 0);
    let r = nb.report();
    assert_eq!(r.foreign, 1);
    let dg2 = r.neighbours.iter().find(|(d, ..)| *d == 2).unwrap().1;
    assert_eq!(dg2.not_newer, 1);
    assert_eq!(
        (dg2.stale_events, dg2.fresh_events, dg2.dropped_events),
        (1, 2, 1)
    );
    assert_eq!(dg2.stale_periods, 1 + 13);
    assert_eq!(dg2.dropped_periods, 1 + 10);
    let dg2_events: Vec<_> = r.events.iter().filter(|e| e.dg == 2).collect();
    // fresh (first message), stale at 7, dropped at 10, fresh at 20.
    assert_eq!(dg2_events.len(), 4);
    assert!(dg2_events[1].stale && !dg2_events[1].dropped && dg2_events[1].t_s == 7.0 * H);
    assert_eq!(dg2_events[1].last_msg_t_s, 4.0 * H);
    assert!(dg2_events[2].dropped && dg2_events[2].t_s == 10.0 * H);
    assert!(dg2_events.iter().all(|e| e.assumption1));
    assert!(nb.assumption1_holds());
}

#[test]
fn cut_and_delay_on_one_link_only() {
    let (mut nb, tx, _out) = agent(0, "link=dg1-dg2:cut=0.005..0.010;link=dg4>dg1:delay-ms=2");
    let mut meas = [DgMeasurement::default(); 4];
    for k in 0..20u64 {
        tx.deliver(msg(1, k));
        tx.deliver(msg(3, k));
        nb.drain(k as f64 * H);
        let p = nb.fill(k as f64 * H, &mut meas);
        // dg4's value is 2 periods late: fresh from k = 2, age exactly 2.
        if k >= 2 {
            assert_ne!(p & 0b1000, 0, "k {k}");
        }
        // dg2's messages 5..9 are cut: stale (held, still in ξ) from k = 7 until k = 10.
        assert_ne!(p & 0b10, 0, "k {k}");
    }
    let r = nb.report();
    let c = |d: usize| r.neighbours.iter().find(|(x, ..)| *x == d).unwrap().1;
    assert_eq!(c(2).fault_cut, 5);
    assert_eq!(
        (c(2).stale_events, c(2).stale_periods, c(2).dropped_events),
        (1, 3, 0)
    );
    assert_eq!(c(4).max_age_periods, 2);
}

#[test]
fn a_fault_on_a_link_the_graph_lacks_is_refused() {
    let g = Graph::new(&crate::paper::graph()).unwrap();
    let ex = exchange();
    let f = parse_link_faults("link=dg3>dg1:loss=0.1").unwrap()[0].fault;
    let e = Neighbours::new(&g, 0, AGES, ex.inbox_rx, ex.outbox, &[(2, f)]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "fault on dg3 → dg1: dg1 does not listen to dg3 in the graph"
    );
}

#[test]
fn assumption1_without_in_edges() {
    let g = Graph::new(&crate::paper::graph()).unwrap();
    // dg2 (index 1) listens to dg1 and dg3; dropping both leaves it unreachable.
    assert!(g.assumption1_without(1, &[0]));
    assert!(!g.assumption1_without(1, &[0, 2]));
    // dg4 likewise.
    assert!(!g.assumption1_without(3, &[0, 2]));
}

#[test]
fn publish_reaches_the_middleware_side() {
    let (nb, _tx, out) = agent(2, "");
    out.register();
    nb.publish(7, 7.0 * H, 377.0, 340.0);
    let m = out
        .next(std::time::Duration::from_secs(5))
        .unwrap()
        .unwrap();
    assert_eq!((m.from, m.k, m.omega_n), (2, 7, 377.0));
}

/// A full inbox loses its oldest message, not the one arriving: a neighbour's last message
/// (after which it may end and send no more) always reaches the RT side.
#[test]
fn a_full_inbox_makes_room_for_the_newest() {
    let ex = exchange();
    for k in 0..EXCHANGE_CAPACITY as u64 {
        ex.inbox_tx.deliver(msg(1, k));
    }
    assert_eq!(ex.inbox_tx.dropped(), 0);
    ex.inbox_tx.deliver(msg(1, 1000));
    assert_eq!(ex.inbox_tx.dropped(), 1);
    let got: Vec<u64> = ex.inbox_rx.try_iter().map(|m| m.k).collect();
    assert_eq!(got.len(), EXCHANGE_CAPACITY);
    assert_eq!(got[0], 1, "the oldest (k = 0) made room");
    assert_eq!(*got.last().unwrap(), 1000, "the arriving one is kept");
}

/// A replay of captured messages changes nothing the law reads, and each refusal is counted
/// by its reason; a restarted neighbour (its sequence is the plant's period) is taken back at
/// once; a plant restarted under the agent empties the slot.
#[test]
fn replays_forgeries_from_the_future_and_restarts() {
    let (mut nb, tx, _out) = agent(0, "");
    let mut meas = [DgMeasurement::default(); 4];
    let captured: Vec<StateMsg> = (0..50).map(|k| msg(1, k)).collect();
    for k in 0..50u64 {
        tx.deliver(captured[k as usize]);
        tx.deliver(msg(3, k));
        nb.drain(k as f64 * H);
        nb.fill(k as f64 * H, &mut meas);
    }
    // The replay, in order and shuffled, with genuine news between.
    for (i, m) in captured.iter().enumerate().rev() {
        tx.deliver(*m);
        if i % 10 == 0 {
            tx.deliver(StateMsg {
                omega_n: 999.0,
                ..*m
            });
        }
    }
    // Forgeries: a time that is not its period's; a message 2 s ahead.
    tx.deliver(StateMsg {
        t_s: 0.0,
        omega_n: 999.0,
        ..msg(1, 51)
    });
    tx.deliver(StateMsg {
        omega_n: 999.0,
        ..msg(1, 2_050)
    });
    tx.deliver(msg(1, 50));
    nb.drain(50.0 * H);
    nb.fill(50.0 * H, &mut meas);
    assert_eq!(meas[1].omega_n, 301.0, "the genuine value of period 50");
    let c = nb.report().neighbours[0].1;
    assert_eq!(nb.report().neighbours[0].0, 2);
    assert_eq!(
        (c.accepted, c.not_newer, c.bad_time, c.ahead),
        (51, 55, 1, 1)
    );
    // dg2 restarted at period 400: its first message is taken at once.
    tx.deliver(StateMsg {
        omega_n: 302.0,
        ..msg(1, 400)
    });
    nb.drain(400.0 * H);
    nb.fill(400.0 * H, &mut meas);
    assert_eq!(meas[1].omega_n, 302.0);
    // Plant time goes on to period 5 000; then the plant restarts (its time back to 0):
    // dg2's slot is emptied and the new run's first message taken.
    tx.deliver(msg(1, 5_000));
    nb.drain(5_000.0 * H);
    tx.deliver(msg(1, 1));
    nb.drain(1.0 * H);
    assert_ne!(nb.fill(1.0 * H, &mut meas) & 0b10, 0, "dg2 present again");
    let c = nb.report().neighbours[0].1;
    assert_eq!((c.resets, c.accepted, c.not_newer), (1, 54, 55));
}
