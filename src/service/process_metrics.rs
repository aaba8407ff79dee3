//! The process's own figures for `/metrics`, in the Prometheus client libraries' standard
//! names (`process_cpu_seconds_total`, `process_resident_memory_bytes`, …), read from Linux's
//! `/proc` at each scrape. Elsewhere, or when `/proc` cannot be read, the families are absent
//! (never zero: a zero would read as a real figure).

use std::fmt::Write;

/// Linux's `USER_HZ`: the unit of `/proc/*/stat` times, fixed at 100 by the kernel ABI on every
/// architecture Rust targets.
const USER_HZ: f64 = 100.0;

/// The process families as exposition text, `# HELP` and `# TYPE` first.
pub fn render() -> String {
    let mut out = String::new();
    let mut family = |name: &str, kind: &str, help: &str, value: Option<f64>| {
        if let Some(v) = value {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}"
            );
        }
    };
    let stat = read_stat();
    family(
        "process_cpu_seconds_total",
        "counter",
        "Total user and system CPU time spent in seconds",
        stat.as_ref().map(|s| s.cpu_seconds),
    );
    family(
        "process_start_time_seconds",
        "gauge",
        "Start time of the process since unix epoch in seconds",
        stat.as_ref()
            .and_then(|s| Some(boot_time_s()? + s.start_ticks / USER_HZ)),
    );
    family(
        "process_virtual_memory_bytes",
        "gauge",
        "Virtual memory size in bytes",
        stat.as_ref().map(|s| s.virtual_bytes),
    );
    family(
        "process_resident_memory_bytes",
        "gauge",
        "Resident memory size in bytes",
        resident_bytes(),
    );
    family(
        "process_open_fds",
        "gauge",
        "Number of open file descriptors",
        std::fs::read_dir("/proc/self/fd")
            .ok()
            .map(|d| d.count() as f64),
    );
    family(
        "process_max_fds",
        "gauge",
        "Maximum number of open file descriptors",
        max_fds(),
    );
    out
}

struct Stat {
    cpu_seconds: f64,
    start_ticks: f64,
    virtual_bytes: f64,
}

/// `/proc/self/stat`: after the command name (in parentheses, which may hold spaces), field
/// 14 is utime, 15 stime, 22 starttime, 23 vsize (proc(5)).
fn read_stat() -> Option<Stat> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after_name = &text[text.rfind(')')? + 1..];
    // `after_name` starts at field 3 (state).
    let field =
        |n: usize| -> Option<f64> { after_name.split_whitespace().nth(n - 3)?.parse().ok() };
    Some(Stat {
        cpu_seconds: (field(14)? + field(15)?) / USER_HZ,
        start_ticks: field(22)?,
        virtual_bytes: field(23)?,
    })
}

/// `btime` of `/proc/stat`: when the machine booted, in unix seconds.
fn boot_time_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("btime "))?
        .trim()
        .parse()
        .ok()
}

/// `VmRSS` of `/proc/self/status` (kB there, whatever the page size).
fn resident_bytes() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024.0)
}

/// The soft limit of "Max open files" in `/proc/self/limits`.
fn max_fds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/limits").ok()?;
    let rest = text
        .lines()
        .find_map(|l| l.strip_prefix("Max open files"))?;
    rest.split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(target_os = "linux")]
    fn every_family_is_present_and_plausible_on_linux() {
        let text = super::render();
        let value = |name: &str| -> f64 {
            text.lines()
                .find_map(|l| l.strip_prefix(&format!("{name} ")))
                .unwrap_or_else(|| panic!("{name} missing:\n{text}"))
                .parse()
                .unwrap()
        };
        assert!(value("process_cpu_seconds_total") >= 0.0);
        assert!(value("process_resident_memory_bytes") > 1e6);
        assert!(value("process_virtual_memory_bytes") >= value("process_resident_memory_bytes"));
        assert!(value("process_open_fds") >= 3.0);
        assert!(value("process_max_fds") >= value("process_open_fds"));
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        let start = value("process_start_time_seconds");
        // Seconds since the epoch, not clock ticks: this test process began moments ago.
        assert!(
            start <= now + 1.0 && start > now - 6.0 * 3600.0,
            "{start} vs {now}"
        );
        assert_eq!(text.matches("# HELP ").count(), 6);
        assert_eq!(text.matches("# TYPE ").count(), 6);
    }
}
