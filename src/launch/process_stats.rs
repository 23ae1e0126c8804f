//! A process's resident memory and CPU time, read from Linux's `/proc` (the soak samples every
//! node each wall second).

/// Clock ticks per second of `/proc/<pid>/stat`'s times: Linux's `USER_HZ`, fixed at 100 in
/// its user ABI whatever the kernel's own tick rate.
const USER_HZ: f64 = 100.0;

/// One reading of one process.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ProcessSample {
    /// Resident set size now (`VmRSS`), bytes.
    pub rss_bytes: u64,
    /// Peak resident set size so far (`VmHWM`), bytes: catches a peak between two samples.
    pub peak_rss_bytes: u64,
    /// User + system CPU time since the process started, s (10 ms resolution).
    pub cpu_s: f64,
}

/// `pid`'s reading; `None` if it has gone (or `/proc` cannot be read).
pub fn sample(pid: u32) -> Option<ProcessSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb = |key: &str| -> Option<u64> {
        let line = status.lines().find(|l| l.starts_with(key))?;
        line[key.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()
    };
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    Some(ProcessSample {
        rss_bytes: kb("VmRSS:")? * 1024,
        peak_rss_bytes: kb("VmHWM:")? * 1024,
        cpu_s: cpu_seconds(&stat)?,
    })
}

/// `pid`'s parent process, `None` if it has gone.
pub fn parent(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat_fields(&stat)?.get(1)?.parse().ok()
}

/// The fields of a `/proc/<pid>/stat` line from field 3 (state) on. The command name (field 2)
/// is in parentheses and may itself hold spaces and parentheses: they are counted after the
/// last `)`.
fn stat_fields(stat: &str) -> Option<Vec<&str>> {
    Some(stat[stat.rfind(')')? + 1..].split_whitespace().collect())
}

/// utime + stime of a `/proc/<pid>/stat` line, s.
fn cpu_seconds(stat: &str) -> Option<f64> {
    let fields = stat_fields(stat)?;
    // From the state (field 3): ppid is the 2nd, utime (14) and stime (15) the 12th and 13th.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) as f64 / USER_HZ)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_is_read_after_the_command_name() {
        // A name with a space and a parenthesis; utime 250, stime 50 ticks.
        let line = "1234 (we(ird name) S 1 1234 1234 0 -1 4194304 100 0 0 0 250 50 0 0 20 0 1 0";
        assert_eq!(cpu_seconds(line), Some(3.0));
        assert_eq!(cpu_seconds("garbage"), None);
    }

    /// This process: resident, with a peak no lower than now, and some CPU spent.
    #[test]
    fn this_process_is_sampled() {
        let s = sample(std::process::id()).expect("own /proc entry");
        assert!(s.rss_bytes > 0 && s.peak_rss_bytes >= s.rss_bytes, "{s:?}");
        assert!(s.cpu_s >= 0.0);
        assert_eq!(sample(u32::MAX), None);
        assert_eq!(
            parent(std::process::id()),
            Some(std::os::unix::process::parent_id())
        );
        assert_eq!(parent(u32::MAX), None);
    }
}
