//! The cell configuration: one TOML file per cell, read by every nerve process.
//!
//! Parsing is strict (unknown keys are errors, types must match) and validation runs once, at
//! load, so everything downstream can trust the numbers: finite, in range, with array lengths
//! that match the robot's joint count and the controller's space. Every problem is reported as
//! `FILE: KEY: PROBLEM`, all of them at once, so a user fixes a file in one pass.
//!
//! This crate is plain data: the model, control and sim crates build their objects from it.
//! Joints and links are numbered from 1 in the file, as a control engineer names them.

mod models;
mod names;
mod per_axis;
mod schema;
mod validate;

use std::fmt;
use std::path::{Path, PathBuf};

pub use models::URDF_COMMAND_MARGIN;
pub use names::UnknownName;
pub use schema::*;

/// One problem with a config: the dotted key path (e.g. `robot.mass[1]`) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub key: String,
    pub message: String,
}

impl Problem {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Why a cell config could not be loaded. Display prints one `file: key: problem` line per
/// problem.
#[derive(Debug)]
pub enum ConfigError {
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    Invalid {
        file: PathBuf,
        problems: Vec<Problem>,
    },
}

impl ConfigError {
    /// The problems of `file` found after loading (e.g. against command-line overrides).
    pub fn invalid(file: impl Into<PathBuf>, problems: Vec<Problem>) -> Self {
        ConfigError::Invalid {
            file: file.into(),
            problems,
        }
    }

    pub fn problems(&self) -> &[Problem] {
        match self {
            ConfigError::Read { .. } => &[],
            ConfigError::Invalid { problems, .. } => problems,
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { file, source } => {
                write!(
                    f,
                    "{}: cannot read the cell config: {source}",
                    file.display()
                )
            }
            ConfigError::Invalid { file, problems } => {
                for (i, p) in problems.iter().enumerate() {
                    if i > 0 {
                        writeln!(f)?;
                    }
                    write!(f, "{}: {}: {}", file.display(), p.key, p.message)?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for ConfigError {}

impl CellConfig {
    /// Reads, parses and validates a cell config file.
    ///
    /// A file may start with `extends = "other.toml"` or a list of such files (paths relative
    /// to the file): they are loaded first, in order, and each later one, then this file, is
    /// merged over them key by key: values and arrays replace, tables merge, except that a
    /// table which sets `kind` replaces the base's table whole (a PD controller inherits no
    /// RBF settings). A variant states only what differs from its base.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "cell".into());
        let text = read(path)?;
        let invalid = |problems| ConfigError::Invalid {
            file: path.to_owned(),
            problems,
        };
        if !mentions_extends(&text) {
            return Self::parse_in(&text, &name, dir_of(path)).map_err(invalid);
        }
        let merged = load_merged(path, &text, 0)?;
        let moved = moved_keys(&merged);
        if !moved.is_empty() {
            return Err(invalid(moved));
        }
        let cell: CellConfig = serde_path_to_error::deserialize(toml::Value::Table(merged))
            .map_err(|e| invalid(vec![path_problem(e, None)]))?;
        Self::finish(cell, &name, None).map_err(invalid)
    }

    /// [`CellConfig::load`] with `overrides` set in the merged table before it is read:
    /// (dotted key, value) pairs such as ("controller.k", 10), what `nerve sweep` varies. An
    /// override is checked like the file itself, so a key that does not exist or a value of
    /// the wrong type or out of range is a `file: key: problem` error.
    pub fn load_with(
        path: &Path,
        overrides: &[(String, toml::Value)],
    ) -> Result<Self, ConfigError> {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "cell".into());
        let invalid = |problems| ConfigError::Invalid {
            file: path.to_owned(),
            problems,
        };
        let mut merged = load_merged(path, &read(path)?, 0)?;
        for (key, value) in overrides {
            set_dotted(&mut merged, key, value.clone()).map_err(|p| invalid(vec![p]))?;
        }
        let cell: CellConfig = serde_path_to_error::deserialize(toml::Value::Table(merged))
            .map_err(|e| invalid(vec![path_problem(e, None)]))?;
        Self::finish(cell, &name, None).map_err(invalid)
    }

    /// Parses and validates config text; `name` is the cell's name (the file stem on load).
    /// `extends` is only available through [`CellConfig::load`]; files it names (a URDF,
    /// an EDS) are relative to the working directory.
    pub fn parse(text: &str, name: &str) -> Result<Self, Vec<Problem>> {
        Self::parse_in(text, name, Path::new(""))
    }

    /// [`CellConfig::parse`] with the files it names relative to `dir`.
    fn parse_in(text: &str, name: &str, dir: &Path) -> Result<Self, Vec<Problem>> {
        if let Ok(table) = toml::from_str::<toml::Table>(text) {
            let moved = moved_keys(&table);
            if !moved.is_empty() {
                return Err(moved);
            }
        }
        let de = toml::de::Deserializer::parse(text).map_err(|e| vec![syntax_problem(text, &e)])?;
        let cell: CellConfig =
            serde_path_to_error::deserialize(de).map_err(|e| vec![path_problem(e, Some(text))])?;
        Self::finish(cell, name, Some(dir))
    }

    /// Validates again, after command-line overrides changed values (a `--duration`, say).
    pub fn revalidate(&self) -> Result<(), Vec<Problem>> {
        let problems = validate::validate(self);
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems)
        }
    }

    /// What an offline run needs beyond a valid cell: a length.
    pub fn offline_problems(&self) -> Vec<Problem> {
        validate::offline(self)
    }

    /// What the real-time plant needs beyond a valid cell (`nerve run`, `nerve plant`): a
    /// torque limit on every joint, since the plant is the last line that clamps.
    pub fn realtime_plant_problems(&self) -> Vec<Problem> {
        validate::realtime_plant(self)
    }

    /// Names the cell, makes the files it names relative to `dir` (`None`: they were, by
    /// [`resolve_paths`] as the files were merged), reads its arm, and validates.
    fn finish(mut cell: CellConfig, name: &str, dir: Option<&Path>) -> Result<Self, Vec<Problem>> {
        cell.name = name.to_owned();
        if let Some(dir) = dir {
            if let Some(c) = cell.plant.cia402.as_mut() {
                for d in &mut c.drive {
                    if let Some(eds) = d.eds.as_mut() {
                        *eds = dir.join(&*eds);
                    }
                }
            }
            if let Some(urdf) = cell.robot.urdf.as_mut() {
                *urdf = dir.join(&*urdf);
            }
        }
        // Without its joints nothing else in the cell can be judged.
        models::read_arm(&mut cell).map_err(|p| vec![p])?;
        let problems = validate::validate(&cell);
        if problems.is_empty() {
            Ok(cell)
        } else {
            Err(problems)
        }
    }
}

const MAX_EXTENDS_DEPTH: usize = 8;

/// Keys that moved from `[plant]` to `[plant.sim]` when the plant got adapters: an old file
/// gets told where they went, not just that they are unknown.
const MOVED_TO_PLANT_SIM: [&str; 5] = [
    "substeps",
    "friction",
    "disturbance",
    "payload",
    "brake_deceleration",
];

fn moved_keys(table: &toml::Table) -> Vec<Problem> {
    let Some(toml::Value::Table(plant)) = table.get("plant") else {
        return Vec::new();
    };
    MOVED_TO_PLANT_SIM
        .iter()
        .filter(|key| plant.contains_key(**key))
        .map(|key| {
            Problem::new(
                format!("plant.{key}"),
                format!("the simulator's keys live in [plant.sim]: write `{key}` there"),
            )
        })
        .collect()
}

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: path.to_owned(),
        source,
    })
}

fn mentions_extends(text: &str) -> bool {
    text.lines().any(|l| l.trim_start().starts_with("extends"))
}

/// The file's table with its `extends` chain merged in, base first.
fn load_merged(path: &Path, text: &str, depth: usize) -> Result<toml::Table, ConfigError> {
    let invalid = |key: &str, message: String| ConfigError::Invalid {
        file: path.to_owned(),
        problems: vec![Problem::new(key, message)],
    };
    let mut table: toml::Table =
        toml::from_str(text).map_err(|e: toml::de::Error| ConfigError::Invalid {
            file: path.to_owned(),
            problems: vec![syntax_problem(text, &e)],
        })?;
    resolve_paths(&mut table, dir_of(path));
    let Some(extends) = table.remove("extends") else {
        return Ok(table);
    };
    let bases: Vec<&str> = match &extends {
        toml::Value::String(s) => vec![s.as_str()],
        toml::Value::Array(items) if items.iter().all(|v| v.is_str()) => {
            items.iter().filter_map(|v| v.as_str()).collect()
        }
        _ => {
            return Err(invalid(
                "extends",
                "must be a file path or a list of file paths".into(),
            ));
        }
    };
    if depth >= MAX_EXTENDS_DEPTH {
        return Err(invalid(
            "extends",
            format!("more than {MAX_EXTENDS_DEPTH} levels deep (a cycle?)"),
        ));
    }
    let mut merged = toml::Table::new();
    for base in bases {
        let base_path = dir_of(path).join(base);
        let base_text = read(&base_path)?;
        merge(&mut merged, load_merged(&base_path, &base_text, depth + 1)?);
    }
    merge(&mut merged, table);
    Ok(merged)
}

fn dir_of(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

/// File names in a config are relative to the file that names them: made so here, before
/// files are merged (`[[plant.cia402.drive]] eds`, `[robot] urdf`).
fn resolve_paths(table: &mut toml::Table, dir: &Path) {
    if let Some(toml::Value::String(urdf)) = table.get_mut("robot").and_then(|r| r.get_mut("urdf"))
    {
        *urdf = dir.join(&*urdf).to_string_lossy().into_owned();
    }
    let drives = table
        .get_mut("plant")
        .and_then(|p| p.get_mut("cia402"))
        .and_then(|c| c.get_mut("drive"))
        .and_then(|d| d.as_array_mut());
    for drive in drives.into_iter().flatten() {
        if let Some(toml::Value::String(eds)) = drive.get_mut("eds") {
            *eds = dir.join(&*eds).to_string_lossy().into_owned();
        }
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) if !o.contains_key("kind") => {
                merge(b, o)
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Sets `key` (dotted: `controller.rbf.nodes`) in `table`, creating the tables on the way.
fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), Problem> {
    let mut parts = key.split('.').peekable();
    let mut at = table;
    let mut path = String::new();
    while let Some(part) = parts.next() {
        if part.is_empty() {
            return Err(Problem::new(key, "not a key: an empty part between dots"));
        }
        if !path.is_empty() {
            path.push('.');
        }
        path.push_str(part);
        if parts.peek().is_none() {
            at.insert(part.to_owned(), value);
            return Ok(());
        }
        let next = at
            .entry(part.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match next {
            toml::Value::Table(t) => t,
            _ => {
                return Err(Problem::new(
                    path,
                    "is a value, not a section, so it has no keys",
                ));
            }
        };
    }
    Err(Problem::new(key, "not a key: empty"))
}

fn path_problem(e: serde_path_to_error::Error<toml::de::Error>, text: Option<&str>) -> Problem {
    let key = e.path().to_string();
    let inner = e.into_inner();
    Problem::new(
        if key == "." {
            "(top level)".to_owned()
        } else {
            key
        },
        describe_serde_error(text, &inner),
    )
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

fn syntax_problem(text: &str, e: &toml::de::Error) -> Problem {
    let at = e
        .span()
        .map(|s| format!("line {}", line_of(text, s.start)))
        .unwrap_or_default();
    Problem::new(
        if at.is_empty() { "(syntax)".into() } else { at },
        format!("invalid TOML: {}", e.message().trim()),
    )
}

fn describe_serde_error(text: Option<&str>, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace("unknown field", "unknown key");
    match (text, e.span()) {
        (Some(text), Some(s)) => format!("{message} (line {})", line_of(text, s.start)),
        _ => message,
    }
}
