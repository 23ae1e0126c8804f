//! The invariants a soak checks on its run: every one a [`Invariant`] with pass/fail, a line
//! saying why, and its figures for `soak.json`.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::soak::{PlannedFault, PlannedGap};

/// One checked invariant.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Invariant {
    /// Its name (`rows_per_epoch`, `no_drops`, …).
    pub name: &'static str,
    /// Whether it holds.
    pub pass: bool,
    /// Why, in words.
    pub detail: String,
    /// Its figures.
    pub figures: Value,
}

impl Invariant {
    fn new(name: &'static str, pass: bool, detail: String, figures: Value) -> Invariant {
        Invariant {
            name,
            pass,
            detail,
            figures,
        }
    }
}

/// One wall-second reading of one node, with where the pipeline was.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResourceSample {
    /// Wall seconds since the soak's launch.
    pub wall_s: f64,
    /// Mission time the pipeline (the product's input) had reached, s.
    pub mission_s: f64,
    /// The launcher's attempt (from 1; a recovered fault starts the next).
    pub attempt: u32,
    /// The node.
    pub node: String,
    /// Resident set size, bytes.
    pub rss_bytes: u64,
    /// Peak resident set size of the process so far, bytes.
    pub peak_rss_bytes: u64,
    /// CPU time of the process so far, s.
    pub cpu_s: f64,
}

/// Largest growth of a node's resident set once its buffers are full (the soak issue's bound).
pub const MAX_RSS_GROWTH: f64 = 0.10;

/// The rows of a product CSV are the gyro epochs `first + k period_ns` up to the last one
/// before `end_ns`, each exactly once and in order, from the filter's first star fix `first`
/// (there is no attitude before it), which must come by `first_fix_by_ns`. Returns the
/// invariant and the time of the first row.
pub fn rows_per_epoch(
    file: &Path,
    first_fix_by_ns: i64,
    period_ns: i64,
    end_ns: i64,
) -> (Invariant, Option<i64>) {
    let name = "rows_per_epoch";
    let shown = file.display().to_string();
    let reader = match std::fs::File::open(file) {
        Ok(f) => BufReader::new(f),
        Err(e) => {
            let inv = Invariant::new(name, false, format!("{shown}: {e}"), json!({"file": shown}));
            return (inv, None);
        }
    };
    let mut rows = 0u64;
    let mut header = false;
    let mut first: Option<i64> = None;
    let mut problem: Option<String> = None;
    for (i, line) in reader.lines().enumerate() {
        let Ok(line) = line else {
            problem = Some(format!("{shown}:{}: not text", i + 1));
            break;
        };
        if line.starts_with('#') {
            continue;
        }
        if !header {
            header = true;
            continue;
        }
        let field = line.split(',').next().unwrap_or("");
        let time = field.parse::<i64>().ok();
        let start = *first.get_or_insert(time.unwrap_or(i64::MIN));
        let want = start + rows as i64 * period_ns;
        if time != Some(want) || start.rem_euclid(period_ns.max(1)) != 0 {
            problem = Some(format!(
                "{shown}:{}: time_ns {field} where the epoch {want} was due",
                i + 1
            ));
            break;
        }
        rows += 1;
    }
    let start = first.unwrap_or(end_ns);
    let due = ((end_ns - start).max(0) as u64).div_ceil(period_ns.max(1) as u64);
    let before = (start / period_ns.max(1)).max(0) as u64;
    let problem = problem.or_else(|| {
        if first.is_none() {
            Some(format!("{shown}: no rows"))
        } else if start > first_fix_by_ns {
            Some(format!(
                "{shown}: the first row is at {start} ns, after the first star fix was due ({first_fix_by_ns} ns)"
            ))
        } else if rows != due {
            Some(format!(
                "{shown}: {rows} rows for the {due} gyro epochs from the first fix"
            ))
        } else {
            None
        }
    });
    let detail = problem.clone().unwrap_or_else(|| {
        format!(
            "{shown}: {rows} rows, one per gyro epoch from the first star fix at {:.1} s \
             ({before} epochs before it have no attitude)",
            start as f64 * 1e-9
        )
    });
    let inv = Invariant::new(
        name,
        problem.is_none(),
        detail,
        json!({"file": shown, "rows": rows, "epochs_from_first_fix": due,
               "first_row_ns": first, "epochs_before_first_fix": before}),
    );
    (inv, first)
}

/// No node of the final attempt dropped or rejected a message, and the run completed.
pub fn no_drops(summary: &Value) -> Invariant {
    let mut dropped = 0;
    let mut rejected = 0;
    let mut by_node = serde_json::Map::new();
    if let Some(nodes) = summary["nodes"].as_object() {
        for (name, c) in nodes {
            let (d, r) = (
                c["dropped"].as_u64().unwrap_or(0),
                c["rejected"].as_u64().unwrap_or(0),
            );
            dropped += d;
            rejected += r;
            by_node.insert(name.clone(), json!({"dropped": d, "rejected": r}));
        }
    }
    let complete = summary["complete"].as_bool() == Some(true);
    let pass = complete && dropped == 0 && rejected == 0 && !by_node.is_empty();
    let detail = if !complete {
        "the run's summary does not say it completed".to_string()
    } else if by_node.is_empty() {
        "the run's summary has no node counters".to_string()
    } else {
        format!("{dropped} message(s) dropped, {rejected} rejected")
    };
    Invariant::new(
        "no_drops",
        pass,
        detail,
        json!({"dropped": dropped, "rejected": rejected, "nodes": by_node}),
    )
}

/// What became of one detected gap; `first_row_s` is the product's first row (the filter's
/// first star fix): a gap that ends by then has no rows to splice or degrade.
fn outcome(gap: &Value, first_row_s: f64) -> Result<String, String> {
    let spliced = gap["spliced_rows"].as_u64().unwrap_or(0);
    let degraded = gap["degraded_rows"].as_u64().unwrap_or(0);
    let before_fix = gap["end_s"].as_f64().is_some_and(|e| e <= first_row_s);
    match gap["failure"].as_str() {
        None if spliced > 0 && degraded == 0 => Ok("spliced".into()),
        Some(why) if !why.is_empty() && degraded > 0 => Ok(format!("degraded: {why}")),
        Some(_) if before_fix && spliced == 0 && degraded == 0 => {
            Ok("before the first star fix: the filter has no attitude to splice".into())
        }
        _ => Err(format!(
            "gap {} ({}–{} s): {spliced} rows spliced, {degraded} degraded, failure {}",
            gap["id"], gap["start_s"], gap["end_s"], gap["failure"]
        )),
    }
}

/// Every planned gap lies inside a gap the pipeline detected, and every detected gap was
/// spliced or degraded with its reason (a gap before the filter's first star fix, at
/// `first_row_s`, has nothing to do either). A planned gap reaching past the last gyro epoch
/// `last_epoch_s` is looked for up to that epoch. Returns the invariant and each planned gap's
/// outcome.
pub fn gaps_handled(
    summary: &Value,
    planned: &[PlannedGap],
    first_row_s: f64,
    last_epoch_s: f64,
) -> (Invariant, Vec<Value>) {
    let detected: &[Value] = summary["gaps"].as_array().map_or(&[], Vec::as_slice);
    let mut problems = Vec::new();
    let outcome = |g: &Value| outcome(g, first_row_s);
    for g in detected {
        if let Err(e) = outcome(g) {
            problems.push(e);
        }
    }
    let mut outcomes = Vec::new();
    let mut covered = vec![false; detected.len()];
    for p in planned {
        let found = detected.iter().position(|g| {
            let (a, b) = (
                g["start_s"].as_f64().unwrap_or(f64::MAX),
                g["end_s"].as_f64().unwrap_or(f64::MIN),
            );
            // Stamps in the summary are decimal seconds of integer ns: 1 µs is exact enough.
            a <= f64::from(p.start_s) && f64::from(p.end_s).min(last_epoch_s) <= b + 1e-6
        });
        let result = match found {
            Some(k) => {
                covered[k] = true;
                outcome(&detected[k]).unwrap_or_else(|e| format!("unhandled: {e}"))
            }
            None => {
                problems.push(format!(
                    "the planned {:?} gap {}–{} s was not detected",
                    p.cause, p.start_s, p.end_s
                ));
                "not detected".into()
            }
        };
        outcomes.push(json!({
            "start_s": p.start_s, "end_s": p.end_s, "cause": p.cause, "role": p.role,
            "detected_gap": found.map(|k| &detected[k]["id"]), "outcome": result,
        }));
    }
    let spliced = outcomes
        .iter()
        .filter(|o| o["outcome"].as_str() == Some("spliced"))
        .count();
    let degraded = outcomes
        .iter()
        .filter(|o| {
            o["outcome"]
                .as_str()
                .is_some_and(|t| t.starts_with("degraded"))
        })
        .count();
    let unplanned = covered.iter().filter(|c| !**c).count();
    let detail = match problems.first() {
        Some(p) => format!("{} problem(s), the first: {p}", problems.len()),
        None => format!(
            "{} planned gaps in {} detected: {spliced} spliced, {degraded} degraded with their \
             reason, {} before the first star fix ({unplanned} detected gaps not planned)",
            planned.len(),
            detected.len(),
            planned.len() - spliced - degraded
        ),
    };
    let inv = Invariant::new(
        "gaps_spliced_or_degraded",
        problems.is_empty(),
        detail,
        json!({"planned": planned.len(), "detected": detected.len(), "spliced": spliced,
               "degraded": degraded,
               "unplanned_detected": unplanned, "problems": problems}),
    );
    (inv, outcomes)
}

/// Where two files first differ: `None` if they are identical.
fn first_difference(a: &Path, b: &Path) -> Result<Option<(u64, u64)>, String> {
    let open = |p: &Path| {
        std::fs::File::open(p)
            .map(BufReader::new)
            .map_err(|e| format!("{}: {e}", p.display()))
    };
    let (mut ra, mut rb) = (open(a)?, open(b)?);
    let (mut offset, mut line) = (0u64, 1u64);
    let (mut ba, mut bb) = (vec![0u8; 1 << 16], vec![0u8; 1 << 16]);
    loop {
        let na = ra
            .read(&mut ba)
            .map_err(|e| format!("{}: {e}", a.display()))?;
        let mut filled = 0;
        while filled < na {
            let n = rb
                .read(&mut bb[filled..na])
                .map_err(|e| format!("{}: {e}", b.display()))?;
            if n == 0 {
                break;
            }
            filled += n;
        }
        let same = ba[..filled]
            .iter()
            .zip(&bb[..filled])
            .position(|(x, y)| x != y);
        let upto = same.unwrap_or(filled);
        line += ba[..upto].iter().filter(|&&c| c == b'\n').count() as u64;
        offset += upto as u64;
        if same.is_some() || filled < na {
            return Ok(Some((offset, line)));
        }
        if na == 0 {
            let extra = rb
                .read(&mut bb[..1])
                .map_err(|e| format!("{}: {e}", b.display()))?;
            return Ok((extra > 0).then_some((offset, line)));
        }
    }
}

/// Each of `files` is byte for byte the same in `launched` and `offline`.
pub fn identical_to_offline(launched: &Path, offline: &Path, files: &[&str]) -> Invariant {
    let mut figures = serde_json::Map::new();
    let mut problems = Vec::new();
    for f in files {
        let (a, b) = (launched.join(f), offline.join(f));
        let v = match first_difference(&a, &b) {
            Ok(None) => {
                json!({"identical": true, "bytes": std::fs::metadata(&a).map_or(0, |m| m.len())})
            }
            Ok(Some((offset, line))) => {
                problems.push(format!("{f} differs from byte {offset} (line {line})"));
                json!({"identical": false, "first_difference_byte": offset, "line": line})
            }
            Err(e) => {
                problems.push(e.clone());
                json!({"identical": false, "error": e})
            }
        };
        figures.insert((*f).to_string(), v);
    }
    let detail = if problems.is_empty() {
        format!(
            "{} identical to `run --offline`'s, byte for byte",
            files.join(", ")
        )
    } else {
        problems.join("; ")
    };
    Invariant::new(
        "identical_to_offline",
        problems.is_empty(),
        detail,
        figures.into(),
    )
}

/// No node's resident set grows by more than [`MAX_RSS_GROWTH`] once its buffers are full: in
/// the final attempt (the one whose product is committed), between `warm_s` of mission time
/// (the buffers full) and `end_s` (before the drain at the end of the data), the baseline — the
/// least resident set over the last third of that span — is compared with the baseline over
/// the middle third. A splice's working set or the rows held over a long gap raise the resident
/// set for a while and give it back; a leak raises the baseline, through the middle and the
/// last third alike. The first third is left to the queues to reach their working capacity
/// (the largest hold so far: one long gap doubles a queue's capacity once). A node without a
/// sample in the last third has ended (a replay that sent everything: a dead node fails the
/// run) and is not judged; one with samples in the last third but none in the middle fails.
pub fn memory_bounded(
    samples: &[ResourceSample],
    attempt: u32,
    warm_s: f64,
    end_s: f64,
) -> Invariant {
    let mut nodes: Vec<&str> = samples.iter().map(|s| s.node.as_str()).collect();
    nodes.sort_unstable();
    nodes.dedup();
    let third = (end_s - warm_s) / 3.0;
    let mut figures = serde_json::Map::new();
    let mut problems = Vec::new();
    if third <= 0.0 {
        problems.push(format!(
            "the run is too short: its buffers are full at {warm_s:.0} s, its data end at {end_s:.0} s"
        ));
    }
    for node in nodes.iter().filter(|_| third > 0.0) {
        let of = |a: f64, b: f64| {
            samples
                .iter()
                .filter(|s| s.node == *node && s.attempt == attempt)
                .filter(move |s| s.mission_s >= a && s.mission_s < b)
        };
        let early = of(warm_s + third, end_s - third).map(|s| s.rss_bytes).min();
        let late = of(end_s - third, end_s).map(|s| s.rss_bytes).min();
        let peak = of(warm_s, end_s).map(|s| s.rss_bytes).max();
        let count = of(warm_s, end_s).count();
        if late.is_none() {
            let ended = samples
                .iter()
                .filter(|s| s.node == *node && s.attempt == attempt)
                .map(|s| s.mission_s)
                .fold(0.0, f64::max);
            figures.insert(
                (*node).into(),
                json!({"samples": count, "ended_at_s": ended, "middle_baseline_bytes": early}),
            );
            continue;
        }
        let (Some(early), Some(late)) = (early, late) else {
            problems.push(format!(
                "{node}: no sample in the middle third of {warm_s:.0}–{end_s:.0} s of mission time"
            ));
            figures.insert((*node).into(), json!({"samples": count}));
            continue;
        };
        let growth = late as f64 / early.max(1) as f64 - 1.0;
        if growth > MAX_RSS_GROWTH {
            problems.push(format!(
                "{node}: baseline {:.1} MB → {:.1} MB (+{:.1} %)",
                early as f64 / 1e6,
                late as f64 / 1e6,
                growth * 100.0
            ));
        }
        figures.insert(
            (*node).into(),
            json!({"samples": count, "middle_baseline_bytes": early, "late_baseline_bytes": late,
                   "peak_bytes": peak, "growth": growth}),
        );
    }
    let detail = if problems.is_empty() {
        format!(
            "every running node's baseline within +{:.0} % over {warm_s:.0}–{end_s:.0} s of mission time",
            MAX_RSS_GROWTH * 100.0
        )
    } else {
        problems.join("; ")
    };
    Invariant::new(
        "memory_bounded",
        problems.is_empty(),
        detail,
        figures.into(),
    )
}

/// Nothing of any attempt's shared memory is left.
pub fn no_shared_memory_left(left: &[PathBuf]) -> Invariant {
    let shown: Vec<String> = left.iter().map(|p| p.display().to_string()).collect();
    let detail = match shown.first() {
        None => "no shared-memory object or iceoryx2 file of the run is left".into(),
        Some(f) => format!("{} left, e.g. {f}", shown.len()),
    };
    Invariant::new(
        "no_shared_memory_left",
        shown.is_empty(),
        detail,
        json!({"left": shown}),
    )
}

/// One fault as injected: when, and the launcher's recovery of it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct InjectedFault {
    /// The plan's fault.
    pub planned: PlannedFault,
    /// The node it was sent to: the planned one, or, if that one had finished its work (a
    /// replay that sent everything), the next pipeline node still running.
    pub node: String,
    /// Whether the signal was sent (the node was running).
    pub injected: bool,
    /// Mission time the pipeline had reached when it was sent, s.
    pub mission_s: f64,
    /// Wall seconds since the soak's launch.
    pub wall_s: f64,
    /// The attempt it hit.
    pub attempt: u32,
}

/// Every planned fault was injected and recovered, each by exactly one restart of the node it
/// hit after which the pipeline got back to where it was, and no restart happened that no fault
/// caused.
pub fn faults_recovered(faults: &[InjectedFault], summary: &Value) -> (Invariant, Vec<Value>) {
    let restarts: &[Value] = summary["supervision"]["restarts"]
        .as_array()
        .map_or(&[], Vec::as_slice);
    let mut problems = Vec::new();
    let mut out = Vec::new();
    for f in faults.iter().filter(|f| !f.injected) {
        problems.push(format!(
            "{:?} of {} at {:.0} s was not injected (the node was not running)",
            f.planned.kind, f.node, f.planned.at_s
        ));
    }
    let injected: Vec<&InjectedFault> = faults.iter().filter(|f| f.injected).collect();
    for (k, f) in injected.iter().enumerate() {
        let r = restarts.get(k);
        // Answered by a restart of the node it hit, and the pipeline got back where it was.
        let node_ok = r.is_some_and(|r| {
            r["node"].as_str() == Some(f.node.as_str()) && r["recovered_after_s"].is_f64()
        });
        if !node_ok {
            problems.push(format!(
                "fault {k} ({:?} of {}) was followed by restart {}",
                f.planned.kind,
                f.node,
                r.map_or("none".to_string(), |r| format!(
                    "of {} ({})",
                    r["node"], r["cause"]
                ))
            ));
        }
        out.push(json!({
            "node": f.node, "planned_node": f.planned.node, "kind": f.planned.kind,
            "planned_s": f.planned.at_s,
            "mission_s": f.mission_s, "wall_s": f.wall_s, "attempt": f.attempt,
            "cause": r.map(|r| &r["cause"]), "recovered_after_s": r.map(|r| &r["recovered_after_s"]),
            "recovered": node_ok,
        }));
    }
    if restarts.len() > injected.len() {
        problems.push(format!(
            "{} restart(s) no fault caused, the first: {}",
            restarts.len() - injected.len(),
            restarts[injected.len()]["cause"]
        ));
    }
    let detail = match problems.first() {
        None => format!(
            "{} fault(s) injected, each recovered by one restart",
            injected.len()
        ),
        Some(p) => format!("{} problem(s), the first: {p}", problems.len()),
    };
    let inv = Invariant::new(
        "faults_recovered",
        problems.is_empty(),
        detail,
        json!({"planned": faults.len(), "injected": injected.len(), "restarts": restarts.len(),
               "problems": problems}),
    );
    (inv, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::soak::{FaultKind, GapRole};
    use crate::scenario::StarlessCause;

    fn csv(dir: &Path, name: &str, times: &[i64]) -> PathBuf {
        let mut t = "# padstream-attitude/1\ntime_ns,q_x\n".to_string();
        for x in times {
            t += &format!("{x},0.5\n");
        }
        let p = dir.join(name);
        std::fs::write(&p, t).expect("write");
        p
    }

    #[test]
    fn rows_must_be_every_epoch_once_in_order() {
        let d = tempfile::tempdir().expect("tempdir");
        let good = csv(d.path(), "a.csv", &[0, 100, 200]);
        assert!(rows_per_epoch(&good, 0, 100, 300).0.pass);
        assert!(!rows_per_epoch(&good, 0, 100, 400).0.pass);
        let dup = csv(d.path(), "b.csv", &[0, 100, 100, 200]);
        let inv = rows_per_epoch(&dup, 0, 100, 400).0;
        assert!(
            !inv.pass
                && inv
                    .detail
                    .ends_with("b.csv:5: time_ns 100 where the epoch 200 was due"),
            "{}",
            inv.detail
        );
        let missing = csv(d.path(), "c.csv", &[0, 200]);
        assert!(!rows_per_epoch(&missing, 0, 100, 300).0.pass);
        assert!(!rows_per_epoch(&d.path().join("none.csv"), 0, 100, 0).0.pass);
        // From the first fix at 300 (due by 500): three epochs before it have no attitude.
        let late = csv(d.path(), "d.csv", &[300, 400]);
        let (inv, first) = rows_per_epoch(&late, 500, 100, 500);
        assert!(inv.pass, "{}", inv.detail);
        assert_eq!(
            (first, inv.figures["epochs_before_first_fix"].as_u64()),
            (Some(300), Some(3))
        );
        assert!(!rows_per_epoch(&late, 200, 100, 500).0.pass);
    }

    #[test]
    fn identical_files_pass_and_the_first_difference_is_named() {
        let d = tempfile::tempdir().expect("tempdir");
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        std::fs::create_dir_all(&a).expect("dir");
        std::fs::create_dir_all(&b).expect("dir");
        let long: String = (0..20_000).map(|k| format!("{k}\n")).collect();
        std::fs::write(a.join("x"), &long).expect("write");
        std::fs::write(b.join("x"), &long).expect("write");
        assert!(identical_to_offline(&a, &b, &["x"]).pass);
        let mut other = long.clone().into_bytes();
        other[70_000] = b'#';
        std::fs::write(b.join("x"), &other).expect("write");
        let inv = identical_to_offline(&a, &b, &["x"]);
        assert!(!inv.pass);
        assert_eq!(inv.figures["x"]["first_difference_byte"], 70_000);
        let line = long.as_bytes()[..70_000]
            .iter()
            .filter(|&&c| c == b'\n')
            .count()
            + 1;
        assert_eq!(inv.figures["x"]["line"], line as u64);
        // One file a prefix of the other.
        std::fs::write(b.join("x"), &long[..1000]).expect("write");
        assert!(!identical_to_offline(&a, &b, &["x"]).pass);
        std::fs::write(b.join("x"), long.clone() + "1\n").expect("write");
        assert!(!identical_to_offline(&a, &b, &["x"]).pass);
    }

    fn sample(node: &str, attempt: u32, mission_s: f64, mb: u64) -> ResourceSample {
        ResourceSample {
            wall_s: mission_s / 1000.0,
            mission_s,
            attempt,
            node: node.into(),
            rss_bytes: mb * 1_000_000,
            peak_rss_bytes: mb * 1_000_000,
            cpu_s: 0.0,
        }
    }

    /// The baseline counts from the warm point in the final attempt only, before the end of
    /// the data: a transient peak is not growth, a raised baseline is; too few samples fail.
    #[test]
    fn memory_growth_is_judged_on_the_baseline_after_warm_up() {
        // Warm from 4000 s, data end at 10 000 s: thirds 6000–8000 and 8000–10 000 judged.
        let mut s = vec![
            sample("batch", 1, 9000.0, 90), // an earlier attempt: not judged
            sample("batch", 2, 1000.0, 10), // filling its buffers
            sample("batch", 2, 4500.0, 30), // reaching its working capacity
            sample("batch", 2, 6500.0, 50),
            sample("batch", 2, 7000.0, 80), // a long gap's hold, given back
            sample("batch", 2, 8500.0, 54),
            sample("batch", 2, 9500.0, 60),
            sample("batch", 2, 10_000.0, 90), // the drain after the end of data
        ];
        let inv = memory_bounded(&s, 2, 4000.0, 10_000.0);
        assert!(inv.pass, "{}", inv.detail);
        assert!((inv.figures["batch"]["growth"].as_f64().unwrap() - 0.08).abs() < 1e-12);
        assert_eq!(inv.figures["batch"]["peak_bytes"], 80_000_000);
        s.retain(|x| x.mission_s != 8500.0);
        s.push(sample("batch", 2, 8500.0, 56));
        let inv = memory_bounded(&s, 2, 4000.0, 10_000.0);
        assert!(
            !inv.pass && inv.detail.contains("+12.0 %"),
            "{}",
            inv.detail
        );
        let inv = memory_bounded(&[sample("ekf", 1, 9000.0, 10)], 1, 4000.0, 10_000.0);
        assert!(
            !inv.pass && inv.detail.starts_with("ekf: no sample in the middle third"),
            "{}",
            inv.detail
        );
        assert!(!memory_bounded(&s, 2, 10_000.0, 9000.0).pass);
        // A replay that ended before the last third is not judged.
        s.push(sample("star-replay", 2, 3000.0, 20));
        let inv = memory_bounded(&s, 2, 4000.0, 10_000.0);
        assert_eq!(inv.figures["star-replay"]["ended_at_s"], 3000.0);
    }

    fn gap(id: u64, a: f64, b: f64, spliced: u64, degraded: u64, failure: Option<&str>) -> Value {
        json!({"id": id, "start_s": a, "end_s": b, "spliced_rows": spliced,
               "degraded_rows": degraded, "failure": failure})
    }

    #[test]
    fn planned_gaps_must_be_detected_and_handled() {
        let planned = [
            PlannedGap {
                start_s: 100,
                end_s: 200,
                cause: StarlessCause::Sun,
                role: GapRole::Random,
            },
            PlannedGap {
                start_s: 500,
                end_s: 900,
                cause: StarlessCause::Dropout,
                role: GapRole::Long,
            },
        ];
        let summary = json!({"gaps": [gap(0, 99.0, 200.0, 1010, 0, None),
                                      gap(1, 499.0, 900.0, 0, 4010, Some("longer than the batch buffer"))]});
        let (inv, out) = gaps_handled(&summary, &planned, 0.0, 1000.0);
        assert!(inv.pass, "{}", inv.detail);
        assert_eq!(out[1]["outcome"], "degraded: longer than the batch buffer");
        // A gap before the first fix has no rows, and says why the splice did not run.
        let summary = json!({"gaps": [gap(0, 99.0, 200.0, 0, 0, Some("inconsistent")),
                                      gap(1, 499.0, 900.0, 0, 4010, Some("longer than the batch buffer"))]});
        assert!(gaps_handled(&summary, &planned, 200.0, 1000.0).0.pass);
        assert!(!gaps_handled(&summary, &planned, 150.0, 1000.0).0.pass);
        // Degraded without a reason, and a planned gap not found.
        let summary = json!({"gaps": [gap(0, 99.0, 200.0, 0, 1010, None)]});
        let (inv, out) = gaps_handled(&summary, &planned, 0.0, 1000.0);
        assert!(!inv.pass);
        assert_eq!(inv.figures["problems"].as_array().map(Vec::len), Some(2));
        assert_eq!(out[1]["outcome"], "not detected");
    }

    #[test]
    fn every_fault_needs_its_restart_and_no_restart_is_spurious() {
        let f = |node: &str| InjectedFault {
            planned: PlannedFault {
                at_s: 10.0,
                node: "star-replay".into(),
                kind: FaultKind::Kill,
            },
            node: node.into(),
            injected: true,
            mission_s: 10.0,
            wall_s: 1.0,
            attempt: 1,
        };
        let restart = |node: &str| json!({"node": node, "cause": "x", "recovered_after_s": 1.0});
        let s = json!({"supervision": {"restarts": [restart("ekf"), restart("batch")]}});
        assert!(faults_recovered(&[f("ekf"), f("batch")], &s).0.pass);
        assert!(!faults_recovered(&[f("ekf"), f("product")], &s).0.pass);
        assert!(!faults_recovered(&[f("ekf")], &s).0.pass);
        let unrecovered = json!({"supervision": {"restarts": [restart("ekf"),
            {"node": "batch", "cause": "x", "recovered_after_s": null}]}});
        assert!(
            !faults_recovered(&[f("ekf"), f("batch")], &unrecovered)
                .0
                .pass
        );
        let mut missed = f("batch");
        missed.injected = false;
        assert!(!faults_recovered(&[f("ekf"), missed], &s).0.pass);
    }

    #[test]
    fn drops_and_an_incomplete_run_fail() {
        let ok = json!({"complete": true, "nodes": {"ekf": {"dropped": 0, "rejected": 0}}});
        assert!(no_drops(&ok).pass);
        let drop = json!({"complete": true, "nodes": {"ekf": {"dropped": 2, "rejected": 0}}});
        assert!(!no_drops(&drop).pass);
        assert!(!no_drops(&json!({"complete": false, "nodes": {}})).pass);
        assert!(no_shared_memory_left(&[]).pass);
        assert!(!no_shared_memory_left(&[PathBuf::from("/dev/shm/ps_x")]).pass);
    }
}
