//! A launcher that dies takes its run along: its nodes stop by themselves, and the shared
//! memory it had no chance to remove goes with the next launch or `padstream clean`.
//!
//! A test binary of its own: every launch sweeps the memory of runs whose launcher is gone,
//! so a launch by a test running beside this one could remove the memory this test must see
//! left behind first.

mod common;

use common::{launch_default_paced, nodes_left_after_5_s, ok, padstream, shm_of, wait_for_rows};

/// The launcher SIGKILLed mid-stream: its nodes follow it within 5 s (the parent-death
/// signal), and the shared memory it had no chance to remove is removed by `padstream clean`.
#[test]
fn a_killed_launcher_takes_its_nodes_along_and_clean_removes_its_memory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("orphaned");
    let mut launcher = launch_default_paced(&dir, &[]);
    let pid = launcher.id();
    wait_for_rows(&dir.join("quicklook.csv.partial"), 200);
    launcher.kill().unwrap();
    launcher.wait().unwrap();
    assert_eq!(
        nodes_left_after_5_s(pid),
        0,
        "nodes of the killed launcher still run after 5 s"
    );
    // The test means something only if the dead run did leave memory behind.
    assert!(
        !shm_of(pid).is_empty(),
        "the killed run left no shared memory to clean"
    );
    let text = ok(padstream(&["clean"]));
    assert!(text.contains("whose launcher is gone"), "{text}");
    let left = shm_of(pid);
    assert!(left.is_empty(), "left after `padstream clean`: {left:?}");
}

/// The launcher killed while its nodes still wait for their peers (the worst moment for a
/// node that handles SIGTERM itself: the product, which used to wait out its whole peer
/// timeout): every node is gone within 5 s all the same.
#[test]
fn a_launcher_killed_while_its_nodes_start_takes_them_along() {
    let dir = tempfile::tempdir().unwrap();
    let mut launcher = launch_default_paced(&dir.path().join("out"), &[]);
    let pid = launcher.id();
    // As soon as the product node runs, before the pipeline is connected.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !common::process_running(&format!(
        "padstream-product --launch launch/default.toml --prefix r{pid}x"
    )) {
        assert!(
            std::time::Instant::now() < deadline,
            "no product node after 10 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    launcher.kill().unwrap();
    launcher.wait().unwrap();
    assert_eq!(
        nodes_left_after_5_s(pid),
        0,
        "nodes of the launcher killed at their start still run after 5 s"
    );
    ok(padstream(&["clean"]));
}
