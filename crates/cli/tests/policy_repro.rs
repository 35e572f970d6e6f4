//! The shipped policy's training command (`data/models/default/POLICY.md`) with this code: its first iteration
//! equals the first row of `policy_curve_sealed.csv`, the curve of the from-scratch run of that command behind
//! POLICY.md's reproduction table, in every column but the two timings. Training is deterministic across machines
//! (POLICY.md), so a change that moves the run's first iteration (the rewards, the rooms, the environment, PPO)
//! fails here and says the reproduction table is out of date.

mod common;
use common::{aha, p, text};

/// The rows of a curve file as (header, values) pairs, by iteration.
fn rows(csv: &str) -> Vec<Vec<(String, String)>> {
    let mut lines = csv.lines();
    let header: Vec<String> = lines.next().unwrap_or("").split(',').map(str::to_string).collect();
    lines.map(|l| header.iter().cloned().zip(l.split(',').map(str::to_string)).collect()).collect()
}

#[test]
fn the_shipped_training_commands_first_iteration_is_its_recorded_curves() {
    let recorded = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/models/default/policy_curve_sealed.csv");
    let recorded = rows(&std::fs::read_to_string(recorded).unwrap());
    assert_eq!(recorded.len(), 800, "the recorded run has 800 iterations");
    let dir = aha_testkit::scratch_dir("cli-policy-repro");
    let out = dir.join("run");
    let args = ["train-policy", "--out", p(&out), "--iterations", "800", "--rooms", "24", "--snapshot-every", "100", "--stop-after", "1"];
    let o = aha(&args);
    assert!(o.status.success(), "{}", text(&o));
    let ran = rows(&std::fs::read_to_string(out.join("curve.csv")).unwrap());
    assert_eq!(ran.len(), 1, "--stop-after 1 runs one iteration");
    let timings = ["steps_per_s", "seconds"];
    let (a, b): (Vec<_>, Vec<_>) = (
        ran[0].iter().filter(|(k, _)| !timings.contains(&k.as_str())).collect(),
        recorded[0].iter().filter(|(k, _)| !timings.contains(&k.as_str())).collect(),
    );
    assert_eq!(a.len(), 17, "{a:?}");
    assert_eq!(a, b, "iteration 1 of `aha {}` against policy_curve_sealed.csv", args.join(" "));
}
