//! The layout of src/ stays honest: the library's modules import each other in layers, never
//! in a circle, and the top of src/ stays small enough to read (issue "Layout").
//!
//! The import graph is read from the sources themselves: every `crate::a::b` path and every
//! `super::x` outside `#[cfg(test)]` and comments is an edge from the file to the deepest module
//! it names. A circle between two files, or between two top-level modules (folders), fails.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

/// Most modules allowed at the top of src/ (the layout issue's bound).
const MAX_TOP_LEVEL: usize = 16;

/// Module path (`nodes::filter_node`) → source text, for every file of the library.
fn modules(root: &Path) -> BTreeMap<String, String> {
    fn walk(dir: &Path, root: &Path, out: &mut BTreeMap<String, String>) {
        let mut entries: Vec<_> = fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("directory entry").path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                if p.file_name().is_some_and(|n| n != "bin") {
                    walk(&p, root, out);
                }
                continue;
            }
            if p.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = p.strip_prefix(root).expect("under src").with_extension("");
            let mut parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if parts.last().is_some_and(|l| l == "mod") {
                parts.pop();
            }
            if parts == ["lib"] {
                continue;
            }
            let text = fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            out.insert(parts.join("::"), text);
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

/// The code of a file without its test module and its comments.
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The module paths a file names after `prefix` (`crate::` or `super::`).
fn paths_after<'a>(code: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find(prefix) {
        let tail = &rest[i + prefix.len()..];
        let end = tail
            .find(|c: char| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == ':'))
            .unwrap_or(tail.len());
        out.push(tail[..end].trim_end_matches(':'));
        rest = &tail[end..];
    }
    out
}

/// The deepest known module a path names.
fn resolve(path: &str, known: &BTreeSet<String>) -> Option<String> {
    let segs: Vec<&str> = path.split("::").collect();
    (1..=segs.len())
        .rev()
        .map(|n| segs[..n].join("::"))
        .find(|c| known.contains(c))
}

fn graph(mods: &BTreeMap<String, String>) -> BTreeMap<String, BTreeSet<String>> {
    let known: BTreeSet<String> = mods.keys().cloned().collect();
    let mut edges = BTreeMap::new();
    for (m, text) in mods {
        let code = code(text);
        let mut to = BTreeSet::new();
        for p in paths_after(&code, "crate::") {
            to.extend(resolve(p, &known));
        }
        if let Some((parent, _)) = m.rsplit_once("::") {
            for p in paths_after(&code, "super::") {
                to.extend(resolve(&format!("{parent}::{p}"), &known));
            }
        }
        // A file naming its own ancestors (`crate::sim` from `sim::gyro`) is not an import.
        to.retain(|t| t != m && !m.starts_with(&format!("{t}::")));
        edges.insert(m.clone(), to);
    }
    edges
}

/// Whether `to` is reachable from `from`.
fn reaches(edges: &BTreeMap<String, BTreeSet<String>>, from: &str, to: &str) -> bool {
    let mut seen = BTreeSet::new();
    let mut stack = vec![from.to_string()];
    while let Some(v) = stack.pop() {
        if v == to {
            return true;
        }
        if seen.insert(v.clone()) {
            stack.extend(edges.get(&v).into_iter().flatten().cloned());
        }
    }
    false
}

#[test]
fn no_module_imports_in_a_circle() {
    let mods = modules(Path::new("src"));
    assert!(mods.len() > 40, "read only {} modules of src/", mods.len());
    let edges = graph(&mods);
    // The reader must see real imports, or the test proves nothing.
    assert!(edges["nodes::one_process"].contains("nodes::filter_node"));
    assert!(edges["formats::csv"].contains("formats::record_errors"));
    let mut circles = Vec::new();
    for (m, to) in &edges {
        for t in to {
            if m < t && reaches(&edges, t, m) {
                circles.push(format!("{m} ↔ {t}"));
            }
        }
    }
    assert!(
        circles.is_empty(),
        "modules importing in a circle: {circles:?}"
    );
}

#[test]
fn top_level_modules_form_layers() {
    let mods = modules(Path::new("src"));
    let edges = graph(&mods);
    let top = |m: &str| m.split("::").next().unwrap_or(m).to_string();
    let mut folders: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (m, to) in &edges {
        let entry = folders.entry(top(m)).or_default();
        entry.extend(to.iter().map(|t| top(t)).filter(|t| *t != top(m)));
    }
    assert!(
        folders.len() <= MAX_TOP_LEVEL,
        "{} modules at the top of src/ (at most {MAX_TOP_LEVEL}): {:?}",
        folders.len(),
        folders.keys().collect::<Vec<_>>()
    );
    let mut circles = Vec::new();
    for a in folders.keys() {
        for b in folders.keys() {
            if a < b && reaches(&folders, a, b) && reaches(&folders, b, a) {
                circles.push(format!("{a} ↔ {b}"));
            }
        }
    }
    assert!(
        circles.is_empty(),
        "top-level modules importing in a circle: {circles:?}"
    );
    // The bottom layers import nothing above them.
    for low in ["units", "time", "attitude"] {
        for high in ["nodes", "formats", "offline", "launch"] {
            assert!(!reaches(&folders, low, high), "{low} reaches {high}");
        }
    }
}
