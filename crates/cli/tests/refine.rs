//! `aha refine` from the shell, on the demo's pieces: a walk of the default model on the demo floor, refined (with
//! a report and the contacts written back), `--off` (a copy that renders byte-identically to the posed track), and
//! errors that name the file and leave no output.

mod common;
use common::{aha, p, text};

fn words(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn refine_on_the_demo_floor_and_off() {
    let dir = aha_testkit::scratch_dir("cli-refine");
    let f = |n: &str| dir.join(n);
    let run = |args: &[&str]| {
        let o = aha(args);
        assert!(o.status.success(), "{args:?}: {}", text(&o));
        text(&o)
    };
    run(&["motion", "--label", "walk", "--seconds", "3", "--seed", "2", "--out", p(&f("walk.npz"))]);
    let floor = gs_core::procedural::checker_floor(10.0, 0.05, [0.0, 0.0]);
    gs_core::write_scene(&f("floor.ply"), &floor).unwrap();
    run(&["navmap", "--scene", p(&f("floor.ply")), "--up", "z", "--out", p(&f("navmap.bin"))]);
    run(&["avatar", "--default", "--count", "6000", "--out", p(&f("avatar.bin"))]);
    run(&[
        "pose",
        "--avatar",
        p(&f("avatar.bin")),
        "--motion",
        p(&f("walk.npz")),
        "--navmap",
        p(&f("navmap.bin")),
        "--out",
        p(&f("posed.bin")),
    ]);
    let common = |out: &str| -> Vec<String> {
        [
            "refine",
            "--track",
            p(&f("posed.bin")),
            "--motion",
            p(&f("walk.npz")),
            "--avatar",
            p(&f("avatar.bin")),
            "--scene",
            p(&f("floor.ply")),
        ]
        .into_iter()
        .chain(["--navmap", p(&f("navmap.bin")), "--out", p(&f(out))])
        .map(String::from)
        .collect()
    };
    let mut on = common("refined.bin");
    on.extend(["--report", p(&f("report.json")), "--write-contacts", p(&f("contacts.npz"))].map(String::from));
    let out = run(&words(&on));
    assert!(out.contains("penetration share") && out.contains("left_sole"), "{out}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(f("report.json")).unwrap()).unwrap();
    let sole = |which: &str| report[which]["parts"]["left_sole"]["contact_distance_median_m"].as_f64().unwrap();
    assert!(sole("after") < sole("before"), "{report}");
    assert_eq!(report["mode"], "spread");
    // The refined track records the refinement and its parameters; the contacts went back into a motion.
    let a = gs_core::Artifact::open(&f("refined.bin")).unwrap();
    assert_eq!(a.metadata.get("refinement").map(String::as_str), Some("spread"));
    assert!(a.metadata["refine_params"].contains("\"beta\""));
    let m = gs_core::motion::Motion::read(&f("contacts.npz"), |_| None).unwrap();
    assert_eq!(m.contacts.as_ref().map(|c| c.0), Some(5));
    // The contacts now in the motion are used instead of detection.
    let mut again = common("again.bin");
    again[4] = p(&f("contacts.npz")).to_string();
    let out = run(&words(&again));
    assert!(out.contains("from the motion"), "{out}");
    // Off: a copy, which renders byte-identically to the posed track.
    let mut off = common("off.bin");
    off.push("--off".into());
    run(&words(&off));
    assert_eq!(std::fs::read(f("off.bin")).unwrap(), std::fs::read(f("posed.bin")).unwrap());
    for (track, folder) in [("posed.bin", "r_posed"), ("off.bin", "r_off")] {
        run(&[
            "render",
            "--scene",
            p(&f("floor.ply")),
            "--track",
            p(&f(track)),
            "--camera",
            "follow",
            "--up",
            "z",
            "--size",
            "64x36",
            "--frames",
            "0..3",
            "--out",
            p(&f(folder)),
        ]);
    }
    for k in 0..3 {
        let name = format!("frames/{k:06}.png");
        assert_eq!(std::fs::read(f("r_posed").join(&name)).unwrap(), std::fs::read(f("r_off").join(&name)).unwrap());
    }
    // Errors: another avatar, a missing scene; no output either time.
    run(&["avatar", "--default", "--count", "500", "--out", p(&f("small.bin"))]);
    let mut bad = common("bad.bin");
    bad[6] = p(&f("small.bin")).to_string();
    let o = aha(&words(&bad));
    assert!(!o.status.success() && text(&o).contains("6000 Gaussians") && text(&o).contains("small.bin"), "{}", text(&o));
    let mut bad = common("bad.bin");
    bad[8] = p(&f("nowhere.ply")).to_string();
    let o = aha(&words(&bad));
    assert!(!o.status.success() && text(&o).contains("nowhere.ply"), "{}", text(&o));
    assert!(!f("bad.bin").exists());
}
