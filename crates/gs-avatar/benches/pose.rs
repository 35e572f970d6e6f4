//! Posing benchmark: `cargo bench -p gs-avatar --bench pose`. A seeded 100,000-Gaussian avatar on a 24-joint
//! SMPL-shaped chain, each Gaussian with 4 blended bones, posed for 300 frames of random joint rotations.

use glam::{DMat3, DVec3};
use gs_avatar::axis_angle_to_matrix;
use gs_avatar::lbs::{SkinBinding, pose_gaussians};
use std::time::Instant;

fn main() {
    let mut seed = 0x243f_6a88_85a3_08d3u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 100_000;
    let joints = 24;
    let means: Vec<[f32; 3]> = (0..n).map(|_| [rnd() as f32 - 0.5, rnd() as f32 * 1.7, rnd() as f32 * 0.3]).collect();
    let rotations: Vec<[f32; 4]> = (0..n)
        .map(|_| {
            let q = glam::DQuat::from_axis_angle(DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5).normalize(), rnd() * 6.0);
            [q.w as f32, q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let log_scales: Vec<[f32; 3]> = (0..n).map(|_| [-4.0 - rnd() as f32, -4.0 - rnd() as f32, -6.0]).collect();
    let skin: Vec<SkinBinding> = (0..n)
        .map(|_| {
            let j0 = (rnd() * (joints - 1) as f64) as usize;
            let mut row = vec![0.0; joints];
            row[j0] = 0.4 + rnd();
            row[j0 + 1] = rnd() * 0.5;
            row[(j0 + 5) % joints] = rnd() * 0.2;
            row[(j0 + 9) % joints] = rnd() * 0.1;
            SkinBinding::from_dense(&row)
        })
        .collect();
    let frames = 300;
    let poses: Vec<Vec<(DMat3, DVec3)>> = (0..frames)
        .map(|_| {
            (0..joints)
                .map(|_| (axis_angle_to_matrix(DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5)), DVec3::new(rnd(), rnd(), rnd())))
                .collect()
        })
        .collect();
    let (mut m, mut r, mut s) = (vec![[0.0f32; 3]; n], vec![[0.0f32; 4]; n], vec![[0.0f32; 3]; n]);
    let start = Instant::now();
    for p in &poses {
        pose_gaussians(&means, &rotations, &log_scales, &skin, p, &mut m, &mut r, &mut s);
    }
    let per = start.elapsed().as_secs_f64() / frames as f64;
    println!(
        "pose {n} Gaussians x {frames} frames ({} rayon threads): {:.2} ms per frame, {:.1} M Gaussians/s",
        rayon::current_num_threads(),
        per * 1e3,
        n as f64 / per / 1e6
    );
    std::hint::black_box((&m, &r, &s));

    // The default avatar at 100k Gaussians (real MakeHuman skin weights), random joint rotations up to 0.6 rad.
    let body = gs_avatar::BodyModel::default_body();
    let avatar = gs_avatar::avatar::default_avatar(&body, n, 1).expect("default avatar");
    let poses: Vec<Vec<glam::DMat3>> = (0..frames)
        .map(|_| (0..24).map(|_| axis_angle_to_matrix(DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * 1.2)).collect())
        .collect();
    let mut frame = gs_core::TrackFrame::default();
    let start = Instant::now();
    for p in &poses {
        let transforms = gs_avatar::body::skinning_transforms(&avatar.parents, &avatar.rest_joints, p, DVec3::ZERO);
        avatar.pose_into(&transforms, &mut frame);
        std::hint::black_box(&frame);
    }
    let per = start.elapsed().as_secs_f64() / frames as f64;
    println!(
        "pose the default avatar ({n} Gaussians, real skin weights) x {frames} frames: {:.2} ms per frame, {:.1} M Gaussians/s",
        per * 1e3,
        n as f64 / per / 1e6
    );
}
