//! Contact refinement end to end (issue 15): the default avatar walking on the demo floor with the motion floated
//! and sunk by 3 cm, a CMU sit-stand clip on a procedural chair whose seat is 4 cm too high or too low, and the
//! bonsai room; each through navmap → pose → refine, with the metrics before and after.

use std::path::{Path, PathBuf};

use contact_refine::{InputPaths, Inputs, Mode, RefineParams, Report, refine};
use gs_avatar::avatar::{Avatar, default_avatar};
use gs_avatar::pose::{JointMap, pose_motion};
use gs_core::motion::Motion;
use gs_core::{GaussianCloud, Track};
use navmap::{NavMap, NavParams, UpChoice};

/// A navmap of a floor alone: the up axis is given (a bare plane has no "above").
fn floor_params() -> NavParams {
    NavParams { up: UpChoice::Axis(glam::DVec3::Z), ..NavParams::default() }
}

/// A walk from the embedded default model: 4 s from its standing seed (its feet float a few centimetres).
fn default_walk() -> Motion {
    use motion_latent::rollout::{GenerateOptions, Sampler, read_seed};
    let dir = motion_latent::default_model::dir().unwrap();
    let files = motion_latent::store::ModelFiles::read(&dir).unwrap();
    let model = files.build().unwrap();
    let table = motion_latent::prompts::PromptTable::read(&dir.join("labels.json")).unwrap();
    let seed = read_seed(&dir.join("seed.npz")).unwrap();
    let texts = vec![table.embedding("walk").unwrap(); 15];
    model.generate(&texts, &seed, &GenerateOptions { seed: 1, guidance: 5.0, sampler: Sampler::Ddim, floor_tracking: true }).unwrap()
}

/// The CMU walk 02_01 retargeted onto the default body (floor at its lowest foot contact, so its feet are planted).
fn cmu_walk() -> Option<Motion> {
    let path = aha_testkit::shared_file("data/mocap/cmu/02_01.bvh.gz")?;
    let mut bvh = gs_core::bvh::Bvh::read(&path).unwrap();
    bvh.drop_frames(1);
    let opts = gs_avatar::retarget::RetargetOptions { source_fps: Some(120.0), ..Default::default() };
    Some(gs_avatar::retarget::retarget_cmu(&bvh, &gs_avatar::BodyModel::default_body(), &opts).unwrap())
}

/// A floor of the demo's checkerboard under the whole motion.
fn floor_under(m: &Motion) -> GaussianCloud {
    let (lo, hi) = m.root_bounds_xy().unwrap();
    gs_core::procedural::checker_floor(
        ((hi[0] - lo[0]).max(hi[1] - lo[1]) + 4.0).max(6.0),
        0.05,
        [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
    )
}

/// The motion moved by `d` metres (root and world joints).
fn translated(m: &Motion, d: [f64; 3]) -> Motion {
    let mut m = m.clone();
    let add = |p: &mut [f64; 3]| (0..3).for_each(|k| p[k] += d[k]);
    m.trans.iter_mut().for_each(add);
    if let Some(j) = m.joints.as_mut() {
        j.iter_mut().for_each(add);
    }
    m
}

/// The motion moved up by `dz` metres.
fn shifted(m: &Motion, dz: f64) -> Motion {
    translated(m, [0.0, 0.0, dz])
}

/// Everything a refinement reads, written to `dir` the way the pipeline writes it.
struct Case {
    dir: PathBuf,
    scene: PathBuf,
    navmap: PathBuf,
    avatar: PathBuf,
}

impl Case {
    fn new(name: &str, scene: &GaussianCloud, params: &NavParams, avatar: &Avatar) -> Case {
        let dir = aha_testkit::scratch_dir(name);
        let case = Case { scene: dir.join("scene.ply"), navmap: dir.join("navmap.bin"), avatar: dir.join("avatar.bin"), dir };
        gs_core::write_scene(&case.scene, scene).unwrap();
        let map = navmap::build(scene, params).unwrap();
        map.write(&case.navmap, &[&case.scene]).unwrap();
        avatar.write(&case.avatar, &[]).unwrap();
        case
    }

    /// Pose `motion` into the navmap's scene and refine it; the report and the two track paths.
    fn run(&self, tag: &str, motion: &Motion, params: &RefineParams) -> (Report, PathBuf, PathBuf) {
        let avatar = Avatar::read(&self.avatar).unwrap();
        let motion_path = self.dir.join(format!("{tag}.npz"));
        gs_core::write_atomically(&motion_path, |w| motion.write(w)).unwrap();
        let placement = NavMap::read_nav_to_scene(&self.navmap).unwrap();
        let posed = self.dir.join(format!("{tag}_posed.bin"));
        let map = JointMap::new(&avatar, motion).unwrap();
        pose_motion(&avatar, motion, &map, Some(&placement), &[], &posed).unwrap();
        let refined = self.dir.join(format!("{tag}_refined.bin"));
        let report = refine_files(&posed, &motion_path, &self.avatar, &self.scene, &self.navmap, params, &refined).unwrap();
        (report, posed, refined)
    }
}

fn refine_files(
    track: &Path,
    motion: &Path,
    avatar: &Path,
    scene: &Path,
    navmap: &Path,
    params: &RefineParams,
    out: &Path,
) -> Result<Report, contact_refine::RefineError> {
    let t = Track::open(track)?;
    let a = Avatar::read(avatar)?;
    let m = Motion::read(motion, gs_avatar::pose::names_by_count)?;
    let s = gs_core::read_scene(scene, &Default::default())?.cloud;
    let n = NavMap::read(navmap)?;
    let paths = InputPaths { track, motion, avatar, scene, navmap };
    refine(&Inputs { track: &t, avatar: &a, motion: &m, scene: &s, navmap: &n, paths }, params, out)
}

fn show(what: &str, r: &Report) {
    let (b, a) = (&r.before, &r.after);
    let sole = |m: &contact_refine::metrics::TrackMetrics| {
        let (l, rr) = (&m.parts["left_sole"], &m.parts["right_sole"]);
        0.5 * (l.contact_distance_median_m + rr.contact_distance_median_m)
    };
    eprintln!(
        "{what}: contacts {:?}; soles' median contact distance {:.4} -> {:.4} m; penetration share {:.4} -> {:.4} (below floor {:.4} -> {:.4}); sliding {:.3} -> {:.3} m/s; tearing {:.3}; moved outside zones {:.2e} m; {:.2} s (phases {:.2?}; solves {:?})",
        r.contact_frames,
        sole(b),
        sole(a),
        b.penetration_share,
        a.penetration_share,
        b.penetration_share_below_floor,
        a.penetration_share_below_floor,
        b.sliding_speed_mean_m_s,
        a.sliding_speed_mean_m_s,
        a.tearing_max_stretch,
        a.displacement_max_outside_zones_m,
        r.timings.total_s,
        (
            r.timings.scene_filter_s,
            r.timings.kd_tree_s,
            r.timings.contacts_s,
            r.timings.read_s,
            r.timings.solve_s,
            r.timings.write_and_metrics_s
        ),
        r.solves.iter().map(|s| (s.part.as_str(), s.iterations, s.converged, (s.max_translation_m * 1e3).round())).collect::<Vec<_>>()
    );
}

fn sole_distance(m: &contact_refine::metrics::TrackMetrics, side: &str) -> f64 {
    m.parts[side].contact_distance_median_m
}

/// The checks every floor case must pass after refinement.
fn assert_on_the_floor(tag: &str, r: &Report) {
    let a = &r.after;
    assert!(r.contact_frames["left_sole"] > 20 && r.contact_frames["right_sole"] > 20, "{tag}: {:?}", r.contact_frames);
    for side in ["left_sole", "right_sole"] {
        assert!(sole_distance(a, side) <= 0.01, "{tag} {side}: {}", sole_distance(a, side));
    }
    assert!(a.penetration_share_below_floor < 1e-3, "{tag}: {}", a.penetration_share_below_floor);
    assert!(a.displacement_max_outside_zones_m <= 1e-3, "{tag}: {}", a.displacement_max_outside_zones_m);
    assert!(a.tearing_max_stretch < 1.5, "{tag}: tearing {}", a.tearing_max_stretch);
    assert!(r.solves.iter().all(|s| s.converged), "{tag}: {:?}", r.solves);
}

#[test]
fn a_floating_and_a_sinking_walk_are_brought_onto_the_floor() {
    let walk = aha_testkit::shared_or_skip!(cmu_walk());
    let body = gs_avatar::BodyModel::default_body();
    let avatar = default_avatar(&body, 20_000, 0).unwrap();
    let case = Case::new("refine-floor", &floor_under(&walk), &floor_params(), &avatar);
    let params = RefineParams::default();
    // The retargeted capture plants its soles a few centimetres above the floor (the retargeting puts the floor at
    // the lowest foot joint): first ground it, so the soles' median height at contact is the rest pose's (5 mm).
    let (r, _, _) = case.run("captured", &walk, &params);
    show("as captured", &r);
    let captured = 0.5 * (sole_distance(&r.before, "left_sole") + sole_distance(&r.before, "right_sole"));
    let grounded = shifted(&walk, 0.005 - captured);
    let (r, _, _) = case.run("grounded", &grounded, &params);
    show("grounded", &r);
    let planted = 0.5 * (sole_distance(&r.before, "left_sole") + sole_distance(&r.before, "right_sole"));
    for (tag, dz) in [("floating", 0.03), ("sinking", -0.03)] {
        let (r, _, _) = case.run(tag, &shifted(&grounded, dz), &params);
        show(tag, &r);
        for side in ["left_sole", "right_sole"] {
            // |height| folds a sunk sole's depth with its parts still above the floor, so sinking shows less.
            let margin = if dz > 0.0 { 0.015 } else { 0.005 };
            assert!(sole_distance(&r.before, side) > planted + margin, "{tag} {side}: the shift must show before");
        }
        if dz < 0.0 {
            assert!(
                r.before.penetration_share_below_floor > 0.01,
                "the sunk walk penetrates before: {}",
                r.before.penetration_share_below_floor
            );
        }
        assert_on_the_floor(tag, &r);
    }
    // The paper's per-Gaussian mode reaches the floor too, but tears the soles from the shoes.
    let paper = RefineParams { mode: Mode::Paper, ..RefineParams::default() };
    let (r, _, _) = case.run("sinking_paper", &shifted(&grounded, -0.03), &paper);
    show("sinking, paper mode", &r);
    assert!(sole_distance(&r.after, "left_sole") <= 0.01);
    assert!(r.after.tearing_max_stretch > 1.5, "paper mode moves soles alone: {}", r.after.tearing_max_stretch);
}

#[test]
fn the_default_models_floating_walk_is_brought_onto_the_floor() {
    // The default model plants its feet a few centimetres above the floor (its walks float): refinement fixes it.
    let walk = default_walk();
    let avatar = default_avatar(&gs_avatar::BodyModel::default_body(), 20_000, 0).unwrap();
    let case = Case::new("refine-model-walk", &floor_under(&walk), &floor_params(), &avatar);
    let (r, _, _) = case.run("walk", &walk, &RefineParams::default());
    show("default model walk", &r);
    assert!(sole_distance(&r.before, "left_sole") > 0.02, "{}", sole_distance(&r.before, "left_sole"));
    assert_on_the_floor("default model walk", &r);
}

#[test]
fn bad_inputs_are_errors_that_name_the_file_and_write_nothing() {
    let body = gs_avatar::BodyModel::default_body();
    let avatar = default_avatar(&body, 3_000, 0).unwrap();
    let walk = default_walk();
    let case = Case::new("refine-errors", &floor_under(&walk), &floor_params(), &avatar);
    let (_, posed, _) = case.run("walk", &walk, &RefineParams::default());
    let motion = case.dir.join("walk.npz");
    let out = case.dir.join("bad.bin");
    let check = |r: Result<Report, contact_refine::RefineError>, needle: &str| {
        let e = r.unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
        assert!(!out.exists());
    };
    // An avatar with another Gaussian count.
    let other = case.dir.join("other_avatar.bin");
    default_avatar(&body, 2_000, 0).unwrap().write(&other, &[]).unwrap();
    check(refine_files(&posed, &motion, &other, &case.scene, &case.navmap, &RefineParams::default(), &out), "3000 Gaussians");
    // A motion shorter than the track.
    let short = case.dir.join("short.npz");
    let m = walk.slice(0, 10);
    gs_core::write_atomically(&short, |w| m.write(w)).unwrap();
    check(refine_files(&posed, &short, &case.avatar, &case.scene, &case.navmap, &RefineParams::default(), &out), "short.npz");
    // A NaN centre in the track (written into the file's bytes: the track writer itself refuses them).
    let nan = case.dir.join("nan.bin");
    let mut bytes = std::fs::read(&posed).unwrap();
    let info = gs_core::Artifact::open(&posed).unwrap().tensors["means"].clone();
    let at = info.start as usize + (7 * 3000 + 5) * 12 + 4;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&nan, bytes).unwrap();
    check(refine_files(&nan, &motion, &case.avatar, &case.scene, &case.navmap, &RefineParams::default(), &out), "non-finite");
    // The navmap of another scene.
    let other_scene = case.dir.join("other_scene.ply");
    gs_core::write_scene(&other_scene, &gs_core::procedural::checker_floor(7.0, 0.05, [0.0, 0.0])).unwrap();
    check(refine_files(&posed, &motion, &case.avatar, &other_scene, &case.navmap, &RefineParams::default(), &out), "navmap.bin");
    // A parameter out of range.
    let bad = RefineParams { beta: -1.0, ..RefineParams::default() };
    check(refine_files(&posed, &motion, &case.avatar, &case.scene, &case.navmap, &bad, &out), "--beta");
}

/// A CMU sit-stand clip retargeted onto the default body.
fn cmu_clip(name: &str) -> Option<Motion> {
    let path = aha_testkit::shared_file(&format!("data/mocap/cmu/{name}"))?;
    let bvh = gs_core::bvh::Bvh::read(&path).unwrap();
    let opts = gs_avatar::retarget::RetargetOptions { source_fps: Some(120.0), ..Default::default() };
    Some(gs_avatar::retarget::retarget_cmu(&bvh, &gs_avatar::BodyModel::default_body(), &opts).unwrap())
}

#[test]
fn a_sitter_too_high_or_too_low_is_brought_onto_the_seat() {
    let clip = aha_testkit::shared_or_skip!(cmu_clip("14_31.bvh.gz"));
    let avatar = default_avatar(&gs_avatar::BodyModel::default_body(), 20_000, 0).unwrap();
    // Where the seat is: the seat part's Gaussians at the most seated frame (lowest pelvis).
    let sit = (0..clip.frame_count()).min_by(|&a, &b| clip.trans[a][2].total_cmp(&clip.trans[b][2])).unwrap();
    let map = JointMap::new(&avatar, &clip).unwrap();
    let posed = avatar.pose_with(&map.rotations(&clip, sit), glam::DVec3::from(clip.trans[sit]));
    let labels = avatar.contact_parts().unwrap();
    let seat: Vec<[f32; 3]> =
        posed.means.iter().zip(&labels).filter(|(_, p)| **p == Some(gs_avatar::parts::ContactPart::Seat)).map(|(m, _)| *m).collect();
    let mut z: Vec<f64> = seat.iter().map(|p| p[2] as f64).collect();
    z.sort_by(f64::total_cmp);
    let natural = z[z.len() / 10];
    let (lo, hi) = seat.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(l, h), p| {
        ([l[0].min(p[0] as f64), l[1].min(p[1] as f64)], [h[0].max(p[0] as f64), h[1].max(p[1] as f64)])
    });
    let footprint = [lo[0] - 0.03, hi[0] + 0.03, lo[1] - 0.03, hi[1] + 0.03];
    eprintln!("seated at frame {sit}: the buttocks rest at z = {natural:.3} over {footprint:?}");
    for (tag, dz) in [("seat 4 cm too high (inside)", 0.04), ("seat 4 cm too low (above)", -0.04)] {
        let (scene, truth) = gs_core::procedural::chair_on_floor(footprint, natural + dz, false, 4.0, 3);
        // 2 cm voxels for φ: the seat is a 5 cm slab.
        let params = NavParams { sdf_voxel_m: 0.02, ..floor_params() };
        let case = Case::new(&format!("refine-seat-{}", if dz > 0.0 { "inside" } else { "above" }), &scene, &params, &avatar);
        // The scene was built around the sitter in the motion's frame; the navmap's nav frame is centred on the
        // scene instead, so move the motion to where the stool is in that frame.
        let to_nav = NavMap::read(&case.navmap).unwrap().scene_to_nav;
        let centre = glam::DVec3::new((footprint[0] + footprint[1]) / 2.0, (footprint[2] + footprint[3]) / 2.0, 0.0);
        let d = to_nav.apply_point(centre) - centre;
        let (r, _, _) = case.run("sit", &translated(&clip, d.to_array()), &RefineParams::default());
        show(tag, &r);
        let (b, a) = (&r.before.parts["seat"], &r.after.parts["seat"]);
        eprintln!(
            "{tag}: seat at {:.3} m, {} contact frames; seat |φ| median {:.4} -> {:.4} m, d_β median {:.4} -> {:.4} m, touch (10th percentile of d_β) {:.4} -> {:.4} m; penetration share {:.4} -> {:.4}",
            truth.seat_z,
            r.contact_frames["seat"],
            b.contact_distance_median_m,
            a.contact_distance_median_m,
            b.contact_distance_dbeta_median_m,
            a.contact_distance_dbeta_median_m,
            b.touch_distance_dbeta_m,
            a.touch_distance_dbeta_m,
            r.before.penetration_share,
            r.after.penetration_share
        );
        assert!(r.contact_frames["seat"] > 60, "{tag}: the sitting is detected: {:?}", r.contact_frames);
        if dz < 0.0 {
            // Floating: the touching portion (10th percentile of d_β) comes down onto the seat.
            assert!(b.touch_distance_dbeta_m > 0.025, "{tag}: they float before: {}", b.touch_distance_dbeta_m);
            assert!(a.touch_distance_dbeta_m < 0.01, "{tag}: the buttocks touch the seat after: {}", a.touch_distance_dbeta_m);
        } else {
            // Sunk into the seat (d_β, unsigned, cannot tell): the penetration and the distance to the seat's
            // surface by φ fall.
            assert!(r.after.penetration_share < 0.5 * r.before.penetration_share, "{tag}: the seat no longer swallows them");
            assert!(a.contact_distance_median_m < 0.6 * b.contact_distance_median_m, "{tag}: |φ| falls");
        }
        assert!(r.after.displacement_max_outside_zones_m <= 1e-3);
        assert!(r.after.tearing_max_stretch < 2.0, "{tag}: tearing {}", r.after.tearing_max_stretch);
    }
}

/// The motion turned by `yaw` about the vertical through the origin (`pelvis` the avatar's rest pelvis: `trans` is
/// added after the root rotation about it).
fn turned(m: &Motion, yaw: f64, pelvis: glam::DVec3) -> Motion {
    let r = glam::DMat3::from_rotation_z(yaw);
    let mut m = m.clone();
    let j = m.joint_count();
    for t in 0..m.frame_count() {
        let tr = glam::DVec3::from(m.trans[t]);
        m.trans[t] = (r * (pelvis + tr) - pelvis).to_array();
        let root = gs_avatar::axis_angle_to_matrix(glam::DVec3::from(m.poses[t * j]));
        let (axis, angle) = glam::DQuat::from_mat3(&(r * root)).normalize().to_axis_angle();
        m.poses[t * j] = (axis * angle).to_array();
    }
    if let Some(js) = m.joints.as_mut() {
        js.iter_mut().for_each(|p| *p = (r * glam::DVec3::from(*p)).to_array());
    }
    m
}

#[test]
fn a_walk_in_the_bonsai_room_is_refined_against_the_capture() {
    // A real capture (tests only): no floor was reconstructed (the crop ends in the table cloth), so the floor is
    // assumed; 0.4 m per unit puts the table top 0.76 m above it (it stands 1.9 units up).
    let path = aha_testkit::shared_or_skip!("data/scenes/test_only/bonsai-7k-mini.splat");
    let scene = gs_core::read_scene(&path, &Default::default()).unwrap().cloud;
    let params = NavParams { up: UpChoice::Axis(-glam::DVec3::Y), metres_per_unit: 0.4, assume_floor: true, ..NavParams::default() };
    let avatar = default_avatar(&gs_avatar::BodyModel::default_body(), 20_000, 0).unwrap();
    let case = Case::new("refine-bonsai", &scene, &params, &avatar);
    let map = NavMap::read(&case.navmap).unwrap();
    // Two seconds of the default model's walk, along the west side of the table, starting on a walkable cell.
    let walk = default_walk().slice(0, 60);
    let d = glam::DVec3::from(walk.trans[59]) - glam::DVec3::from(walk.trans[0]);
    let walk = turned(&walk, std::f64::consts::FRAC_PI_2 - d.y.atan2(d.x), avatar.rest_joints[0]);
    let (lo, hi) = map.spec.bounds();
    let start = map.nearest_walkable(lo[0] + 0.3, lo[1] + 0.3).unwrap();
    let walk = translated(&walk, [start[0] - walk.trans[0][0], start[1] - walk.trans[0][1], 0.0]);
    let (r, _, _) = case.run("walk", &walk, &RefineParams::default());
    show("bonsai walk", &r);
    eprintln!("bonsai map x {:.2}..{:.2}, y {:.2}..{:.2}; walk from {start:?}", lo[0], hi[0], lo[1], hi[1]);
    assert!(r.contact_frames["left_sole"] + r.contact_frames["right_sole"] > 20, "{:?}", r.contact_frames);
    for side in ["left_sole", "right_sole"] {
        assert!(r.after.parts[side].contact_distance_median_m <= r.before.parts[side].contact_distance_median_m);
        assert!(r.after.parts[side].contact_distance_median_m <= 0.015, "{side}: {}", r.after.parts[side].contact_distance_median_m);
    }
    assert!(r.after.penetration_share <= r.before.penetration_share + 1e-3);
    assert!(r.after.displacement_max_outside_zones_m <= 1e-3);
}

/// The demo's sitting, reduced: a CMU sitter on the default room's sofa, placed so that its knees reach just past
/// the seat's front edge and its shins pass into the sofa's base. Refinement frees the feet forward; it must not
/// lift them. Before the seal band φ read the base as hollow (the shins unseen), and before the spread neighbours
/// moved by under half the part's translation were left out of the penetration term, a knee pressing the seat's
/// edge at weight 0.25 lifted the whole foot 24 cm in the demo (25 cm with the seal alone).
#[test]
fn a_sitter_whose_shins_pass_into_a_sofa_base_is_freed_not_lifted() {
    use gs_avatar::parts::ContactPart;
    use gs_core::procedural::{SeatKind, default_room};
    let whole = aha_testkit::shared_or_skip!(cmu_clip("14_31.bvh.gz"));
    let avatar = default_avatar(&gs_avatar::BodyModel::default_body(), 20_000, 0).unwrap();
    let labels = avatar.contact_parts().unwrap();
    // The seated stretch of the clip: the frames around its lowest pelvis within 3 cm of it.
    let low = (0..whole.frame_count()).min_by(|&a, &b| whole.trans[a][2].total_cmp(&whole.trans[b][2])).unwrap();
    let seated = |t: usize| whole.trans[t][2] < whole.trans[low][2] + 0.03;
    let first = (0..=low).rev().take_while(|&t| seated(t)).last().unwrap();
    let end = (low..whole.frame_count()).take_while(|&t| seated(t)).last().unwrap() + 1;
    let clip = whole.slice(first, end - first);
    let sit = low - first;
    let posed_at = |m: &Motion| {
        let map = JointMap::new(&avatar, m).unwrap();
        avatar.pose_with(&map.rotations(m, sit), glam::DVec3::from(m.trans[sit])).means
    };
    let centroid = |means: &[[f32; 3]], part: ContactPart| {
        let pts: Vec<glam::DVec3> =
            means.iter().zip(&labels).filter(|(_, l)| **l == Some(part)).map(|(p, _)| glam::DVec3::from(p.map(|v| v as f64))).collect();
        pts.iter().copied().sum::<glam::DVec3>() / pts.len() as f64
    };
    let (cloud, truth) = default_room(0).unwrap();
    let sofa = truth.seats.iter().find(|s| s.kind == SeatKind::Sofa).unwrap();
    let facing = glam::DVec3::new(sofa.facing.unwrap()[0], sofa.facing.unwrap()[1], 0.0);
    // Turn the sitter to face the way the sofa does (its feet are in front of its buttocks).
    let means = posed_at(&clip);
    let d = centroid(&means, ContactPart::LeftSole) + centroid(&means, ContactPart::RightSole) - 2.0 * centroid(&means, ContactPart::Seat);
    let clip = turned(&clip, facing.y.atan2(facing.x) - d.y.atan2(d.x), avatar.rest_joints[0]);
    let means = posed_at(&clip);
    let seat: Vec<f64> = means.iter().zip(&labels).filter(|(_, l)| **l == Some(ContactPart::Seat)).map(|(p, _)| p[2] as f64).collect();
    let mut sz = seat;
    sz.sort_by(f64::total_cmp);
    let natural = sz[sz.len() / 10];
    // The front of the knees: the farthest forward of the Gaussians 5-25 cm above the buttocks.
    let knees = means
        .iter()
        .filter(|p| (natural + 0.05..natural + 0.25).contains(&(p[2] as f64)))
        .map(|p| glam::DVec3::from(p.map(|v| v as f64)).dot(facing))
        .fold(f64::NEG_INFINITY, f64::max);
    let [cx, cy] = sofa.point;
    let front = glam::DVec3::new(cx, cy, 0.0) + facing * sofa.front_depth().unwrap();
    let case = Case::new("refine-sofa-shins", &cloud, &NavParams::default(), &avatar);
    let to_nav = NavMap::read(&case.navmap).unwrap().scene_to_nav;
    // Knees 15 cm past the front edge (the demo's were 9-19), the buttocks on the seat, centred along the sofa; in the nav frame.
    let along = glam::DVec3::new(-facing.y, facing.x, 0.0);
    let body = centroid(&means, ContactPart::Seat);
    let target = along * glam::DVec3::new(cx, cy, 0.0).dot(along) + facing * (front.dot(facing) + 0.15 - knees + body.dot(facing));
    let shift = to_nav.apply_point(glam::DVec3::new(target.x, target.y, sofa.seat_z)) - glam::DVec3::new(body.x, body.y, natural);
    let (r, posed, refined) = case.run("sit", &translated(&clip, shift.to_array()), &RefineParams::default());
    show("sofa sitter", &r);
    // The soles' largest rise, and how far forward they moved, over the frames seated within 2 cm.
    let (a, b) = (Track::open(&posed).unwrap(), Track::open(&refined).unwrap());
    let lowest = clip.trans[sit][2];
    let mut rise = 0.0f64;
    let mut forward = 0.0f64;
    for t in (0..clip.frame_count()).filter(|&t| clip.trans[t][2] < lowest + 0.02) {
        let (fa, fb) = (a.frame(t).unwrap(), b.frame(t).unwrap());
        for (i, l) in labels.iter().enumerate() {
            if matches!(l, Some(ContactPart::LeftSole | ContactPart::RightSole)) {
                let dv = glam::DVec3::from(fb.means[i].map(|v| v as f64)) - glam::DVec3::from(fa.means[i].map(|v| v as f64));
                rise = rise.max(dv.z);
                forward = forward.max(dv.dot(to_nav.rotation * facing));
            }
        }
    }
    eprintln!(
        "sofa sitter: seated frames' soles rise at most {rise:.3} m and move forward at most {forward:.3} m; penetration {:.4} -> {:.4}",
        r.before.penetration_share, r.after.penetration_share
    );
    // Measured: 6.9 % -> 3.9 % of the body's Gaussians inside the scene, the feet 10 cm forward and not raised,
    // the soles 7.0 -> 5.4 cm from the floor. Without the weight rule: 3.3 %, but the soles raised 17 cm and
    // 9.5 cm from the floor after.
    assert!(r.before.penetration_share > 0.02, "the shins inside the base are seen: {}", r.before.penetration_share);
    assert!(r.after.penetration_share < 0.7 * r.before.penetration_share, "and freed");
    assert!(forward > 0.05, "the feet come out forward: {forward:.3} m");
    assert!(rise < 0.05, "the feet are not lifted: {rise:.3} m");
    let soles = |m: &contact_refine::metrics::TrackMetrics| sole_distance(m, "left_sole") + sole_distance(m, "right_sole");
    assert!(soles(&r.after) <= soles(&r.before), "the soles do not leave the floor: {:.4} -> {:.4}", soles(&r.before), soles(&r.after));
    assert!(r.after.displacement_max_outside_zones_m <= 1e-3);
}
