//! Stale iceoryx2 resources: nodes whose process is gone, and the files only they used.
//! Read-only: nothing is removed (iceoryx2 removes them itself when the next process of the
//! namespace opens it: `cleanup-dead-nodes-on-open`).
//!
//! iceoryx2 0.9's layout under its root (`/tmp/iceoryx2`):
//!
//! * `nodes/<id>/` per node: `iox2_node.details` (TOML with `name = "..."`; nerve names its
//!   nodes `nerve-<process>-<namespace>`), one `iox2_<port>.port_tag` per port and one
//!   `iox2_<hash>.service_tag` per service the node uses;
//! * `nodes/iox2_<id>.node_monitor`: the file the node's process holds a POSIX write lock on
//!   for as long as it lives (with `.node_monitor_context`, `.node_monitor_owner_lock`);
//! * `services/iox2_<hash>.service`, and `iox2_<port>.event` for event ports;
//! * in /dev/shm: `iox2_<prefix>_<port>.data`, `iox2_<prefix>_<port>_<port>.connection`
//!   and `iox2_<prefix>_<hash>.dynamic`.
//!
//! A node is dead when nobody holds the lock on its monitor file (tested with `F_GETLK`,
//! which takes no lock).

use std::collections::HashSet;
use std::fs;
use std::os::fd::AsRawFd;
use std::path::Path;

/// What the scan found. `Default`: nothing there.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct StaleReport {
    /// Why the root could not be read (permissions), if so.
    pub unreadable: Option<String>,
    pub live_nodes: usize,
    /// Names of the dead nodes (their id when the name is unknown).
    pub dead_nodes: Vec<String>,
    /// Files of dead nodes under the iceoryx2 root and in /dev/shm.
    pub root_files: usize,
    pub shm_files: usize,
}

struct Node {
    id: String,
    name: Option<String>,
    alive: bool,
    ports: Vec<String>,
    services: Vec<String>,
    own_files: usize,
}

/// Scans the iceoryx2 `root` and the `shm` directory.
pub(crate) fn scan_iceoryx2(root: &Path, shm: &Path) -> StaleReport {
    let nodes_dir = root.join("nodes");
    let entries = match fs::read_dir(&nodes_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return StaleReport::default(),
        Err(e) => {
            return StaleReport {
                unreadable: Some(format!("{}: {e}", nodes_dir.display())),
                ..Default::default()
            };
        }
    };
    let mut nodes = Vec::new();
    for entry in entries.flatten() {
        let id = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_dir() && id.chars().all(|c| c.is_ascii_digit()) {
            nodes.push(read_node(&nodes_dir, id));
        }
    }
    let (dead, live): (Vec<&Node>, Vec<&Node>) = nodes.iter().partition(|n| !n.alive);
    let live_services: HashSet<&str> = live
        .iter()
        .flat_map(|n| n.services.iter().map(String::as_str))
        .collect();
    // Ports belong to one node; a service is stale only when no live node uses it.
    let mut stale_ids: HashSet<&str> = HashSet::new();
    for node in &dead {
        stale_ids.extend(node.ports.iter().map(String::as_str));
        stale_ids.extend(
            node.services
                .iter()
                .map(String::as_str)
                .filter(|s| !live_services.contains(s)),
        );
    }
    let mut root_files: usize = dead.iter().map(|n| n.own_files).sum();
    root_files +=
        count_matching(root, &stale_ids) + count_matching(&root.join("services"), &stale_ids);
    StaleReport {
        unreadable: None,
        live_nodes: live.len(),
        dead_nodes: dead
            .iter()
            .map(|n| n.name.clone().unwrap_or_else(|| format!("node {}", n.id)))
            .collect(),
        root_files,
        shm_files: count_matching(shm, &stale_ids),
    }
}

fn read_node(nodes_dir: &Path, id: String) -> Node {
    let dir = nodes_dir.join(&id);
    let monitor = nodes_dir.join(format!("iox2_{id}.node_monitor"));
    let name = fs::read_to_string(dir.join("iox2_node.details"))
        .ok()
        .and_then(|details| {
            details.lines().find_map(|l| {
                let value = l.strip_prefix("name")?.trim_start().strip_prefix('=')?;
                Some(value.trim().trim_matches('"').to_owned())
            })
        })
        // A node created without a name (the bench's raw ping-pong) is known by its id.
        .filter(|name| !name.is_empty());
    let (mut ports, mut services, mut own_files) = (Vec::new(), Vec::new(), 0);
    for entry in fs::read_dir(&dir).into_iter().flatten().flatten() {
        own_files += 1;
        let file = entry.file_name().to_string_lossy().into_owned();
        if let Some(stem) = file.strip_prefix("iox2_") {
            if let Some(port) = stem.strip_suffix(".port_tag") {
                ports.push(port.to_owned());
            } else if let Some(service) = stem.strip_suffix(".service_tag") {
                services.push(service.to_owned());
            }
        }
    }
    // The node directory and its three monitor files.
    own_files += 1;
    for suffix in [
        "node_monitor",
        "node_monitor_context",
        "node_monitor_owner_lock",
    ] {
        own_files += usize::from(nodes_dir.join(format!("iox2_{id}.{suffix}")).exists());
    }
    Node {
        alive: lock_is_held(&monitor),
        id,
        name,
        ports,
        services,
        own_files,
    }
}

/// Files in `dir` named `iox2_...` whose `_`-separated parts after the prefix name one of
/// `ids` (ports or service hashes).
fn count_matching(dir: &Path, ids: &HashSet<&str>) -> usize {
    if ids.is_empty() {
        return 0;
    }
    fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|entry| {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(rest) = name.strip_prefix("iox2_") else {
                return false;
            };
            let stem = rest.split('.').next().unwrap_or(rest);
            stem.split('_').any(|part| ids.contains(part))
        })
        .count()
}

/// True when some process holds a lock on `path` (iceoryx2's "I am alive"). F_GETLK only
/// asks; a file that cannot be opened counts as not held.
fn lock_is_held(path: &Path) -> bool {
    let Ok(file) = fs::File::open(path) else {
        return false;
    };
    // SAFETY: zeroed is a valid flock; the fields that matter are set below.
    let mut query: libc::flock = unsafe { std::mem::zeroed() };
    query.l_type = libc::F_WRLCK as libc::c_short;
    query.l_whence = libc::SEEK_SET as libc::c_short;
    // l_start = 0, l_len = 0: the whole file.
    // SAFETY: a valid fd and a valid, writable flock.
    let rc = unsafe { libc::fcntl(file.as_raw_fd(), libc::F_GETLK, &mut query) };
    rc == 0 && query.l_type != libc::F_UNLCK as libc::c_short
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    struct Tree(PathBuf);
    impl Drop for Tree {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn touch(path: PathBuf) {
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(path, b"").unwrap();
    }

    /// A node with one port and one service, as iceoryx2 lays it out.
    fn node(root: &Path, shm: &Path, id: &str, name: &str, port: &str, service: &str) {
        let dir = root.join("nodes").join(id);
        fs::create_dir_all(&dir).unwrap();
        fs::write(
            dir.join("iox2_node.details"),
            format!("executable = \"nerve\"\nname = \"{name}\"\n"),
        )
        .unwrap();
        touch(dir.join(format!("iox2_{port}.port_tag")));
        touch(dir.join(format!("iox2_{service}.service_tag")));
        for suffix in [
            "node_monitor",
            "node_monitor_context",
            "node_monitor_owner_lock",
        ] {
            touch(root.join("nodes").join(format!("iox2_{id}.{suffix}")));
        }
        touch(
            root.join("services")
                .join(format!("iox2_{service}.service")),
        );
        touch(shm.join(format!("iox2_aaaa_{port}.data")));
        touch(shm.join(format!("iox2_bbbb_{service}.dynamic")));
    }

    /// Holds an open-file-description lock, which F_GETLK reports even within this process
    /// (a classic POSIX lock of our own would not conflict with our own query).
    fn hold_lock(path: &Path) -> fs::File {
        let file = fs::OpenOptions::new().write(true).open(path).unwrap();
        // SAFETY: zeroed is a valid flock; l_pid must be 0 for OFD locks.
        let mut lock: libc::flock = unsafe { std::mem::zeroed() };
        lock.l_type = libc::F_WRLCK as libc::c_short;
        lock.l_whence = libc::SEEK_SET as libc::c_short;
        // SAFETY: a valid fd and flock.
        let rc = unsafe { libc::fcntl(file.as_raw_fd(), libc::F_OFD_SETLK, &lock) };
        assert_eq!(rc, 0, "F_OFD_SETLK: {}", std::io::Error::last_os_error());
        file
    }

    #[test]
    fn dead_nodes_and_only_their_files_are_reported() {
        let base = std::env::temp_dir().join(format!("nerve-probe-stale-{}", std::process::id()));
        let _tree = Tree(base.clone());
        let (root, shm) = (base.join("iceoryx2"), base.join("shm"));
        node(&root, &shm, "111", "nerve-plant-a", "901", "ffff");
        node(&root, &shm, "222", "nerve-plant-b", "902", "eeee");
        node(&root, &shm, "333", "", "903", "dddd");
        // The live node also uses the dead one's service: that one is not stale.
        touch(root.join("nodes/222/iox2_ffff.service_tag"));
        let _alive = hold_lock(&root.join("nodes/iox2_222.node_monitor"));
        touch(shm.join("iox2_cccc_unrelated.data"));

        let report = scan_iceoryx2(&root, &shm);
        assert_eq!(report.unreadable, None);
        assert_eq!(report.live_nodes, 1);
        let mut dead = report.dead_nodes.clone();
        dead.sort();
        assert_eq!(dead, ["nerve-plant-a", "node 333"]);
        // Each dead node: node dir + details + port tag + service tag + 3 monitor files;
        // 111's service file stays (a live node uses it), 333's goes with it.
        assert_eq!(report.root_files, 7 + 8);
        // Their ports' data segments, and 333's service's dynamic segment; 111's stays.
        assert_eq!(report.shm_files, 1 + 2);
    }

    #[test]
    fn a_missing_root_is_nothing_stale() {
        let report = scan_iceoryx2(
            Path::new("/nonexistent/iceoryx2"),
            Path::new("/nonexistent"),
        );
        assert_eq!(report, StaleReport::default());
    }
}
