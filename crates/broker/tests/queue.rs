//! The queues between the broker and the loop: bounded, and a hold never crowded out.

use nerve_broker::queue::{ASAP, HOLDS, INBOUND, Inbound, queues};
use nerve_ipc::source;
use nerve_motion::{Command, Scaling};

fn command(id: u64, command: Command) -> Inbound {
    Inbound {
        client: 7,
        id,
        sent_ns: 0,
        brokered_ns: 0,
        at_seq: ASAP,
        source: source::CLIENT,
        command,
        generation: 0,
    }
}

fn a_move(id: u64) -> Inbound {
    command(
        id,
        Command::Move {
            target: [0.0; 8],
            scaling: Scaling::FULL,
        },
    )
}

#[test]
fn a_hold_overtakes_a_full_queue_and_supersedes_what_was_queued_before_it() {
    let (mut looped, mut broker) = queues();
    for id in 0..INBOUND as u64 {
        assert!(broker.push(a_move(id)), "room for {INBOUND}");
    }
    assert!(!broker.push(a_move(999)), "the queue is bounded");
    assert!(broker.push(command(1000, Command::Hold)));
    // Queued after the hold: it stands.
    let mut after = a_move(1001);
    after.command = Command::Hold;
    assert!(broker.push(after));
    // The loop takes the holds first, then meets every earlier move as superseded.
    let first = looped.next_due(0).unwrap();
    assert_eq!(first.id, 1000);
    assert!(!looped.superseded(&first));
    let second = looped.next_due(0).unwrap();
    assert_eq!(second.id, 1001);
    let mut superseded = 0;
    while let Some(c) = looped.next_due(0) {
        assert!(looped.superseded(&c), "{c:?}");
        superseded += 1;
    }
    assert_eq!(superseded, INBOUND);
}

#[test]
fn a_superseded_command_scheduled_for_later_is_dropped_at_once() {
    let (mut looped, mut broker) = queues();
    let mut later = a_move(1);
    later.at_seq = 5_000;
    assert!(broker.push(later));
    assert!(looped.next_due(10).is_none(), "not due before tick 5000");
    assert!(broker.push(command(2, Command::Hold)));
    assert_eq!(looped.next_due(10).unwrap().id, 2);
    let dropped = looped.next_due(10).unwrap();
    assert!(dropped.id == 1 && looped.superseded(&dropped));
    // A command queued after the hold is not superseded.
    assert!(broker.push(a_move(3)));
    let fresh = looped.next_due(11).unwrap();
    assert!(fresh.id == 3 && !looped.superseded(&fresh));
}

#[test]
fn the_brokers_own_hold_waits_for_room_rather_than_being_refused() {
    let (mut looped, mut broker) = queues();
    for id in 0..HOLDS as u64 {
        assert!(broker.push(command(id, Command::Hold)));
    }
    let mut lost = command(100, Command::Hold);
    lost.source = source::CLIENT_LOST;
    broker.push_own_hold(lost);
    broker.retry();
    let taken: Vec<u64> = std::iter::from_fn(|| looped.next_due(0).map(|c| c.id)).collect();
    assert_eq!(taken, (0..HOLDS as u64).collect::<Vec<_>>());
    // Room again: the next wake's retry queues it.
    broker.retry();
    let held = looped.next_due(0).unwrap();
    assert_eq!((held.id, held.source), (100, source::CLIENT_LOST));
    assert!(looped.next_due(0).is_none());
}

#[test]
fn a_scripts_hold_waits_for_its_tick_in_order_and_supersedes_nothing() {
    let (mut looped, mut broker) = queues();
    let mut step = |id: u64, at_seq: u64, c: Command| {
        let mut i = command(id, c);
        i.at_seq = at_seq;
        assert!(broker.push(i));
    };
    step(1, 1000, a_move(0).command);
    step(2, 2000, Command::Hold);
    step(3, 3000, a_move(0).command);
    let mut started = Vec::new();
    for k in 0..4000 {
        while let Some(c) = looped.next_due(k) {
            assert!(!looped.superseded(&c), "{c:?} at {k}");
            started.push((c.id, k));
        }
    }
    assert_eq!(started, [(1, 1000), (2, 2000), (3, 3000)]);
}
