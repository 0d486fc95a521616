//! What the host says about itself, read without changing anything: files under /proc and
//! /sys, and a few read-only syscalls. Kept apart from the judgement (`judge.rs`) so that
//! the judgement can be tested on made-up machines.

use std::ffi::CStr;
use std::fs;
use std::path::{Path, PathBuf};

use super::stale::{StaleReport, scan_iceoryx2};

/// Everything the checks look at. `Default` is a machine that reported nothing.
#[derive(Debug, Clone, Default)]
pub(crate) struct Facts {
    /// `/sys/kernel/realtime` reads 1.
    pub realtime: bool,
    /// `uname -r` and `uname -v`.
    pub kernel_release: String,
    pub kernel_version: String,
    /// `preempt=` on the kernel command line (PREEMPT_DYNAMIC kernels).
    pub preempt_param: Option<String>,
    /// `/proc/sys/kernel/sched_rt_runtime_us` and `sched_rt_period_us`.
    pub rt_runtime_us: Option<i64>,
    pub rt_period_us: Option<i64>,
    pub cgroup: CgroupFacts,
    /// PID 1 is systemd.
    pub systemd_is_pid1: bool,
    /// This process runs as a systemd service (`$INVOCATION_ID` is set).
    pub in_systemd_service: bool,
    pub online_cpus: Vec<usize>,
    /// CPUs this process may run on (sched_getaffinity).
    pub allowed_cpus: Vec<usize>,
    pub isolated_cpus: Vec<usize>,
    /// `None`: the kernel has no NO_HZ_FULL (the sysfs file is missing).
    pub nohz_full_cpus: Option<Vec<usize>>,
    /// From `rcu_nocbs=` on the command line; `None` when absent.
    pub rcu_nocbs_cpus: Option<Vec<usize>>,
    /// `(cpu, scaling_governor)` for every online CPU that has cpufreq.
    pub governors: Vec<(usize, String)>,
    pub idle: IdleFacts,
    pub dma_latency_exists: bool,
    pub dma_latency_writable: bool,
    /// (soft, hard); `None` = unlimited.
    pub rlimit_rtprio: (Option<u64>, Option<u64>),
    pub rlimit_memlock: (Option<u64>, Option<u64>),
    pub cap_sys_nice: bool,
    pub cap_ipc_lock: bool,
    pub euid: u32,
    /// `(free, total)` bytes of /dev/shm; `None` when it cannot be read.
    pub shm: Option<(u64, u64)>,
    pub stale: StaleReport,
}

/// RT group scheduling: where the cpu controller is and what budget each cgroup has.
#[derive(Debug, Clone, Default)]
pub(crate) struct CgroupFacts {
    /// The cpu controller's hierarchy has `cpu.rt_runtime_us` files (RT group scheduling).
    pub rt_groups: bool,
    /// Mount point of that hierarchy.
    pub mount: Option<PathBuf>,
    /// This process's cgroup in it, e.g. `/` or `/system.slice/x.service`.
    pub own_path: String,
    /// `cpu.rt_runtime_us` of every cgroup from the root down to this process's; `None`
    /// where a level has no such file.
    pub own_chain: Vec<(String, Option<i64>)>,
    /// `/system.slice` and `/nerve.slice`: `None` when the cgroup does not exist (yet).
    pub system_slice: Option<i64>,
    pub nerve_slice: Option<i64>,
}

/// cpuidle: the driver and, per CPU looked at, the enabled states.
#[derive(Debug, Clone, Default)]
pub(crate) struct IdleFacts {
    pub driver: Option<String>,
    pub governor: Option<String>,
    /// `(cpu, state name, exit latency us)` of every enabled state.
    pub states: Vec<(usize, String, u64)>,
}

/// Reads the facts. `cpus_of_interest` are the CPUs the cell pins to (empty: all online).
pub(crate) fn gather(cpus_of_interest: &[usize]) -> Facts {
    let root = Path::new("/");
    let uname = uname();
    let cmdline = read_trimmed(&root.join("proc/cmdline")).unwrap_or_default();
    let online_cpus = read_trimmed(&root.join("sys/devices/system/cpu/online"))
        .and_then(|s| parse_cpulist(&s))
        .unwrap_or_default();
    let looked_at: Vec<usize> = if cpus_of_interest.is_empty() {
        online_cpus.clone()
    } else {
        cpus_of_interest.to_vec()
    };
    let status = fs::read_to_string("/proc/self/status").unwrap_or_default();
    let cap_eff = parse_cap_eff(&status).unwrap_or(0);
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    Facts {
        realtime: read_trimmed(&root.join("sys/kernel/realtime")).as_deref() == Some("1"),
        kernel_release: uname.0,
        kernel_version: uname.1,
        preempt_param: kernel_param(&cmdline, "preempt").map(str::to_owned),
        rt_runtime_us: read_i64(&root.join("proc/sys/kernel/sched_rt_runtime_us")),
        rt_period_us: read_i64(&root.join("proc/sys/kernel/sched_rt_period_us")),
        cgroup: cgroup_facts(
            &fs::read_to_string("/proc/self/mountinfo").unwrap_or_default(),
            &fs::read_to_string("/proc/self/cgroup").unwrap_or_default(),
        ),
        systemd_is_pid1: read_trimmed(&root.join("proc/1/comm")).as_deref() == Some("systemd"),
        in_systemd_service: std::env::var_os("INVOCATION_ID").is_some(),
        allowed_cpus: allowed_cpus(),
        isolated_cpus: read_trimmed(&root.join("sys/devices/system/cpu/isolated"))
            .and_then(|s| parse_cpulist(&s))
            .unwrap_or_default(),
        nohz_full_cpus: read_trimmed(&root.join("sys/devices/system/cpu/nohz_full"))
            .map(|s| parse_cpulist(&s).unwrap_or_default()),
        rcu_nocbs_cpus: rcu_nocbs(&cmdline, &online_cpus),
        governors: looked_at
            .iter()
            .filter_map(|&cpu| {
                let path = format!("/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor");
                read_trimmed(Path::new(&path)).map(|g| (cpu, g))
            })
            .collect(),
        idle: idle_facts(&looked_at),
        dma_latency_exists: Path::new(DMA_LATENCY).exists(),
        dma_latency_writable: nix::unistd::access(DMA_LATENCY, nix::unistd::AccessFlags::W_OK)
            .is_ok(),
        // SAFETY (both): `lim` is a valid, writable rlimit.
        rlimit_rtprio: rlimit(|lim| unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, lim) }),
        rlimit_memlock: rlimit(|lim| unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, lim) }),
        cap_sys_nice: cap_eff & (1 << CAP_SYS_NICE) != 0,
        cap_ipc_lock: cap_eff & (1 << CAP_IPC_LOCK) != 0,
        euid,
        shm: shm_space(Path::new(SHM_DIR)),
        stale: scan_iceoryx2(Path::new(ICEORYX2_ROOT), Path::new(SHM_DIR)),
        online_cpus,
    }
}

pub(crate) const DMA_LATENCY: &str = "/dev/cpu_dma_latency";
pub(crate) const SHM_DIR: &str = "/dev/shm";
/// iceoryx2 0.9's default root (its config's `root-path`).
pub(crate) const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";
// linux/capability.h
const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

fn read_trimmed(path: &Path) -> Option<String> {
    fs::read_to_string(path).ok().map(|s| s.trim().to_owned())
}

fn read_i64(path: &Path) -> Option<i64> {
    read_trimmed(path)?.parse().ok()
}

fn uname() -> (String, String) {
    // SAFETY: zeroed is a valid utsname; uname fills it with NUL-terminated strings.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable utsname.
    if unsafe { libc::uname(&mut u) } != 0 {
        return (String::new(), String::new());
    }
    let text = |field: &[libc::c_char]| {
        // SAFETY: uname NUL-terminates every field within its array.
        unsafe { CStr::from_ptr(field.as_ptr()) }
            .to_string_lossy()
            .into_owned()
    };
    (text(&u.release), text(&u.version))
}

fn allowed_cpus() -> Vec<usize> {
    let Ok(set) = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)) else {
        return Vec::new();
    };
    (0..nix::sched::CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect()
}

/// (soft, hard) from `getrlimit`, `None` for unlimited. Takes the call as a closure because
/// the resource type differs between libcs.
fn rlimit(getrlimit: impl FnOnce(&mut libc::rlimit) -> libc::c_int) -> (Option<u64>, Option<u64>) {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    if getrlimit(&mut lim) != 0 {
        return (Some(0), Some(0));
    }
    let value = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    (value(lim.rlim_cur), value(lim.rlim_max))
}

fn shm_space(dir: &Path) -> Option<(u64, u64)> {
    let st = nix::sys::statvfs::statvfs(dir).ok()?;
    let fragment = st.fragment_size();
    Some((st.blocks_available() * fragment, st.blocks() * fragment))
}

fn idle_facts(cpus: &[usize]) -> IdleFacts {
    let base = Path::new("/sys/devices/system/cpu");
    let mut idle = IdleFacts {
        driver: read_trimmed(&base.join("cpuidle/current_driver")).filter(|d| d != "none"),
        governor: read_trimmed(&base.join("cpuidle/current_governor"))
            .or_else(|| read_trimmed(&base.join("cpuidle/current_governor_ro"))),
        states: Vec::new(),
    };
    for &cpu in cpus {
        let dir = base.join(format!("cpu{cpu}/cpuidle"));
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        let mut states: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("state"))
            })
            .collect();
        states.sort();
        for state in states {
            let disabled = read_trimmed(&state.join("disable")).as_deref() == Some("1");
            let name = read_trimmed(&state.join("name")).unwrap_or_default();
            let latency = read_trimmed(&state.join("latency")).and_then(|l| l.parse().ok());
            if let (false, Some(latency)) = (disabled, latency) {
                idle.states.push((cpu, name, latency));
            }
        }
    }
    idle
}

/// Parses a kernel CPU list such as `0-3,5,7-8` (empty: no CPUs). `None` if malformed.
pub(crate) fn parse_cpulist(text: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    for part in text.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                if b < a {
                    return None;
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(part.trim().parse().ok()?),
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    Some(cpus)
}

/// Formats CPUs as a kernel CPU list (`0-3,5`), or `none`.
pub(crate) fn format_cpulist(cpus: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let start = cpus[i];
        while i + 1 < cpus.len() && cpus[i + 1] == cpus[i] + 1 {
            i += 1;
        }
        parts.push(if cpus[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", cpus[i])
        });
        i += 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(",")
    }
}

/// The value of `name=value` on a kernel command line (`name` alone gives "").
pub(crate) fn kernel_param<'a>(cmdline: &'a str, name: &str) -> Option<&'a str> {
    // Everything after a lone `--` goes to init, not the kernel.
    cmdline
        .split_whitespace()
        .take_while(|w| *w != "--")
        .find_map(|word| match word.split_once('=') {
            Some((key, value)) if key == name => Some(value),
            None if word == name => Some(""),
            _ => None,
        })
}

/// `rcu_nocbs=LIST`; a bare `rcu_nocbs` means every CPU (Linux 5.19+).
fn rcu_nocbs(cmdline: &str, online: &[usize]) -> Option<Vec<usize>> {
    match kernel_param(cmdline, "rcu_nocbs")? {
        "" => Some(online.to_vec()),
        list => parse_cpulist(list),
    }
}

/// The effective capability mask from /proc/self/status.
pub(crate) fn parse_cap_eff(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("CapEff:"))?;
    u64::from_str_radix(line.split_whitespace().nth(1)?, 16).ok()
}

/// One line of /proc/self/mountinfo: mount point, file system type and super options.
struct Mount<'a> {
    point: &'a str,
    fstype: &'a str,
    options: &'a str,
}

fn parse_mountinfo(text: &str) -> Vec<Mount<'_>> {
    text.lines()
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            // id parent major:minor root point options [optional...] - fstype source super
            let dash = fields.iter().position(|f| *f == "-")?;
            Some(Mount {
                point: fields.get(4)?,
                fstype: fields.get(dash + 1)?,
                options: fields.get(dash + 3)?,
            })
        })
        .collect()
}

/// This process's cgroup in the hierarchy that has `controller` (v1), or the v2 path.
fn proc_cgroup_path(text: &str, controller: Option<&str>) -> Option<String> {
    text.lines().find_map(|line| {
        let mut parts = line.splitn(3, ':');
        let (_id, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        let wanted = match controller {
            Some(c) => controllers.split(',').any(|x| x == c),
            None => controllers.is_empty(),
        };
        wanted.then(|| path.to_owned())
    })
}

/// The cgroups `/`, `/a`, `/a/b` above (and including) `path`.
fn ancestry(path: &str) -> Vec<String> {
    let mut out = vec!["/".to_owned()];
    let mut at = String::new();
    for part in path.split('/').filter(|p| !p.is_empty()) {
        at.push('/');
        at.push_str(part);
        out.push(at.clone());
    }
    out
}

fn runtime_at(mount: &Path, cgroup: &str) -> Option<i64> {
    read_i64(
        &mount
            .join(cgroup.trim_start_matches('/'))
            .join("cpu.rt_runtime_us"),
    )
}

/// Finds the cpu controller (v1 `cgroup` mount with the `cpu` option, else cgroup2) and
/// reads the RT budgets along this process's cgroup and of the two slices a nerve service
/// would run in.
pub(crate) fn cgroup_facts(mountinfo: &str, proc_cgroup: &str) -> CgroupFacts {
    let mounts = parse_mountinfo(mountinfo);
    let v1 = mounts
        .iter()
        .find(|m| m.fstype == "cgroup" && m.options.split(',').any(|o| o == "cpu"))
        .map(|m| {
            (
                PathBuf::from(m.point),
                proc_cgroup_path(proc_cgroup, Some("cpu")),
            )
        });
    let v2 = mounts
        .iter()
        .find(|m| m.fstype == "cgroup2")
        .map(|m| (PathBuf::from(m.point), proc_cgroup_path(proc_cgroup, None)));
    let Some((mount, own_path)) = v1.or(v2) else {
        return CgroupFacts::default();
    };
    let own_path = own_path.unwrap_or_else(|| "/".to_owned());
    let own_chain: Vec<(String, Option<i64>)> = ancestry(&own_path)
        .into_iter()
        .map(|cg| {
            let runtime = runtime_at(&mount, &cg);
            (cg, runtime)
        })
        .collect();
    // On cgroup v2 the root has no cpu.* files; any level having one means RT groups.
    let rt_groups =
        own_chain.iter().any(|(_, r)| r.is_some()) || runtime_at(&mount, "/system.slice").is_some();
    CgroupFacts {
        rt_groups,
        system_slice: runtime_at(&mount, "/system.slice"),
        nerve_slice: runtime_at(&mount, "/nerve.slice"),
        mount: Some(mount),
        own_path,
        own_chain,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpulists_parse_and_format() {
        assert_eq!(parse_cpulist("0-3,5,7-8"), Some(vec![0, 1, 2, 3, 5, 7, 8]));
        assert_eq!(parse_cpulist(""), Some(vec![]));
        assert_eq!(parse_cpulist("3-1"), None);
        assert_eq!(parse_cpulist("x"), None);
        assert_eq!(format_cpulist(&[0, 1, 2, 3, 5, 7, 8]), "0-3,5,7-8");
        assert_eq!(format_cpulist(&[]), "none");
    }

    #[test]
    fn kernel_params_stop_at_the_init_separator() {
        let cmdline = "quiet isolcpus=2-3 rcu_nocbs preempt=full -- --not=kernel rcu_nocbs=9";
        assert_eq!(kernel_param(cmdline, "isolcpus"), Some("2-3"));
        assert_eq!(kernel_param(cmdline, "preempt"), Some("full"));
        assert_eq!(kernel_param(cmdline, "rcu_nocbs"), Some(""));
        assert_eq!(kernel_param(cmdline, "not"), None);
        assert_eq!(rcu_nocbs(cmdline, &[0, 1]), Some(vec![0, 1]));
        assert_eq!(rcu_nocbs("rcu_nocbs=1", &[0, 1]), Some(vec![1]));
        assert_eq!(rcu_nocbs("quiet", &[0, 1]), None);
    }

    #[test]
    fn capabilities_come_from_cap_eff() {
        let status = "Name:\tx\nCapPrm:\t0000000000000000\nCapEff:\t0000000000804000\n";
        let caps = parse_cap_eff(status).unwrap();
        assert!(caps & (1 << CAP_SYS_NICE) != 0);
        assert!(caps & (1 << CAP_IPC_LOCK) != 0);
    }

    /// A v1 cpu hierarchy in a temp dir, as on a kernel with RT group scheduling.
    fn fake_hierarchy(levels: &[(&str, i64)]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "nerve-probe-cg-{}-{}",
            std::process::id(),
            levels.len()
        ));
        let _ = fs::remove_dir_all(&dir);
        for (cg, runtime) in levels {
            let d = dir.join(cg.trim_start_matches('/'));
            fs::create_dir_all(&d).unwrap();
            fs::write(d.join("cpu.rt_runtime_us"), format!("{runtime}\n")).unwrap();
        }
        dir
    }

    #[test]
    fn v1_budgets_are_read_along_the_own_cgroup() {
        let mount = fake_hierarchy(&[("/", 950000), ("/user.slice", 0), ("/system.slice", 0)]);
        let mountinfo = format!(
            "30 25 0:26 / {} rw,relatime shared:9 - cgroup cgroup rw,cpu\n\
             31 25 0:27 / /sys/fs/cgroup/cpuacct rw - cgroup cgroup rw,cpuacct\n",
            mount.display()
        );
        let proc_cgroup = "2:cpuacct:/\n1:cpu:/user.slice\n0::/user.slice\n";
        let facts = cgroup_facts(&mountinfo, proc_cgroup);
        assert!(facts.rt_groups);
        assert_eq!(facts.own_path, "/user.slice");
        assert_eq!(
            facts.own_chain,
            [("/".into(), Some(950000)), ("/user.slice".into(), Some(0))]
        );
        assert_eq!(facts.system_slice, Some(0));
        assert_eq!(facts.nerve_slice, None);
        fs::remove_dir_all(mount).unwrap();
    }

    #[test]
    fn no_rt_files_means_no_rt_group_scheduling() {
        let mountinfo = "30 25 0:26 / /nonexistent rw - cgroup2 cgroup2 rw\n";
        let facts = cgroup_facts(mountinfo, "0::/system.slice/x.service\n");
        assert!(!facts.rt_groups);
        assert_eq!(facts.own_chain.len(), 3);
        assert!(cgroup_facts("", "").mount.is_none());
    }
}
