//! Run directories: `<base>/<cell>-<UTC time>/` unless the user names one.

use std::io;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Creates the run directory: `out` if given (it may exist; files in it are overwritten),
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
}
