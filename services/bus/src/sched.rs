//! How a node asks the kernel to run it promptly: every wait on the quicklook's path — a
//! replay's sleep to a sample's due time, a node's poll for its inputs — ends in a wake-up,
//! and the wake-up's delay is the latency's tail.
//!
//! Two settings, neither needing a privilege:
//! - a timer slack of 1 µs (the default 50 µs lets the kernel defer a wake-up to batch it);
//! - in a paced run, a scheduler slice of 100 µs instead of the default (0.7 ms × (1 +
//!   log₂ CPUs): 1.4 ms on two CPUs). Linux's EEVDF scheduler (6.6 and later) runs the
//!   runnable task with the earliest virtual deadline, `vruntime + slice`; since 6.12 a task
//!   may ask for its own slice (`sched_attr.sched_runtime` of `SCHED_OTHER`, 0.1–100 ms), and a
//!   waking task with a shorter slice preempts one with a longer. A node woken for a sample
//!   then takes its CPU from another process's task at once instead of after that task's
//!   slice or the next 4 ms tick. It gains no CPU share: a task that has run more than its
//!   share is not eligible, whatever its slice. On a 2-CPU VM with a shell forking a short
//!   job every 37 ms beside a paced 1× run, the gyro → product p99 went from 1.7 ms to
//!   1.0–1.2 ms and the p99.9 from 3.3 ms to 1.0–1.8 ms (README); on a quiet machine there is
//!   little to take back. At `max` speed the default stands: there the nodes are CPU-bound
//!   and no latency is measured.
//!
//! Tried and left out: polling with 10 µs sleeps instead of yields (a sleep's end is a
//! wake-up, which would take the CPU back from a task a yield left it to). The vCPU then
//! halts between the sleeps, and the median latency rose from 85 to 130–170 µs.

/// Timer slack of the node's threads (inherited by those it starts), ns.
const TIMER_SLACK_NS: std::os::raw::c_ulong = 1_000;

/// The scheduler slice a paced node's threads ask for, ns: the kernel's smallest.
pub const PACED_SLICE_NS: u64 = 100_000;

/// Sets the calling thread's timer slack (inherited by the threads it starts).
pub fn tight_timers() {
    if let Err(e) = nix::sys::prctl::set_timerslack(TIMER_SLACK_NS) {
        // Only latency suffers: say so and go on.
        tracing::warn!("setting the timer slack: {e}");
    }
}

/// Asks for a [`PACED_SLICE_NS`] slice for the calling thread and those it starts after
/// (a new thread inherits its creator's scheduling attributes). A kernel before 6.12 takes the
/// request and ignores it; an error is returned only if the call itself is refused.
pub fn short_slice() -> std::io::Result<()> {
    let attr = libc::sched_attr {
        size: std::mem::size_of::<libc::sched_attr>() as u32,
        sched_policy: libc::SCHED_OTHER as u32,
        sched_flags: 0,
        sched_nice: nice_now()?,
        sched_priority: 0,
        sched_runtime: PACED_SLICE_NS,
        sched_deadline: 0,
        sched_period: 0,
    };
    // libc has no wrapper for this system call; nix neither.
    // SAFETY: `sched_setattr(2)` reads `attr.size` bytes from the pointer, which points at a
    // whole, initialised `sched_attr` that outlives the call; pid 0 is the calling thread and
    // flags must be 0. The kernel writes no memory of ours.
    #[allow(unsafe_code)]
    let r = unsafe {
        libc::syscall(
            libc::SYS_sched_setattr,
            0,
            &attr as *const libc::sched_attr,
            0u32,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The calling thread's nice value, which `sched_setattr` would otherwise reset to 0.
fn nice_now() -> std::io::Result<i32> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat")?;
    // Field 19 is the nice value; the command (field 2) is parenthesised and may hold spaces.
    let after = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or("");
    after
        .split_whitespace()
        .nth(16)
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| std::io::Error::other("no nice value in /proc/thread-self/stat"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slice_of_this_thread() -> Option<u64> {
        let sched = std::fs::read_to_string("/proc/thread-self/sched").ok()?;
        sched
            .lines()
            .find(|l| l.starts_with("se.slice"))
            .and_then(|l| l.rsplit(':').next())
            .and_then(|v| v.trim().parse().ok())
    }

    /// The slice is the thread's and its new threads', not its creator's, and the thread's
    /// nice value (raised to 3 first, which needs no privilege) is kept. A kernel without
    /// per-task slices (before 6.12) shows none: the test says so and checks only that the
    /// request was taken and the nice value kept.
    #[test]
    fn a_short_slice_is_the_calling_thread_s_and_its_children_s() {
        let before = slice_of_this_thread();
        let nice = 3;
        let (mine, child, nice_after) = std::thread::spawn(move || {
            // `/proc/thread-self` is `<pid>/task/<tid>`; renice of a tid changes that thread.
            let me = std::fs::read_link("/proc/thread-self").expect("thread-self");
            let tid = me.file_name().expect("tid").to_string_lossy().into_owned();
            let reniced = std::process::Command::new("renice")
                .args(["-n", &nice.to_string(), "-p", &tid])
                .output()
                .expect("renice");
            assert!(reniced.status.success(), "{reniced:?}");
            assert_eq!(nice_now().expect("nice"), nice, "reniced");
            short_slice().expect("sched_setattr");
            let child = std::thread::spawn(slice_of_this_thread)
                .join()
                .expect("join");
            (slice_of_this_thread(), child, nice_now().expect("nice"))
        })
        .join()
        .expect("join");
        match before {
            Some(default) => {
                assert_eq!(mine, Some(PACED_SLICE_NS));
                assert_eq!(child, Some(PACED_SLICE_NS));
                assert_eq!(slice_of_this_thread(), Some(default), "the creator's own");
            }
            None => eprintln!("this kernel shows no se.slice: the slice was not checked"),
        }
        assert_eq!(nice_after, nice);
    }
}
