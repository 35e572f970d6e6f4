//! End to end across crates: the default avatar, posed with gs-avatar and rendered with splat-render, looks like a
//! solid person (no holes at 1080p from 2 m) in several poses.

use glam::{DMat3, DVec3};
use gs_avatar::avatar::default_avatar;
use gs_avatar::{BodyModel, BodyPose, axis_angle_to_matrix};
use gs_core::GaussianCloud;
use splat_render::{Camera, Intrinsics, RenderOptions, render_cloud};

fn posed_cloud(body: &BodyModel, avatar: &gs_avatar::avatar::Avatar, rotations: Vec<DMat3>) -> (GaussianCloud, Vec<DVec3>) {
    let posed = body.pose(&BodyPose { betas: vec![], rotations, translation: DVec3::ZERO }).unwrap();
    let f = avatar.pose(&posed.skinning);
    let mut c = avatar.gaussians.clone();
    c.positions = f.means;
    c.rotations = f.rotations;
    c.log_scales = f.log_scales;
    (c, posed.joints)
}

#[test]
fn the_default_avatar_renders_solid_in_several_poses() {
    let body = BodyModel::default_body();
    let avatar = default_avatar(&body, 45_000, 0).unwrap();
    let k = Intrinsics::from_fov_y(1920, 1080, 60.0);
    // Two metres in front of the body (it faces -y), at chest height.
    let cam = Camera::look_at(DVec3::new(0.0, -2.0, 1.0), DVec3::new(0.0, 0.0, 1.0), DVec3::Z, k).unwrap();
    let deg = |a: DVec3, d: f64| axis_angle_to_matrix(a.normalize() * d.to_radians());
    let idx = |n: &str| body.joint_names.iter().position(|x| x == n).unwrap();
    let mut stride = body.rest_rotations();
    stride[idx("left_hip")] = deg(DVec3::X, -25.0);
    stride[idx("right_hip")] = deg(DVec3::X, 20.0);
    stride[idx("right_knee")] = deg(DVec3::X, 35.0);
    let mut arms_up = body.rest_rotations();
    arms_up[idx("left_shoulder")] = deg(DVec3::Y, -80.0);
    arms_up[idx("right_shoulder")] = deg(DVec3::Y, 80.0);
    for (name, rotations) in [("rest", body.rest_rotations()), ("stride", stride), ("arms up", arms_up)] {
        let (cloud, joints) = posed_cloud(&body, &avatar, rotations);
        let frame = render_cloud(&cam, &cloud, &RenderOptions { background: [1.0; 3], ..Default::default() }).unwrap();
        if let Ok(dir) = std::env::var("AHA_TEST_IMAGES") {
            splat_render::output::write_png(
                &frame,
                &std::path::Path::new(&dir).join(format!("default_avatar_{}.png", name.replace(' ', "_"))),
                false,
            )
            .unwrap();
        }
        let px = |p: DVec3| cam.project(p).map(|(u, v, _)| ((u as usize).min(1919), (v as usize).min(1079))).unwrap();
        let alpha = |u: usize, v: usize| frame.alpha[v * 1920 + u];
        // The torso between the shoulders and the hips is solid: no pixel shows the background.
        // A box 16 cm wide (the waist is wider) from the chest to the pelvis.
        let centre = joints[idx("spine2")];
        let (x0, x1) = (px(centre - DVec3::X * 0.08).0, px(centre + DVec3::X * 0.08).0);
        let (top, bottom) = (px(joints[idx("spine3")]).1, px(joints[idx("pelvis")]).1);
        let mut holes = 0;
        for v in top..bottom {
            for u in x0..x1 {
                if alpha(u, v) < 0.98 {
                    holes += 1;
                }
            }
        }
        assert!(x1 > x0 + 50 && bottom > top + 100, "{name}: torso box too small");
        assert_eq!(holes, 0, "{name}: {holes} torso pixels show the background");
        // Every joint projects onto the body.
        for (j, p) in joints.iter().enumerate() {
            let (u, v) = px(*p);
            assert!(alpha(u, v) > 0.5, "{name}: joint {} is not on the rendered body", body.joint_names[j]);
        }
        // With the arms up the hands are above the head.
        if name == "arms up" {
            assert!(joints[idx("left_wrist")].z > joints[idx("head")].z, "{name}: wrists above the head");
        }
    }
}
