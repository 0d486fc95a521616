//! What nerve's tests share.
//!
//! A test whose precondition is missing (root, a tool, a device) must not pass silently: CI
//! would then be green without ever running it. [`precondition`] fails the test with the
//! reason, unless the environment says skipping is fine (`NERVE_ALLOW_SKIP=1`, for a
//! developer's laptop), in which case the test says it skipped and returns early.

/// The variable that allows tests to skip when a precondition is missing.
pub const ALLOW_SKIP: &str = "NERVE_ALLOW_SKIP";

/// `true` when `met`; otherwise panics with `what` (the missing precondition), or, with
/// `NERVE_ALLOW_SKIP=1`, prints that the test skipped and returns `false`.
///
/// ```
/// if !nerve_testkit::precondition(1 + 1 == 2, "arithmetic") {
///     return;
/// }
/// ```
#[track_caller]
pub fn precondition(met: bool, what: &str) -> bool {
    if met {
        return true;
    }
    if std::env::var(ALLOW_SKIP).is_ok_and(|v| v == "1") {
        eprintln!("skipped ({ALLOW_SKIP}=1): needs {what}");
        return false;
    }
    panic!("precondition not met: needs {what} (set {ALLOW_SKIP}=1 to skip instead)");
}

/// Whether this process runs as root (effective uid 0).
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe extern "C" {
        fn geteuid() -> u32;
    }
    unsafe { geteuid() == 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_met_precondition_runs_the_test() {
        assert!(precondition(true, "nothing"));
    }

    #[test]
    #[should_panic(expected = "precondition not met: needs a unicorn")]
    fn a_missing_precondition_fails_the_test() {
        // SAFETY: no other test of this binary reads the environment.
        unsafe { std::env::remove_var(ALLOW_SKIP) };
        precondition(false, "a unicorn");
    }
}
