//! python/nerve_client/wire.py mirrors the client wire types field for field and code for
//! code: a Rust change the mirror lacks (or the other way) fails here.

use std::collections::BTreeMap;
use std::mem::{offset_of, size_of};
use std::path::Path;
use std::process::Command;

use nerve_ipc::{
    CommandSample, MAX_JOINTS, MAX_WAYPOINTS, NAME_BYTES, ReplySample, StatusSample, derivatives,
    reply, space, status_flags,
};
use nerve_motion::{CommandKind, Phase, Reason};
use serde_json::{Value, json};

/// `{"size": bytes, "fields": [[name, offset, size], ...]}` of a Rust type, from its fields.
macro_rules! layout {
    ($t:ty; $($field:ident),+ $(,)?) => {{
        let value = <$t>::default();
        json!({
            "size": size_of::<$t>(),
            "fields": [$([
                stringify!($field),
                offset_of!($t, $field),
                std::mem::size_of_val(&value.$field),
            ]),+],
        })
    }};
}

/// What python/nerve_client/wire.py says of itself: `{"layout": ..., "codes": ...}`.
fn python_side() -> Option<Value> {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python");
    let script = "import json, sys\n\
        from nerve_client import wire\n\
        print(json.dumps({'layout': wire.layout(), 'codes': wire.codes()}))";
    let out = Command::new("python3")
        .args(["-c", script])
        .env("PYTHONPATH", python)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .ok()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn the_python_mirror_matches_every_field_and_code() {
    let python = python_side();
    if !nerve_testkit::precondition(python.is_some(), "python3") {
        return;
    }
    let python = python.unwrap();
    let rust_layout = json!({
        "nerve::CommandSample": layout!(CommandSample;
            client, seq, id, sent_ns, at_seq, kind, space, count, points, velocity_scaling,
            acceleration_scaling, derivatives, pid, name, values, velocity, acceleration),
        "nerve::ReplySample": layout!(ReplySample;
            client, id, index, t_ns, result, reason, index_of, holder_pid, value, bound, seq,
            holder, holder_name),
        "nerve::StatusSample": layout!(StatusSample;
            seq, index, t_ns, command, command_client, owner, joints, dim, phase, flags, kind,
            owner_pid, space, reserved, progress, error, accepted, refused, stale, lost, last_sent_ns,
            last_brokered_ns, last_taken_ns, q, dq, p, ref_p, ref_v, ref_a, tau, owner_name),
    });
    for (name, rust) in rust_layout.as_object().unwrap() {
        assert_eq!(&python["layout"][name], rust, "{name}: Python vs Rust");
    }
    let names = |pairs: Vec<(&str, u64)>| -> BTreeMap<String, u64> {
        pairs.into_iter().map(|(n, c)| (n.to_owned(), c)).collect()
    };
    let rust_codes = json!({
        "kinds": names(CommandKind::ALL.iter().map(|k| (k.name(), k.code() as u64)).collect()),
        "reasons": names(Reason::ALL.iter().map(|r| (r.name(), r.code() as u64)).collect()),
        "phases": names(Phase::ALL.iter().map(|p| (p.name(), *p as u64)).collect()),
        "results": names(vec![
            ("queued", reply::QUEUED as u64),
            ("started", reply::STARTED as u64),
            ("granted", reply::GRANTED as u64),
            ("released", reply::RELEASED as u64),
            ("refused", reply::REFUSED as u64),
        ]),
        "flags": names(vec![
            ("safe_stop", status_flags::SAFE_STOP as u64),
            ("ending", status_flags::ENDING as u64),
            ("done", status_flags::DONE as u64),
        ]),
        "derivatives": names(vec![
            ("velocity", derivatives::VELOCITY as u64),
            ("acceleration", derivatives::ACCELERATION as u64),
        ]),
        "spaces": names(vec![("joint", space::JOINT as u64), ("task", space::TASK as u64)]),
        "asap": u64::MAX,
        "sizes": names(vec![
            ("max_joints", MAX_JOINTS as u64),
            ("max_waypoints", MAX_WAYPOINTS as u64),
            ("name_bytes", NAME_BYTES as u64),
        ]),
    });
    for (name, rust) in rust_codes.as_object().unwrap() {
        assert_eq!(&python["codes"][name], rust, "{name}: Python vs Rust");
    }
}
