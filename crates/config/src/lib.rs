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
mod per_axis;
mod schema;
mod validate;

use std::fmt;
use std::path::{Path, PathBuf};

pub use schema::*;

/// One problem with a config: the dotted key path (e.g. `robot.mass[1]`) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub key: String,
    pub message: String,
}

impl Problem {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { key: key.into(), message: message.into() }
    }
}

/// Why a cell config could not be loaded. Display prints one `file: key: problem` line per
/// problem.
#[derive(Debug)]
pub enum ConfigError {
    Read { file: PathBuf, source: std::io::Error },
    Invalid { file: PathBuf, problems: Vec<Problem> },
}

impl ConfigError {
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
                write!(f, "{}: cannot read the cell config: {source}", file.display())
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
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { file: path.to_owned(), source })?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        Self::parse(&text, name.as_deref().unwrap_or("cell"))
            .map_err(|problems| ConfigError::Invalid { file: path.to_owned(), problems })
    }

    /// Parses and validates config text; `name` is the cell's name (the file stem on load).
    pub fn parse(text: &str, name: &str) -> Result<Self, Vec<Problem>> {
        let de = toml::de::Deserializer::parse(text).map_err(|e| vec![syntax_problem(text, &e)])?;
        let mut cell: CellConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            vec![Problem::new(
                if key == "." { "(top level)".to_owned() } else { key },
                describe_serde_error(text, &inner),
            )]
        })?;
        cell.name = name.to_owned();
        let problems = validate::validate(&cell);
        if problems.is_empty() { Ok(cell) } else { Err(problems) }
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

fn syntax_problem(text: &str, e: &toml::de::Error) -> Problem {
    let at = e.span().map(|s| format!("line {}", line_of(text, s.start))).unwrap_or_default();
    Problem::new(if at.is_empty() { "(syntax)".into() } else { at }, format!("invalid TOML: {}", e.message().trim()))
}

fn describe_serde_error(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace("unknown field", "unknown key");
    match e.span() {
        Some(s) => format!("{message} (line {})", line_of(text, s.start)),
        None => message,
    }
}

