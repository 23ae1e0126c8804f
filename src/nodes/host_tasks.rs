//! The CPU the host's other tasks took while a run was measured, from the kernel's scheduler
//! account of every thread (`/proc/<pid>/task/<tid>/schedstat`).
//!
//! A paced node that wakes for a sample waits for whatever holds its CPU. A user task is
//! preempted at once by a waking node with the shorter slice (the bus crate's `sched`
//! module), but a kernel thread on a kernel built without preemption (`PREEMPT_NONE`, as on
//! the development VM) keeps the CPU until it sleeps: its runs are the node's delays. The
//! development VM's `kdamond.0` (DAMON's page-out scheme) runs for 1–1.5 ms about twice a
//! second; in the runs where those runs fell on the samples' 100 ms grid they were the 1×
//! quicklook's p99.9 tail (README, "A sixth session"). The latency report names such tasks,
//! so that a measurement says what disturbed it.
//!
//! A thread that ended before the second look is not listed (its account is gone with it);
//! one that started between the looks counts whole. A process that ended is counted in the
//! one that reaped it (`cutime` and `cstime` of its `stat`, in 10 ms units): a shell's
//! short-lived commands are the shell's ended children. `/proc/stat` would count every task,
//! but in ticks sampled at the timer interrupt, which miss most of the nodes' short runs: over
//! a 5-min 1× run it gave the host 11.85 s busy while the launcher and its nodes alone had
//! taken 13.16 s.

use std::collections::HashMap;
use std::path::Path;

/// One thread's scheduler account at a look.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Account {
    /// The thread group (process) id.
    pid: u32,
    /// The thread's name (`comm`, at most 15 bytes).
    name: String,
    /// Time on a CPU since the thread started, ns.
    run_ns: u64,
    /// Times the thread was put on a CPU since it started.
    runs: u64,
}

/// Every thread's scheduler account at one instant, and each process's parent and the CPU
/// time of its children that ended and were reaped.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// By thread id.
    threads: HashMap<u32, Account>,
    /// Process id → parent's process id.
    parents: HashMap<u32, u32>,
    /// Process id → its name and its ended and reaped children's CPU time, ticks.
    reaped: HashMap<u32, (String, u64)>,
}

/// The unit of `cutime` and `cstime`: `USER_HZ`, 100 on every architecture the kernel still
/// builds for, whatever its tick rate (the times themselves are the children's precise ones).
const MS_PER_TICK: f64 = 10.0;

impl Snapshot {
    /// Reads `/proc`; `None` if this kernel keeps no scheduler accounts (`CONFIG_SCHED_INFO`).
    pub fn take() -> Option<Snapshot> {
        let s = Snapshot::take_in(Path::new("/proc"));
        (!s.threads.is_empty()).then_some(s)
    }

    /// Reads a `/proc`-like tree at `root`. Threads come and go while it is read: one whose
    /// files are gone or not as the kernel writes them is left out.
    pub fn take_in(root: &Path) -> Snapshot {
        let mut s = Snapshot::default();
        let Ok(procs) = std::fs::read_dir(root) else {
            return s;
        };
        for p in procs.flatten() {
            let Some(pid) = p.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
                continue;
            };
            let dir = p.path();
            if let Some(st) = read(&dir.join("stat")).as_deref().and_then(parse_stat) {
                s.parents.insert(pid, st.ppid);
                s.reaped.insert(pid, (st.name, st.children_ticks));
            }
            let Ok(tasks) = std::fs::read_dir(dir.join("task")) else {
                continue;
            };
            for t in tasks.flatten() {
                let Some(tid) = t.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
                    continue;
                };
                let dir = t.path();
                let (Some(stat), Some(name)) =
                    (read(&dir.join("schedstat")), read(&dir.join("comm")))
                else {
                    continue;
                };
                if let Some((run_ns, runs)) = parse_schedstat(&stat) {
                    let name = name.trim_end().to_string();
                    s.threads.insert(
                        tid,
                        Account {
                            pid,
                            name,
                            run_ns,
                            runs,
                        },
                    );
                }
            }
        }
        s
    }

    /// Whether process `pid` is `root` or descends from it (by the parents of either look).
    fn descends(&self, other: &Snapshot, mut pid: u32, root: u32) -> bool {
        // A bound on the walk: a parent map read while processes came and went may loop.
        for _ in 0..64 {
            if pid == root {
                return true;
            }
            match self.parents.get(&pid).or_else(|| other.parents.get(&pid)) {
                Some(&p) if p != 0 && p != pid => pid = p,
                _ => return false,
            }
        }
        false
    }
}

/// A thread's use of the CPU between two looks.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TaskShare {
    /// Its process id.
    pub pid: u32,
    /// Its thread id.
    pub tid: u32,
    /// Its name (`comm`).
    pub name: String,
    /// CPU time, ms.
    pub cpu_ms: f64,
    /// Times it was put on a CPU.
    pub runs: u64,
    /// Its mean run, µs: what a node waits behind it when it cannot be preempted.
    pub mean_run_us: f64,
}

/// The CPU the tasks outside a process tree took between two looks.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OtherTasks {
    /// The tree's root process (the launcher): it and its descendants are left out.
    pub excluded_root: u32,
    /// CPU time of the other threads alive at both looks or started between them, s.
    pub cpu_s: f64,
    /// Those threads that ran.
    pub threads: usize,
    /// The ones that took the most CPU, most first.
    pub top: Vec<TaskShare>,
    /// CPU time of the other processes' children that ended and were reaped between the looks,
    /// s.
    pub reaped_s: f64,
    /// The processes whose reaped children took the most, most first.
    pub reapers: Vec<ReapedShare>,
}

/// The CPU a process's children took that ended and were reaped (waited for) by it between
/// two looks: a shell's commands, say.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReapedShare {
    /// The reaping process's id.
    pub pid: u32,
    /// Its name (`comm`).
    pub name: String,
    /// Its reaped children's CPU time, ms (in 10 ms steps).
    pub cpu_ms: f64,
}

/// The CPU the threads outside `root`'s process tree took from `before` to `after`, with the
/// `top` that took the most.
pub fn other_tasks(before: &Snapshot, after: &Snapshot, root: u32, top: usize) -> OtherTasks {
    let mut shares: Vec<TaskShare> = after
        .threads
        .iter()
        .filter(|(_, a)| !after.descends(before, a.pid, root))
        .filter_map(|(&tid, a)| {
            // A thread id reused by a new thread counts whole, as a thread new since `before`.
            let (run_ns, runs) = match before.threads.get(&tid) {
                Some(b) if b.pid == a.pid && b.run_ns <= a.run_ns && b.runs <= a.runs => {
                    (a.run_ns - b.run_ns, a.runs - b.runs)
                }
                _ => (a.run_ns, a.runs),
            };
            (runs > 0).then(|| TaskShare {
                pid: a.pid,
                tid,
                name: a.name.clone(),
                cpu_ms: run_ns as f64 * 1e-6,
                runs,
                mean_run_us: run_ns as f64 * 1e-3 / runs as f64,
            })
        })
        .collect();
    shares.sort_by(|a, b| b.cpu_ms.total_cmp(&a.cpu_ms).then(a.tid.cmp(&b.tid)));
    let cpu_s = shares.iter().map(|s| s.cpu_ms).sum::<f64>() * 1e-3;
    let threads = shares.len();
    shares.truncate(top);
    let mut reapers: Vec<ReapedShare> = after
        .reaped
        .iter()
        .filter(|&(&pid, _)| !after.descends(before, pid, root))
        .filter_map(|(&pid, (name, ticks))| {
            // A process id reused by a new process counts whole, as a process new since.
            let since = match before.reaped.get(&pid) {
                Some((n, b)) if n == name && b <= ticks => ticks - b,
                _ => *ticks,
            };
            (since > 0).then(|| ReapedShare {
                pid,
                name: name.clone(),
                cpu_ms: since as f64 * MS_PER_TICK,
            })
        })
        .collect();
    reapers.sort_by(|a, b| b.cpu_ms.total_cmp(&a.cpu_ms).then(a.pid.cmp(&b.pid)));
    let reaped_s = reapers.iter().map(|r| r.cpu_ms).sum::<f64>() * 1e-3;
    reapers.truncate(top);
    OtherTasks {
        excluded_root: root,
        cpu_s,
        threads,
        top: shares,
        reaped_s,
        reapers,
    }
}

fn read(path: &Path) -> Option<String> {
    std::fs::read_to_string(path).ok()
}

/// `schedstat`: `run_ns wait_ns runs`.
fn parse_schedstat(s: &str) -> Option<(u64, u64)> {
    let mut f = s.split_ascii_whitespace().map(str::parse::<u64>);
    let run = f.next()?.ok()?;
    let _wait = f.next()?.ok()?;
    let runs = f.next()?.ok()?;
    Some((run, runs))
}

/// What a process's `stat` tells of it here.
#[derive(Debug, PartialEq)]
struct Stat {
    name: String,
    ppid: u32,
    /// `cutime + cstime`, ticks.
    children_ticks: u64,
}

/// A process's `stat`: `pid (comm) state ppid … cutime cstime …` (fields 16 and 17), where
/// comm may hold spaces and parentheses, so the fields after it are found from its last `)`.
fn parse_stat(stat: &str) -> Option<Stat> {
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    let name = stat.get(open + 1..close)?.to_string();
    let f: Vec<&str> = stat[close + 1..].split_ascii_whitespace().collect();
    // After comm, the 0-based field i is the stat's field i + 3.
    let number = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok());
    Some(Stat {
        name,
        ppid: u32::try_from(number(1)?).ok()?,
        children_ticks: number(13)? + number(14)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A `/proc`-like tree in a fresh directory.
    struct Tree(PathBuf);

    impl Tree {
        fn new(name: &str) -> Tree {
            let dir =
                std::env::temp_dir().join(format!("host-tasks-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Tree(dir)
        }

        fn process(&self, pid: u32, comm: &str, ppid: u32) {
            self.reaper(pid, comm, ppid, 0, 0);
        }

        /// A process whose reaped children have had `cutime` and `cstime` ticks.
        fn reaper(&self, pid: u32, comm: &str, ppid: u32, cutime: u64, cstime: u64) {
            let dir = self.0.join(pid.to_string());
            std::fs::create_dir_all(dir.join("task")).unwrap();
            let stat = format!(
                "{pid} ({comm}) S {ppid} 1 1 0 -1 4194560 1 2 3 4 5 6 {cutime} {cstime} 20 0\n"
            );
            std::fs::write(dir.join("stat"), stat).unwrap();
        }

        fn thread(&self, pid: u32, tid: u32, comm: &str, run_ns: u64, runs: u64) {
            let dir = self.0.join(format!("{pid}/task/{tid}"));
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("comm"), format!("{comm}\n")).unwrap();
            std::fs::write(dir.join("schedstat"), format!("{run_ns} 777 {runs}\n")).unwrap();
        }
    }

    impl Drop for Tree {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn counts_the_threads_outside_the_tree_between_the_looks() {
        let t = Tree::new("between");
        t.process(2, "kthreadd", 0);
        t.process(344, "kdamond.0", 2);
        t.thread(344, 344, "kdamond.0", 5_000_000, 10);
        t.process(100, "padstream", 1);
        t.thread(100, 100, "padstream", 1_000_000, 5);
        // A node: the launcher's child, with a thread of its own.
        t.process(101, "padstream-ekf", 100);
        t.thread(101, 101, "padstream-ekf", 0, 1);
        t.reaper(50, "bash", 1, 100, 20);
        t.thread(50, 50, "bash", 9_000_000, 3);
        t.process(60, "gone", 1);
        t.thread(60, 60, "gone", 1_000, 1);
        let before = Snapshot::take_in(&t.0);
        t.thread(344, 344, "kdamond.0", 5_000_000 + 720_000_000, 10 + 780);
        t.thread(100, 100, "padstream", 9_000_000_000, 50_000);
        t.thread(101, 101, "padstream-ekf", 5_000_000_000, 9_000);
        t.thread(101, 102, "definitive-smoo", 3_000_000_000, 400);
        // A grandchild of the launcher, started since, of a node's shell.
        t.process(103, "python3", 101);
        t.thread(103, 103, "python3", 2_000_000_000, 700);
        // Ran nothing since the first look, but reaped 3.3 s of its commands; the launcher
        // reaped its nodes (its tree is left out).
        t.thread(50, 50, "bash", 9_000_000, 3);
        t.reaper(50, "bash", 1, 400, 50);
        t.reaper(100, "padstream", 1, 900, 90);
        // Ended: gone with its account.
        std::fs::remove_dir_all(t.0.join("60")).unwrap();
        // New since.
        t.process(70, "cat", 50);
        t.thread(70, 70, "cat", 1_500_000, 2);
        let after = Snapshot::take_in(&t.0);

        let o = other_tasks(&before, &after, 100, 5);
        assert_eq!(o.excluded_root, 100);
        assert_eq!(o.threads, 2, "{o:?}");
        assert_eq!(o.top.len(), 2);
        let k = &o.top[0];
        assert_eq!(
            (k.pid, k.tid, k.name.as_str(), k.runs),
            (344, 344, "kdamond.0", 780)
        );
        // Exact in binary: 720 ms and 720 000 µs / 780 runs from integer ns.
        assert_eq!(k.cpu_ms, 720.0);
        assert_eq!(k.mean_run_us, 720_000.0 / 780.0);
        assert_eq!(
            (o.top[1].name.as_str(), o.top[1].cpu_ms, o.top[1].runs),
            ("cat", 1.5, 2)
        );
        assert!((o.cpu_s - 0.7215).abs() < 1e-12, "{}", o.cpu_s);
        let bash = ReapedShare {
            pid: 50,
            name: "bash".into(),
            cpu_ms: 3300.0,
        };
        assert_eq!(o.reapers, vec![bash]);
        // 3300 ms × 1e-3: within an ulp of 3.3 s.
        assert!((o.reaped_s - 3.3).abs() < 1e-12, "{}", o.reaped_s);
        // Only the most.
        let one = other_tasks(&before, &after, 100, 1);
        assert_eq!((one.threads, one.top.len()), (2, 1));
        assert_eq!(one.top[0].name, "kdamond.0");
    }

    #[test]
    fn a_reused_thread_id_counts_whole() {
        let t = Tree::new("reused");
        t.reaper(40, "old", 1, 700, 0);
        t.thread(40, 40, "old", 8_000_000, 80);
        let before = Snapshot::take_in(&t.0);
        std::fs::remove_dir_all(t.0.join("40")).unwrap();
        // The same id, another process's thread, with less run time than the old one had.
        t.process(41, "new", 1);
        t.thread(41, 40, "new", 2_000_000, 4);
        // The same process id, another process, whose children took less than the old one's.
        t.reaper(40, "newer", 1, 3, 2);
        let after = Snapshot::take_in(&t.0);
        let o = other_tasks(&before, &after, 100, 5);
        assert_eq!(o.reapers.len(), 1, "{o:?}");
        assert_eq!(
            (o.reapers[0].name.as_str(), o.reapers[0].cpu_ms),
            ("newer", 50.0)
        );
        assert_eq!(o.top.len(), 1);
        assert_eq!(
            (o.top[0].name.as_str(), o.top[0].cpu_ms, o.top[0].runs),
            ("new", 2.0, 4)
        );
    }

    #[test]
    fn files_not_as_the_kernel_writes_them_are_left_out() {
        let t = Tree::new("bad");
        t.process(30, "ok", 1);
        t.thread(30, 30, "ok", 1_000_000, 1);
        t.process(31, "bad", 1);
        t.thread(31, 31, "bad", 1, 1);
        std::fs::write(t.0.join("31/task/31/schedstat"), "12 x\n").unwrap();
        t.process(32, "nocomm", 1);
        t.thread(32, 32, "nocomm", 1, 1);
        std::fs::remove_file(t.0.join("32/task/32/comm")).unwrap();
        std::fs::create_dir_all(t.0.join("self/task")).unwrap();
        let s = Snapshot::take_in(&t.0);
        assert_eq!(s.threads.len(), 1, "{s:?}");
        assert!(s.threads.contains_key(&30));
        assert!(Snapshot::take_in(&t.0.join("absent")).threads.is_empty());
    }

    #[test]
    fn stat_of_a_name_with_parentheses_and_spaces() {
        let line = "7 (a) b (c)) S 42 7 7 0 -1 4194560 1 2 3 4 5 6 70 8 20 0";
        let want = Stat {
            name: "a) b (c)".into(),
            ppid: 42,
            children_ticks: 78,
        };
        assert_eq!(parse_stat(line), Some(want));
        assert_eq!(parse_stat("7 (x) S 42 7 7 0"), None);
        assert_eq!(parse_schedstat("1 2 3\n"), Some((1, 3)));
        assert_eq!(parse_schedstat("1 2"), None);
    }

    #[test]
    fn this_process_is_in_a_look_of_proc() {
        let Some(s) = Snapshot::take() else {
            panic!("/proc/<pid>/task/<tid>/schedstat: this kernel keeps no scheduler accounts");
        };
        let me = std::process::id();
        let a = &s.threads[&me];
        assert_eq!(a.pid, me);
        assert!(a.run_ns > 0 && a.runs > 0, "{a:?}");
        assert!(s.descends(&s, me, me));
    }
}
