//! The loop protected from every client: a client that floods, clients that come and go
//! (Rust, Python), a peer that tries to attach to the loop's own services, one client too
//! many, and who may command through the socket. Each against a cell run by `nerve run`,
//! with every loop's allocation count at the end.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nerve_client::{Client, Error, Target};
use nerve_ipc::{StateSample, TorqueSample};
use nerve_motion::Reason;

use crate::commands::{PATIENT, PythonCell, RunningCell, SERVICE, events, events_named};
use crate::harness::{
    Proc, Scratch, TOLERANT, assert_no_loop_allocations, config, json, realtime_lock, text,
};

/// The plant's deadline misses and cycles so far, from the run's live progress.json.
fn progress(out: &Path) -> (u64, u64) {
    crate::harness::wait_for_file(&out.join("progress.json"), Duration::from_secs(10));
    let p = json(&out.join("progress.json"));
    (
        p["deadline_misses"].as_u64().unwrap(),
        p["cycles"].as_u64().unwrap(),
    )
}

/// tools/peers/flood_commands.py against `ns` for `seconds`.
fn flood(ns: &str, seconds: &str, control: bool) -> Proc {
    let mut c = Command::new("python3");
    c.arg(config("").join("../tools/peers/flood_commands.py"))
        .args([ns, seconds]);
    if !control {
        c.arg("--without-control");
    }
    Proc {
        child: c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("python3 runs"),
    }
}

#[test]
fn a_flooding_client_changes_neither_the_loops_misses_nor_its_allocations() {
    // Three flooders on two vCPUs can keep the holder from the CPU for longer than the
    // default 100 ms of silence; this test is of the loop, not of that.
    // Bound in this order so that they drop in the struct's (the reverse).
    let Some(PythonCell {
        _one_at_a_time,
        scratch: _scratch,
        cell,
    }) = PythonCell::start_with("flood", PATIENT)
    else {
        return;
    };
    let window = Duration::from_secs(4);
    // A quiet window first, the flood's baseline on this machine.
    let (m0, c0) = progress(&cell.out);
    std::thread::sleep(window);
    let (m1, c1) = progress(&cell.out);
    // The holder of control publishes servo targets straight onto the command service as
    // fast as PyPI's iceoryx2 does, a second Python client the same without control, and
    // a Rust client commands without control as fast as nerve-client sends.
    let owner = flood(&cell.ns, "4", true);
    let other = flood(&cell.ns, "4", false);
    let until = Instant::now() + window;
    let mut rust = cell.client("flood-rust");
    let mut rust_sent = 0u64;
    while Instant::now() < until {
        for _ in 0..100 {
            rust.servo(Target::Task(&[1.0, 1.0]), None, None).unwrap();
        }
        rust_sent += 100;
    }
    let sent = |p: Proc| {
        let out = p.wait(Duration::from_secs(30));
        assert!(
            out.status.success(),
            "{}\n{}",
            text(&out.stderr),
            std::fs::read_to_string(cell.out.join("events.jsonl"))
                .unwrap_or_default()
                .lines()
                .filter(|l| !l.contains("\"refused\"") && !l.contains("not_listed"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let (owner, other) = (sent(owner), sent(other));
    // The holder's hold, after its flood, went through (holds never queue behind a flood).
    assert_eq!(owner["held"], true, "{owner}");
    let (m2, c2) = progress(&cell.out);
    drop(rust);
    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let (quiet, flooded, ticks) = (m1 - m0, m2 - m1, c2 - c1);
    let total = owner["sent"].as_u64().unwrap() + other["sent"].as_u64().unwrap() + rust_sent;
    eprintln!(
        "flood: {owner} with control, {other} without, {rust_sent} from Rust in {window:?} \
         ({:.0} commands/s); deadline misses {quiet} in the quiet {} ticks, {flooded} in \
         the flood's {ticks}",
        total as f64 / window.as_secs_f64(),
        c1 - c0
    );
    // A loop that took the flood in would miss nearly every tick; this VM's own stalls
    // (up to 130 ms) stay far below a tenth of them.
    assert!(
        flooded * 10 < ticks,
        "{flooded} of {ticks} ticks missed under the flood ({quiet} quiet)"
    );
    assert_no_loop_allocations(&out);
    let summary = json(&out.join("summary.json"));
    assert!(summary["safe_stop"].is_null(), "{summary}");
    // Bounded all the way: the controller took at most 8 commands a tick, and the refusals'
    // log kept to its rate, counting the rest.
    let controller = json(&out.join("controller-status.json"));
    let taken = controller["commands_started"].as_u64().unwrap()
        + controller["commands_refused"].as_u64().unwrap();
    assert!(taken > 0 && taken <= 8 * c2, "{controller}");
    let ev = events(&out);
    let listed = events_named(&ev, "refused").len() as f64;
    let seconds = ev.last().unwrap()["t_s"].as_f64().unwrap();
    assert!(
        listed <= 20.0 * (seconds + 1.0),
        "{listed} refusals listed in {seconds} s"
    );
    assert!(
        !events_named(&ev, "refusals_not_listed").is_empty(),
        "the excess is counted: {ev:?}"
    );
}

/// Runs tools/peers/attach_loop_services.py against `ns`'s state and torque services.
fn attach_to_loop_services(ns: &str) -> serde_json::Value {
    let peer = config("").join("../tools/peers/attach_loop_services.py");
    let out = Command::new("python3")
        .arg(peer)
        .arg(ns)
        .arg(format!(
            "state:nerve::StateSample:{}",
            std::mem::size_of::<StateSample>()
        ))
        .arg(format!(
            "torque:nerve::TorqueSample:{}",
            std::mem::size_of::<TorqueSample>()
        ))
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&out.stdout)))
}

/// Connects, claims and releases, reads the status and lets go, `n` times, from Python. The
/// Rust churn holds control at times: a claim then is refused `held_by_other` and tried again
/// (one owner at a time is the rule under test elsewhere).
const PYTHON_CHURN: &str = r#"
import sys, time
from nerve_client import Client, Refused
ns, n = sys.argv[1], int(sys.argv[2])
for i in range(n):
    with Client.connect(ns, name=f"churn-{i}") as c:
        until = time.monotonic() + 10.0
        while True:
            try:
                c.claim()
                break
            except Refused as r:
                if r.reason != "held_by_other" or time.monotonic() > until:
                    raise
                time.sleep(0.001)
        c.state()
        c.release()
    with Client.read_only(ns) as c:
        c.state()
print(n)
"#;

#[test]
fn clients_that_come_and_go_cost_the_loop_nothing_and_one_too_many_is_refused() {
    let Some(PythonCell {
        _one_at_a_time,
        scratch: _scratch,
        cell,
    }) = PythonCell::start_with("churn", &format!("{PATIENT}max_clients = 3\n"))
    else {
        return;
    };
    // Python clients come and go while Rust ones do.
    let python = Proc {
        child: Command::new("python3")
            .args(["-c", PYTHON_CHURN, &cell.ns, "20"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("python3 runs"),
    };
    let mut rust = 0;
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        let mut c = cell.client("churn-rust");
        claim_while_shared(&mut c);
        c.state(Duration::from_secs(1)).unwrap();
        c.release().unwrap();
        drop(c);
        Client::read_only(&cell.ns)
            .unwrap()
            .state(Duration::from_secs(1))
            .unwrap();
        rust += 1;
    }
    let python = python.wait(Duration::from_secs(60));
    assert!(python.status.success(), "{}", text(&python.stderr));

    // A peer that tries to attach to the loop's own services is refused there.
    let attached = attach_to_loop_services(&cell.ns);
    for topic in ["state", "torque"] {
        for port in ["subscriber", "publisher"] {
            let r = &attached[topic];
            let refused = |key: &str| r[key].as_str().is_some_and(|s| s.starts_with("refused"));
            let refused = refused("open") || refused(port);
            assert!(refused, "{topic} {port}: {attached}");
        }
    }

    // Room for commands.max_clients clients; one more is refused naming the setting; one
    // that leaves makes room.
    let mut three: Vec<Client> = (0..3)
        .map(|_| Client::read_only(&cell.ns).unwrap())
        .collect();
    match Client::read_only(&cell.ns) {
        Err(Error::NoRoom(m)) => assert!(m.contains("commands.max_clients"), "{m}"),
        Err(e) => panic!("a fourth client: {e}"),
        Ok(_) => panic!("a fourth client was admitted"),
    }
    three.pop();
    Client::read_only(&cell.ns).expect("room again");
    drop(three);

    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    eprintln!("{rust} Rust and 20 Python clients came and went; the peer: {attached}");
    assert_no_loop_allocations(&out);
    let ev = events(&out);
    assert!(
        events_named(&ev, "claim").len() as u64 >= rust + 20,
        "{ev:?}"
    );
}

/// Claims, trying again while a Python churn client holds control (for up to 10 s).
fn claim_while_shared(c: &mut Client) {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        match c.claim(Duration::from_secs(1)) {
            Ok(_) => return,
            Err(Error::Refused {
                reason: Reason::HeldByOther,
                ..
            }) if Instant::now() < until => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => panic!("churn-rust's claim: {e}"),
        }
    }
}

/// The system's Python, which any user may run (the socket client needs no package beyond
/// its standard library; a pyenv interpreter under /root is root's alone).
const SYSTEM_PYTHON: &str = "/usr/bin/python3";

/// `python3 ARGS` as uid and gid 65534 (nobody), in the supplementary `groups`, with the
/// Python client from `public`.
fn python_as_nobody(public: &Path, groups: Option<u32>, args: &[&str]) -> std::process::Output {
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534"]);
    match groups {
        Some(g) => c.arg(format!("--groups={g}")),
        None => c.arg("--clear-groups"),
    };
    c.arg(SYSTEM_PYTHON)
        .args(args)
        .env("PYTHONPATH", public)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .env("HOME", "/")
        .current_dir("/")
        .output()
        .expect("setpriv runs")
}

/// A directory any user can read, removed at the end.
struct Public(std::path::PathBuf);

impl Drop for Public {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn the_command_group_commands_through_the_socket_and_no_one_else() {
    if !nerve_testkit::precondition(
        nerve_testkit::is_root() && Path::new(SYSTEM_PYTHON).exists(),
        "root (to start children of other uids) and the system's python3",
    ) {
        return;
    }
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let _one_at_a_time = realtime_lock();
    let scratch = Scratch::new("group");
    // The Python client, the example and the socket's directory where nobody can reach
    // them, whatever the checkout's permissions.
    let public =
        Public(std::env::temp_dir().join(format!("nerve-e2e-group-{}", std::process::id())));
    let package = public.0.join("nerve_client");
    std::fs::create_dir_all(&package).unwrap();
    std::fs::create_dir_all(public.0.join("run")).unwrap();
    let python = config("").join("../python");
    for file in ["__init__.py", "wire.py"] {
        std::fs::copy(python.join("nerve_client").join(file), package.join(file)).unwrap();
    }
    let example = public.0.join("servo_circle.py");
    std::fs::copy(python.join("examples/servo_circle.py"), &example).unwrap();
    for dir in [&public.0, &package, &public.0.join("run")] {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let users = nix::unistd::Group::from_name("users")
        .unwrap()
        .expect("a users group");
    let cell = RunningCell::start(
        &scratch,
        "group",
        "paper-two-link-approach.toml",
        &format!(
            "{SERVICE}{TOLERANT}[commands]\ngroup = \"users\"\nsocket_dir = \"{}\"\n",
            public.0.join("run").display()
        ),
        &[],
    );
    let socket = public.0.join("run").join(format!("{}.sock", cell.ns));
    let meta = std::fs::metadata(&socket).unwrap();
    assert_eq!(
        (meta.mode() & 0o777, meta.gid()),
        (0o660, users.gid.as_raw()),
        "{}",
        socket.display()
    );
    let (example, socket_arg) = (example.to_str().unwrap(), socket.to_str().unwrap());
    let servo = [
        example,
        &cell.ns,
        "--socket",
        socket_arg,
        "--rate",
        "100",
        "--seconds",
        "1",
    ];
    // A member of the group commands the cell through the socket.
    let member = python_as_nobody(&public.0, Some(users.gid.as_raw()), &servo);
    let stdout = text(&member.stdout);
    assert!(
        member.status.success() && stdout.contains("servo_circle: "),
        "{stdout}{}",
        text(&member.stderr)
    );
    // Anyone else is refused by the socket's permissions, and told why.
    let outsider = python_as_nobody(&public.0, None, &servo);
    let stderr = text(&outsider.stderr);
    assert!(
        !outsider.status.success() && stderr.contains("commands.group"),
        "{stderr}"
    );
    // Neither can open the cell's iceoryx2 services, which stay its user's own (run.rs:
    // another_user_can_neither_write_the_cells_memory_nor_publish_torque).

    let (code, stderr, out) = cell.stop();
    assert_eq!(code, Some(0), "{stderr}");
    let ev = events(&out);
    let claims = events_named(&ev, "claim");
    assert_eq!(claims.len(), 1, "{ev:?}");
    assert_eq!(claims[0]["owner"]["uid"], 65534, "{ev:?}");
    assert_eq!(claims[0]["owner"]["transport"], "socket", "{ev:?}");
    let controller = json(&out.join("controller-status.json"));
    assert_eq!(
        controller["broker"]["socket"]["connected"], 1,
        "{controller}"
    );
    assert_no_loop_allocations(&out);
}
