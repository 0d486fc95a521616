//! Who may command a cell and what becomes of each request, scripted: claims, refusals,
//! releases, a client that falls silent or dies, validation, lost requests.

use std::path::PathBuf;

use nerve_broker::arbiter::{Arbiter, Event, Lost, Transport};
use nerve_config::CellConfig;
use nerve_ipc::{CommandSample, reply, source};
use nerve_motion::{Command, CommandKind, Reason, Validator};

const MS: u64 = 1_000_000;

fn arbiter() -> Arbiter {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/paper-two-link-approach.toml");
    let cell = CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    Arbiter::new(Validator::from_cell(&cell), cell.commands.client_timeout_ms)
}

/// Request `seq` of client `client`.
fn request(client: u64, seq: u64, kind: CommandKind) -> CommandSample {
    let mut c = CommandSample {
        client,
        seq,
        id: 100 + seq,
        kind: kind.code(),
        pid: 4242,
        at_seq: u64::MAX,
        velocity_scaling: 1.0,
        acceleration_scaling: 1.0,
        ..Default::default()
    };
    c.name[..3].copy_from_slice(b"one");
    c
}

/// A task-space move to (x, y).
fn move_to(client: u64, seq: u64, x: f64, y: f64) -> CommandSample {
    let mut c = request(client, seq, CommandKind::Move);
    c.space = 1;
    c.count = 2;
    c.points = 1;
    c.values[..2].copy_from_slice(&[x, y]);
    c
}

const SHARED: Transport = Transport::Shared;

#[test]
fn one_client_at_a_time_and_a_second_claim_names_the_holder() {
    let mut a = arbiter();
    let d = a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    assert_eq!(d.reply.result, reply::GRANTED);
    assert!(matches!(d.event, Some(Event::Claimed(o)) if o.client == 1 && o.pid == 4242));
    // Claiming again is fine (and no new event); another client is refused by name.
    let d = a.request(1, &request(1, 1, CommandKind::Claim), SHARED, false);
    assert_eq!((d.reply.result, d.event), (reply::GRANTED, None));
    let d = a.request(2, &request(2, 0, CommandKind::Claim), SHARED, false);
    assert_eq!(d.reply.result, reply::REFUSED);
    assert_eq!(d.reply.reason, Reason::HeldByOther.code());
    assert_eq!((d.reply.holder, d.reply.holder_pid), (1, 4242));
    assert_eq!(&d.reply.holder_name[..4], b"one\0");
    assert!(matches!(d.event, Some(Event::ClaimRefused { holder, .. }) if holder.client == 1));
    assert_eq!(a.counts.claims_refused, 1);
}

#[test]
fn a_client_without_control_moves_nothing() {
    let mut a = arbiter();
    let d = a.request(0, &move_to(7, 0, 1.0, 1.05), SHARED, false);
    assert_eq!(d.reply.result, reply::REFUSED);
    assert_eq!(d.reply.reason, Reason::NotOwner.code());
    assert!(d.inbound.is_none());
    a.request(1, &request(1, 0, CommandKind::Claim), SHARED, false);
    let d = a.request(2, &move_to(7, 1, 1.0, 1.05), SHARED, false);
    assert_eq!(d.reply.reason, Reason::NotOwner.code());
    assert_eq!(a.counts.refused, 2);
}

#[test]
fn the_owners_valid_move_is_queued_in_the_controllers_space() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    let mut c = move_to(1, 1, 0.9, 1.1);
    c.at_seq = 1234;
    c.sent_ns = 5 * MS;
    let d = a.request(6 * MS, &c, SHARED, false);
    assert_eq!(d.reply.result, reply::QUEUED);
    let inbound = d.inbound.expect("queued");
    assert_eq!((inbound.client, inbound.id, inbound.at_seq), (1, 101, 1234));
    assert_eq!((inbound.sent_ns, inbound.brokered_ns), (5 * MS, 6 * MS));
    assert_eq!(inbound.source, source::CLIENT);
    match inbound.command {
        Command::Move { target, .. } => assert_eq!(&target[..2], &[0.9, 1.1]),
        other => panic!("{other:?}"),
    }
    assert_eq!(a.counts.queued, 1);
}

#[test]
fn every_invalid_request_is_refused_with_its_reason_and_nothing_reaches_the_loop() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    let mut nan = move_to(1, 1, f64::NAN, 1.0);
    let mut short = move_to(1, 2, 1.0, 1.0);
    short.count = 1;
    let far = move_to(1, 3, 2.5, 0.0);
    let mut joints = move_to(1, 4, 0.0, 3.0);
    joints.space = 0;
    let mut slow = move_to(1, 5, 1.0, 1.05);
    slow.velocity_scaling = 1.5;
    let mut unknown = request(1, 6, CommandKind::Move);
    unknown.kind = 99;
    for (c, reason) in [
        (nan, Reason::NonFinite),
        (short, Reason::WrongDimension),
        (far, Reason::Unreachable),
        (joints, Reason::OutsideJointLimits),
        (slow, Reason::BadScaling),
        (unknown, Reason::UnknownKind),
    ] {
        let d = a.request(1, &c, SHARED, false);
        assert_eq!(
            (d.reply.result, Reason::from_code(d.reply.reason)),
            (reply::REFUSED, Some(reason)),
            "{c:?}"
        );
        assert!(d.inbound.is_none());
        assert!(
            matches!(d.event, Some(Event::Refused { refusal, .. }) if refusal.reason == reason)
        );
    }
    assert_eq!(a.counts.refused, 6);
    // The numbers of a refusal go with it: joint 2 (index 1) at 3 rad against 2.8.
    nan = move_to(1, 7, 0.0, 3.0);
    nan.space = 0;
    let d = a.request(2, &nan, SHARED, false);
    assert_eq!(
        (d.reply.index_of, d.reply.value, d.reply.bound),
        (1, 3.0, 2.8)
    );
}

#[test]
fn a_release_holds_the_cell_and_frees_control() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    let d = a.request(1, &request(1, 1, CommandKind::Release), SHARED, false);
    assert_eq!(d.reply.result, reply::RELEASED);
    let hold = d.inbound.expect("the cell holds");
    assert_eq!(
        (hold.command, hold.source),
        (Command::Hold, source::RELEASE)
    );
    assert!(a.owner().is_none());
    let d = a.request(2, &request(2, 0, CommandKind::Claim), SHARED, false);
    assert_eq!(d.reply.result, reply::GRANTED);
}

#[test]
fn a_silent_owner_loses_control_at_the_timeout_and_the_cell_holds() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    // Keep-alives and commands keep it (the default timeout is 100 ms).
    for (i, t) in [60, 120, 180].iter().enumerate() {
        a.request(
            t * MS,
            &request(1, 1 + i as u64, CommandKind::KeepAlive),
            SHARED,
            false,
        );
        assert!(a.check_owner(t * MS + 50 * MS, |_| true).is_none());
    }
    let (hold, event) = a
        .check_owner(281 * MS, |_| true)
        .expect("silent for 101 ms");
    assert_eq!(
        (hold.command, hold.source),
        (Command::Hold, source::CLIENT_LOST)
    );
    match event {
        Event::ClientLost {
            owner,
            why,
            silent_ms,
        } => {
            assert_eq!((owner.client, why), (1, Lost::Silent));
            assert!((silent_ms - 101.0).abs() < 1e-9, "{silent_ms}");
        }
        other => panic!("{other:?}"),
    }
    assert!(a.owner().is_none());
    assert_eq!(a.counts.clients_lost, 1);
}

#[test]
fn an_owner_whose_process_is_gone_or_whose_socket_closed_loses_control_at_once() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    let (_, event) = a.check_owner(MS, |pid| pid != 4242).expect("gone");
    assert!(matches!(
        event,
        Event::ClientLost {
            why: Lost::Gone,
            ..
        }
    ));
    // Over the socket the kernel's pid counts, not the one the client wrote.
    let socket = Transport::Socket { pid: 77, uid: 1000 };
    let d = a.request(2 * MS, &request(3, 0, CommandKind::Claim), socket, false);
    assert_eq!(d.reply.result, reply::GRANTED);
    assert_eq!(
        (a.owner().unwrap().pid, a.owner().unwrap().uid),
        (77, Some(1000))
    );
    assert!(
        a.disconnected(3 * MS, 9).is_none(),
        "not the owner's connection"
    );
    let (hold, _) = a
        .disconnected(3 * MS, 3)
        .expect("the owner's connection closed");
    assert_eq!(hold.source, source::CLIENT_LOST);
}

#[test]
fn an_ending_cell_takes_no_more_motions() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    let d = a.request(1, &move_to(1, 1, 1.0, 1.05), SHARED, true);
    assert_eq!(d.reply.reason, Reason::Stopped.code());
    assert!(d.inbound.is_none());
}

#[test]
fn gaps_in_a_clients_own_count_are_lost_requests() {
    let mut a = arbiter();
    a.request(0, &request(1, 0, CommandKind::Claim), SHARED, false);
    a.request(1, &request(1, 1, CommandKind::KeepAlive), SHARED, false);
    // 2, 3 and 4 never arrived.
    a.request(2, &request(1, 5, CommandKind::KeepAlive), SHARED, false);
    assert_eq!(a.counts.lost, 3);
    // A second client's first request is its seq 0: nothing lost.
    a.request(3, &request(2, 0, CommandKind::Claim), SHARED, false);
    assert_eq!(a.counts.lost, 3);
}
