//! Run directories: `<base>/<cell>-<UTC time>/` unless the user names one, and the JSON files
//! written into them.

use std::io;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Creates the run directory: `out` if given (it may exist: see [`remove_previous_run`]),
/// else a new `<base>/<cell>-YYYYMMDD-HHMMSS[-N]`.
pub fn create_run_dir(out: Option<&Path>, base: &Path, cell: &str) -> io::Result<PathBuf> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)?;
        return Ok(dir.to_owned());
    }
    std::fs::create_dir_all(base)?;
    let stamp = utc_stamp(SystemTime::now());
    for attempt in 1.. {
        let name = if attempt == 1 {
            format!("{cell}-{stamp}")
        } else {
            format!("{cell}-{stamp}-{attempt}")
        };
        let dir = base.join(name);
        // create_dir (not _all) fails if it exists, so two runs in one second never share one.
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    unreachable!("the attempt counter is unbounded")
}

/// Removes from `dir` what a previous run into the same directory left and a new run would
/// read or be taken for: the files named in `names`, and with `segments` the finished
/// recording segments (`<name>-NNNN.mcap`, `<name>-NNNN.hlog`), which a shorter new run would
/// not overwrite. Returns the names removed. Files of other names are left alone.
pub fn remove_previous_run(dir: &Path, names: &[&str], segments: bool) -> io::Result<Vec<String>> {
    let mut removed = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if names.contains(&name.as_str()) || (segments && is_segment(&name)) {
            std::fs::remove_file(entry.path())?;
            removed.push(name);
        }
    }
    removed.sort();
    Ok(removed)
}

/// Writes `value` as pretty JSON to `dir/name`, creating `dir` if needed: the status files
/// of the processes and the bench's bench.json.
pub fn write_json(dir: &Path, name: &str, value: &impl serde::Serialize) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(
        &path,
        serde_json::to_string_pretty(value).expect("serialises"),
    )
    .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// `<name>-NNNN.mcap` or `<name>-NNNN.hlog`: a finished recording segment.
fn is_segment(name: &str) -> bool {
    let Some(stem) = name
        .strip_suffix(".mcap")
        .or_else(|| name.strip_suffix(".hlog"))
    else {
        return false;
    };
    stem.rsplit_once('-').is_some_and(|(base, number)| {
        !base.is_empty() && number.len() >= 4 && number.bytes().all(|b| b.is_ascii_digit())
    })
}

/// `YYYYMMDD-HHMMSS` in UTC.
fn utc_stamp(t: SystemTime) -> String {
    let secs = t
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_gregorian() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
    }

    #[test]
    fn runs_in_the_same_second_get_their_own_directory() {
        let base = std::env::temp_dir().join(format!("nerve-run-dir-{}", std::process::id()));
        let a = create_run_dir(None, &base, "cell").unwrap();
        let b = create_run_dir(None, &base, "cell").unwrap();
        assert_ne!(a, b);
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn a_previous_runs_files_and_segments_go_and_nothing_else() {
        let dir = std::env::temp_dir().join(format!("nerve-previous-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in [
            "summary.json",
            "recording-0003.mcap",
            "wake_latency-0012.hlog",
            "wake_latency.hlog",
            "notes-v2.mcap",
            "mine.txt",
        ] {
            std::fs::write(dir.join(name), b"x").unwrap();
        }
        let removed = remove_previous_run(&dir, &["summary.json"], true).unwrap();
        assert_eq!(
            removed,
            [
                "recording-0003.mcap",
                "summary.json",
                "wake_latency-0012.hlog"
            ]
        );
        let mut left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["mine.txt", "notes-v2.mcap", "wake_latency.hlog"]);
        assert!(remove_previous_run(&dir, &[], false).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
