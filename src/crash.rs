//! Named crash points for the crash tests (used by store and service alike, so it lives at
//! the crate root): with the `test-hooks` feature, a process started
//! with `RECAL_CRASH_AT=<name>` aborts at that point (like a kill -9 there). Without the
//! feature this compiles to nothing.

/// Aborts the process if `RECAL_CRASH_AT` names this point (test builds only).
#[inline]
pub fn point(name: &str) {
    #[cfg(feature = "test-hooks")]
    if std::env::var("RECAL_CRASH_AT").is_ok_and(|v| v == name) {
        eprintln!("crash point `{name}` reached: aborting");
        std::process::abort();
    }
    #[cfg(not(feature = "test-hooks"))]
    let _ = name;
}
