//! `nerve units CELL.toml [--out DIR] [--user] [--systemd-run]`: systemd units for a cell.
//!
//! One service per process (`nerve-<cell>-supervisor`, `-controller`, `-plant`) and a
//! `nerve-<cell>.target` that starts them together and stops them together (the services
//! are `BindsTo=` and `PartOf=` the target). Each service is Type=notify with a watchdog,
//! the cell's SCHED_FIFO priority and CPU, unlimited locked memory, and restarts on failure
//! but not after a safe stop (exit 2). System units also get `nerve.slice` and
//! `nerve-rt-budget.service`, which make SCHED_FIFO possible on kernels with RT group
//! scheduling (see [`slice_unit`]). `--systemd-run` prints the same services as
//! `systemd-run` command lines instead.
//!
//! Every unit is built once as data ([`Unit`]: sections of `Key=Value` settings, each
//! knowing whether and how `systemd-run` carries it) and rendered either way, so the files
//! and the command lines cannot drift apart.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use nerve_config::{CellConfig, LoopMode, ProcessLoopConfig};

use crate::common::CellArgs;

#[derive(Args, Debug)]
pub struct UnitsArgs {
    /// The cell config (TOML).
    pub cell: PathBuf,
    /// Directory to write the unit files to (default: the current directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// User units (`systemctl --user`) instead of system units.
    #[arg(long)]
    pub user: bool,
    /// Print the equivalent `systemd-run` command lines instead of writing files.
    #[arg(long)]
    pub systemd_run: bool,
    /// iceoryx2 namespace (default: `ipc.namespace`, else the cell's name).
    #[arg(long)]
    pub namespace: Option<String>,
    /// The run directory the processes write to (default: `<output.dir>/<cell>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// Every nerve service's slice (a top-level slice: no `-` in the name).
pub const SLICE: &str = "nerve.slice";
/// The unit that gives [`SLICE`] a real-time budget.
pub const BUDGET_UNIT: &str = "nerve-rt-budget.service";
/// systemd kills a service whose watchdog thread sent no ping for this long.
const WATCHDOG_SEC: u32 = 2;
/// Time systemd gives a service beyond `loop.start_timeout_s` to report READY=1.
const START_MARGIN_S: f64 = 15.0;

pub fn run(args: &UnitsArgs) -> Result<ExitCode, String> {
    let cell = CellArgs {
        cell: args.cell.clone(),
        namespace: args.namespace.clone(),
        mode: None,
        duration: None,
    }
    .load()?;
    let context = Context::new(&cell, args)?;
    let units = units(&cell, &context);
    if args.systemd_run {
        print!("{}", systemd_run_script(&cell, &context, &units));
        return Ok(ExitCode::SUCCESS);
    }
    let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for unit in &units {
        let path = dir.join(&unit.name);
        std::fs::write(&path, unit.file())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    let (install_dir, systemctl) = if args.user {
        ("~/.config/systemd/user", "systemctl --user")
    } else {
        ("/etc/systemd/system", "systemctl")
    };
    println!(
        "install: cp {}/*.{{service,target{}}} {install_dir}/ && {systemctl} daemon-reload\n\
         start:   {systemctl} start {target}    (at boot: {systemctl} enable {target})\n\
         stop:    {systemctl} stop {target}",
        dir.display(),
        if args.user { "" } else { ",slice" },
        target = target_name(&cell),
    );
    Ok(ExitCode::SUCCESS)
}

/// What every unit of a cell shares: absolute paths and the namespace.
pub struct Context {
    exe: PathBuf,
    cell_file: PathBuf,
    namespace: String,
    run_dir: PathBuf,
    user: bool,
}

impl Context {
    fn new(cell: &CellConfig, args: &UnitsArgs) -> Result<Self, String> {
        if !cell
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
        {
            return Err(format!(
                "cell name {:?} cannot be part of a unit name: rename the file to [A-Za-z0-9_.-]",
                cell.name
            ));
        }
        let cwd = std::env::current_dir().map_err(|e| format!("no current directory: {e}"))?;
        let run_dir = args
            .run_dir
            .clone()
            .unwrap_or_else(|| Path::new(&cell.output.dir).join(&cell.name));
        Ok(Self {
            exe: std::env::current_exe()
                .map_err(|e| format!("cannot find the nerve executable: {e}"))?,
            cell_file: args
                .cell
                .canonicalize()
                .map_err(|e| format!("{}: {e}", args.cell.display()))?,
            namespace: cell.namespace(),
            run_dir: cwd.join(run_dir),
            user: args.user,
        })
    }
}

/// One process of the cell as a service.
struct ProcessSpec<'a> {
    /// The `nerve` subcommand, also the unit's suffix.
    role: &'static str,
    what: &'static str,
    settings: &'a ProcessLoopConfig,
}

/// The cell's processes. A drive simulator (`nerve-<cell>-drive-sim.service`) is one more
/// entry here once a cell can have one.
fn processes(cell: &CellConfig) -> Vec<ProcessSpec<'_>> {
    let mut processes = vec![
        ProcessSpec {
            role: "supervisor",
            what: "bounds, verdicts, histograms and the recording",
            settings: &cell.timing.supervisor,
        },
        ProcessSpec {
            role: "controller",
            what: "the control law, answering each state with a torque",
            settings: &cell.timing.controller,
        },
        ProcessSpec {
            role: "plant",
            what: "the clock master and hardware adapter",
            settings: &cell.timing.plant,
        },
    ];
    if cell.drive_sim.enabled {
        // The simulated drives stand in for hardware: they run at the plant's settings.
        processes.push(ProcessSpec {
            role: "drive-sim",
            what: "the simulated CiA 402 drives on the cell's bus",
            settings: &cell.timing.plant,
        });
    }
    processes
}

/// How `systemd-run` carries a setting.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Carry {
    /// `--property=Key=Value`.
    Property,
    /// Its own option, e.g. `--slice=`.
    Option(&'static str),
    /// Unit files only: it names units a transient service does not have (the target,
    /// the budget unit) or belongs to [Install].
    FileOnly,
}

pub struct Setting {
    pub key: &'static str,
    pub value: String,
    pub carry: Carry,
    /// Why, as comment lines above the setting in the file.
    pub why: Option<&'static str>,
}

pub struct Section {
    pub name: &'static str,
    pub settings: Vec<Setting>,
}

pub struct Unit {
    pub name: String,
    pub header: String,
    pub sections: Vec<Section>,
}

impl Unit {
    /// The unit file's text.
    pub fn file(&self) -> String {
        let mut text = String::new();
        for line in self.header.lines() {
            let _ = writeln!(text, "# {line}");
        }
        for section in &self.sections {
            let _ = writeln!(text, "\n[{}]", section.name);
            for s in &section.settings {
                for line in s.why.unwrap_or_default().lines() {
                    let _ = writeln!(text, "# {line}");
                }
                let _ = writeln!(text, "{}={}", s.key, s.value);
            }
        }
        text
    }
}

fn set(key: &'static str, value: impl Into<String>) -> Setting {
    Setting {
        key,
        value: value.into(),
        carry: Carry::Property,
        why: None,
    }
}

impl Setting {
    fn because(mut self, why: &'static str) -> Self {
        self.why = Some(why);
        self
    }

    fn carried(mut self, carry: Carry) -> Self {
        self.carry = carry;
        self
    }
}

fn target_name(cell: &CellConfig) -> String {
    format!("nerve-{}.target", cell.name)
}

fn service_name(cell: &CellConfig, role: &str) -> String {
    format!("nerve-{}-{role}.service", cell.name)
}

/// Every unit of the cell: the services, the target and (system units) the slice and the
/// budget unit.
pub fn units(cell: &CellConfig, ctx: &Context) -> Vec<Unit> {
    let mut units: Vec<Unit> = processes(cell)
        .iter()
        .map(|p| service_unit(cell, ctx, p))
        .collect();
    units.push(target_unit(cell, ctx, &units));
    if !ctx.user {
        units.push(slice_unit());
        units.push(budget_unit());
    }
    units
}

fn service_unit(cell: &CellConfig, ctx: &Context, p: &ProcessSpec) -> Unit {
    let target = target_name(cell);
    let mut unit_section = vec![
        set(
            "Description",
            format!("nerve {}: {} ({})", cell.name, p.role, p.what),
        )
        .carried(Carry::Option("description")),
        set("BindsTo", &target).carried(Carry::FileOnly).because(
            "Started and stopped with the cell's target. No After= between the processes:\n\
                 each waits for its peers (loop.start_timeout_s) and reports READY=1 only once\n\
                 the handshake with them is complete, so an ordering would deadlock.",
        ),
        set("PartOf", &target).carried(Carry::FileOnly),
    ];
    if !ctx.user {
        unit_section.push(
            set("Requires", BUDGET_UNIT)
                .carried(Carry::FileOnly)
                .because("Gives nerve.slice a real-time budget first (see nerve.slice)."),
        );
        unit_section.push(set("After", BUDGET_UNIT).carried(Carry::FileOnly));
    }

    let command = [
        ctx.exe.display().to_string(),
        p.role.to_owned(),
        ctx.cell_file.display().to_string(),
        "--namespace".into(),
        ctx.namespace.clone(),
        "--out".into(),
        ctx.run_dir.display().to_string(),
    ];
    let mut service = vec![
        set("Type", "notify").because(
            "READY=1 after the handshake with the peers, STATUS= once a second,\n\
             STOPPING=1 on an orderly end.",
        ),
        set("NotifyAccess", "main"),
        set("ExecStart", exec_line(&command)),
    ];
    if !ctx.user {
        service.push(
            set("Slice", SLICE).carried(Carry::Option("slice")).because(
                "Where SCHED_FIFO has a budget under RT group scheduling (see nerve.slice).",
            ),
        );
    }
    service.extend([
        set("WatchdogSec", format!("{WATCHDOG_SEC}s")).because(
            "A thread pings every WatchdogSec/2 while the loop makes progress: a hung\n\
             loop is killed (SIGABRT) and restarted.",
        ),
        set(
            "TimeoutStartSec",
            format!(
                "{}s",
                (cell.timing.start_timeout_s + START_MARGIN_S).ceil() as u64
            ),
        ),
        set("Restart", "on-failure")
            .because("Errors (exit 1) restart; a safe stop (exit 2) must not restart by itself."),
        set("RestartPreventExitStatus", "2"),
        set("RestartSec", "1s"),
        set("LimitMEMLOCK", "infinity")
            .because("mlockall (loop.lock_memory) and SCHED_FIFO for the process's own set-up."),
    ]);
    // Lockstep runs under normal scheduling (a SCHED_FIFO yield would starve its peers).
    let priority = p
        .settings
        .priority
        .filter(|_| cell.timing.mode == LoopMode::Realtime);
    if let Some(priority) = priority {
        service.extend([
            set("LimitRTPRIO", priority.to_string()),
            set("CPUSchedulingPolicy", "fifo").because(
                "The cell's priority for the main (loop) thread; with ResetOnFork the threads\n\
                 it starts (recorder, watchdog) begin under normal scheduling. nerve also sets\n\
                 the loop thread's priority itself.",
            ),
            set("CPUSchedulingPriority", priority.to_string()),
            set("CPUSchedulingResetOnFork", "yes"),
        ]);
    }
    if let Some(cpu) = p.settings.cpu {
        service.push(
            set("CPUAffinity", cpu.to_string())
                .because("The cell's CPU for this process ([loop.<process>] cpu)."),
        );
    }
    let mut header = format!(
        "Generated by `nerve units` from {}; regenerate rather than edit.\n\
         The {} of cell {}: {}.",
        ctx.cell_file.display(),
        p.role,
        cell.name,
        p.what
    );
    if ctx.user {
        header.push_str(
            "\nA user service gets SCHED_FIFO and locked memory only within the user's hard\n\
             limits (`<user> - rtprio 99` and `<user> - memlock unlimited` in\n\
             /etc/security/limits.d, which pam_limits applies to user@.service), and not at\n\
             all on kernels with RT group scheduling (see `nerve doctor`).",
        );
    }
    Unit {
        name: service_name(cell, p.role),
        header,
        sections: vec![
            Section {
                name: "Unit",
                settings: unit_section,
            },
            Section {
                name: "Service",
                settings: service,
            },
        ],
    }
}

fn target_unit(cell: &CellConfig, ctx: &Context, services: &[Unit]) -> Unit {
    let names: Vec<&str> = services.iter().map(|u| u.name.as_str()).collect();
    Unit {
        name: target_name(cell),
        header: format!(
            "Generated by `nerve units` from {}.\n\
             Starts the processes of cell {} together; stopping or restarting it stops or\n\
             restarts them all (they are PartOf= it).",
            ctx.cell_file.display(),
            cell.name
        ),
        sections: vec![
            Section {
                name: "Unit",
                settings: vec![
                    set("Description", format!("nerve cell {}", cell.name)),
                    set("Wants", names.join(" ")),
                ],
            },
            Section {
                name: "Install",
                settings: vec![set(
                    "WantedBy",
                    if ctx.user {
                        "default.target"
                    } else {
                        "multi-user.target"
                    },
                )],
            },
        ],
    }
}

/// `nerve.slice`: on kernels with RT group scheduling (`CONFIG_RT_GROUP_SCHED`, a
/// `cpu.rt_runtime_us` file in the cgroup v1 cpu hierarchy) every new cpu cgroup starts
/// with `cpu.rt_runtime_us = 0`, and SCHED_FIFO in it fails with EPERM, even as root: a
/// unit with CPUSchedulingPolicy=fifo fails with status 214/SETSCHEDULER. systemd has no
/// setting for that budget. This slice keeps the cpu controller off its services, so their
/// processes stay in the slice's own cpu cgroup, and [`budget_unit`] gives that one budget.
fn slice_unit() -> Unit {
    Unit {
        name: SLICE.into(),
        header: "Generated by `nerve units`: the slice of every nerve service on this machine.\n\
                 Kernels with RT group scheduling (CONFIG_RT_GROUP_SCHED; the cgroup v1 cpu\n\
                 hierarchy has cpu.rt_runtime_us files) give every new cpu cgroup\n\
                 cpu.rt_runtime_us = 0, where SCHED_FIFO fails with EPERM even as root (a unit\n\
                 with CPUSchedulingPolicy=fifo: status 214/SETSCHEDULER). Keeping the cpu\n\
                 controller off this slice's services leaves their processes in the slice's\n\
                 own cpu cgroup, which nerve-rt-budget.service gives a budget. Better: a kernel\n\
                 without RT group scheduling (boot with rt_group_sched=0 on Linux 6.16+, or a\n\
                 distribution kernel: Debian, Fedora and RHEL build without it); then this is\n\
                 an ordinary slice."
            .into(),
        sections: vec![
            Section {
                name: "Unit",
                settings: vec![set("Description", "nerve real-time services")],
            },
            Section {
                name: "Slice",
                settings: vec![set("DisableControllers", "cpu cpuacct").because(
                    "No cpu cgroup per service: one RT budget for all of them (CPU accounting\n\
                     of the services is lost with it).",
                )],
            },
        ],
    }
}

/// The budget script: in the process's own cpu cgroup (nerve.slice's), if
/// `cpu.rt_runtime_us` is 0, write what the parent has left (its budget minus its other
/// children's). A no-op without RT group scheduling or with a budget already set. Plain
/// POSIX sh: no single quote (it is single-quoted in the unit), no backslash (systemd would
/// unescape it), no `%` (a specifier), and its `$` are left alone by the `:` prefix.
pub const BUDGET_SCRIPT: &[&str] = &[
    "set -eu",
    // This shell's cgroup in the hierarchy with the cpu controller ...
    r#"cg=""; while IFS=: read -r id ctrl path; do case ",$ctrl," in *,cpu,*) cg=$path;; esac; done < /proc/self/cgroup"#,
    // ... and where that (v1) hierarchy is mounted: a cgroup mount with the cpu option.
    r#"mnt=""; while read -r line; do case "$line" in *" - cgroup "*) case ",${line##* }," in *,cpu,*) set -- $line; mnt=$5;; esac;; esac; done < /proc/self/mountinfo"#,
    r#"g="$mnt$cg""#,
    r#"if [ -z "$mnt" ] || [ ! -f "$g/cpu.rt_runtime_us" ]; then echo "nerve-rt-budget: no RT group scheduling, nothing to do"; exit 0; fi"#,
    r#"if [ "$(cat "$g/cpu.rt_runtime_us")" != 0 ]; then echo "nerve-rt-budget: $g has cpu.rt_runtime_us = $(cat "$g/cpu.rt_runtime_us")"; exit 0; fi"#,
    r#"p=$(dirname "$g")"#,
    r#"left=$(cat "$p/cpu.rt_runtime_us")"#,
    r#"if [ "$left" -gt 0 ]; then for s in "$p"/*/cpu.rt_runtime_us; do left=$((left - $(cat "$s"))); done; fi"#,
    r#"if [ "$left" = 0 ] || [ "$left" -lt -1 ]; then echo "nerve-rt-budget: $p has no real-time budget left for $g" >&2; exit 1; fi"#,
    r#"echo "$left" > "$g/cpu.rt_runtime_us""#,
    r#"echo "nerve-rt-budget: $g/cpu.rt_runtime_us = $left""#,
];

fn budget_unit() -> Unit {
    // Single quotes around the script (it has none inside), continued over lines.
    let script = BUDGET_SCRIPT.join("; \\\n    ");
    Unit {
        name: BUDGET_UNIT.into(),
        header: "Generated by `nerve units`: gives nerve.slice's cpu cgroup a real-time budget\n\
                 when RT group scheduling left it none (see nerve.slice): what its parent has\n\
                 left. Runs before every nerve service starts (their Requires=/After=); a no-op\n\
                 on kernels without RT group scheduling or once the budget is set."
            .into(),
        sections: vec![
            Section {
                name: "Unit",
                settings: vec![set(
                    "Description",
                    "nerve: real-time budget for nerve.slice",
                )],
            },
            Section {
                name: "Service",
                settings: vec![
                    set("Type", "oneshot"),
                    set("Slice", SLICE),
                    set("ExecStart", format!(":/bin/sh -c '{script}'"))
                        .because("':': systemd substitutes no $VARIABLES; the script is plain sh."),
                ],
            },
        ],
    }
}

/// An ExecStart= command line: each word quoted for systemd when it needs it, `%` and `$`
/// doubled (specifiers and variables).
fn exec_line(words: &[String]) -> String {
    words
        .iter()
        .map(|w| {
            let w = w.replace('%', "%%").replace('$', "$$");
            if w.chars().any(|c| c.is_whitespace() || "\"'\\;".contains(c)) {
                format!("\"{}\"", w.replace('\\', "\\\\").replace('"', "\\\""))
            } else {
                w
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// A word for a POSIX shell: as is when safe, else single-quoted.
fn shell_word(word: &str) -> String {
    if !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_/.,:=@+-%".contains(c))
    {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// The services as `systemd-run` command lines (one per process, continued over lines),
/// with what the unit files have and a transient service cannot.
fn systemd_run_script(cell: &CellConfig, ctx: &Context, units: &[Unit]) -> String {
    let mut text = format!(
        "# The processes of cell {} as transient services (`nerve units --systemd-run`).\n\
         # Any order works; --no-block because each reports READY=1 only once its peers are up.\n\
         # The unit files (`nerve units`) also have a target that starts and stops them\n\
         # together, and nerve.slice with its budget unit, which kernels with RT group\n\
         # scheduling need for SCHED_FIFO under systemd (see `nerve doctor`).\n",
        cell.name
    );
    for unit in units
        .iter()
        .filter(|u| u.name.ends_with(".service") && u.name != BUDGET_UNIT)
    {
        let mut words = vec!["systemd-run".to_owned()];
        if ctx.user {
            words.push("--user".into());
        }
        words.extend([
            "--no-block".into(),
            "--collect".into(),
            format!("--unit={}", unit.name.trim_end_matches(".service")),
        ]);
        let mut command = String::new();
        for s in unit.sections.iter().flat_map(|s| &s.settings) {
            match s.carry {
                Carry::FileOnly => {}
                Carry::Option(option) => words.push(format!("--{option}={}", s.value)),
                Carry::Property if s.key == "ExecStart" => command = s.value.clone(),
                Carry::Property => words.push(format!("--property={}={}", s.key, s.value)),
            }
        }
        // The options filled into lines, the command on a line of its own.
        let mut lines = fill(words.iter().map(|w| shell_word(w)), SCRIPT_WIDTH);
        let argv: Vec<String> = exec_words(&command)
            .iter()
            .map(|w| shell_word(&w.replace("$$", "$").replace("%%", "%")))
            .collect();
        lines.push(argv.join(" "));
        let _ = writeln!(text, "{}", lines.join(" \\\n    "));
    }
    let _ = writeln!(
        text,
        "# Stop the run (the plant ends it in order; the others follow its last sample):\n\
         #   systemctl{} stop {}",
        if ctx.user { " --user" } else { "" },
        service_name(cell, "plant")
    );
    text
}

/// Width the `systemd-run` lines are filled to.
const SCRIPT_WIDTH: usize = 92;

/// Words joined by spaces into lines of at most `width` characters (a longer word gets a
/// line of its own).
fn fill(words: impl Iterator<Item = String>, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in words {
        match lines.last_mut() {
            Some(line) if line.len() + 1 + word.len() <= width => {
                line.push(' ');
                line.push_str(&word);
            }
            _ => lines.push(word),
        }
    }
    lines
}

/// Splits an ExecStart= line back into words (double quotes and backslashes as
/// [`exec_line`] writes them).
fn exec_words(line: &str) -> Vec<String> {
    let (mut words, mut word, mut quoted, mut escaped, mut any) =
        (Vec::new(), String::new(), false, false, false);
    for c in line.chars() {
        match c {
            _ if escaped => {
                word.push(c);
                escaped = false;
            }
            '\\' if quoted => escaped = true,
            '"' => {
                quoted = !quoted;
                any = true;
            }
            c if c.is_whitespace() && !quoted => {
                if any || !word.is_empty() {
                    words.push(std::mem::take(&mut word));
                }
                any = false;
            }
            c => word.push(c),
        }
    }
    if any || !word.is_empty() {
        words.push(word);
    }
    words
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exec_lines_round_trip() {
        let words: Vec<String> = [
            "/opt/my nerve/nerve",
            "plant",
            "a\"b",
            "50%",
            "$HOME",
            "x\\y",
        ]
        .map(String::from)
        .to_vec();
        let line = exec_line(&words);
        assert_eq!(
            line,
            r#""/opt/my nerve/nerve" plant "a\"b" 50%% $$HOME "x\\y""#
        );
        let back: Vec<String> = exec_words(&line)
            .iter()
            .map(|w| w.replace("$$", "$").replace("%%", "%"))
            .collect();
        assert_eq!(back, words);
    }

    #[test]
    fn the_budget_script_survives_unit_file_quoting() {
        for statement in BUDGET_SCRIPT {
            assert!(!statement.contains(['\'', '\\', '%']), "{statement}");
        }
    }

    #[test]
    fn words_fill_lines() {
        let words = ["aaaa", "bb", "cc", "dddddddd", "e"].map(String::from);
        assert_eq!(
            fill(words.into_iter(), 7),
            ["aaaa bb", "cc", "dddddddd", "e"]
        );
    }

    #[test]
    fn shell_words_are_quoted_when_needed() {
        assert_eq!(
            shell_word("--property=Type=notify"),
            "--property=Type=notify"
        );
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
        assert_eq!(shell_word(""), "''");
    }
}
