//! Compositing a scene with tracks orders everything by depth; bad cameras and inputs give clear errors.

use glam::DVec3;
use gs_core::GaussianCloud;
use gs_core::artifact::ArtifactMeta;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, Track, TrackFrame, TrackWriter};
use splat_render::{Camera, GaussianView, Intrinsics, RenderError, RenderOptions, Renderer, render_cloud};

/// An opaque red wall of flat Gaussians in the plane z = `depth`, covering x, y in [-1, 1].
fn wall(depth: f32) -> GaussianCloud {
    let mut c = GaussianCloud::with_capacity(441, 0);
    let dc = [gs_core::sh::colour_to_dc(1.0), gs_core::sh::colour_to_dc(0.0), gs_core::sh::colour_to_dc(0.0)];
    for i in 0..21 {
        for j in 0..21 {
            let (x, y) = (-1.0 + i as f32 * 0.1, -1.0 + j as f32 * 0.1);
            c.push([x, y, depth], [1.0, 0.0, 0.0, 0.0], [(0.08f32).ln(), (0.08f32).ln(), (0.002f32).ln()], 6.0, &dc);
        }
    }
    c
}

/// A single green Gaussian at the centre at z = `depth`.
fn blob(depth: f32) -> GaussianCloud {
    let mut c = GaussianCloud::with_capacity(1, 0);
    let dc = [gs_core::sh::colour_to_dc(0.0), gs_core::sh::colour_to_dc(1.0), gs_core::sh::colour_to_dc(0.0)];
    c.push([0.0, 0.0, depth], [1.0, 0.0, 0.0, 0.0], [(0.2f32).ln(); 3], 6.0, &dc);
    c
}

fn camera(size: u32) -> Camera {
    let k = Intrinsics::from_fov_y(size, size, 40.0);
    Camera::look_at(DVec3::ZERO, DVec3::new(0.0, 0.0, 1.0), DVec3::new(0.0, -1.0, 0.0), k).unwrap()
}

fn centre_rgb(frame: &splat_render::Frame) -> [f32; 3] {
    let i = (frame.height / 2 * frame.width + frame.width / 2) as usize;
    [frame.rgb[i * 3], frame.rgb[i * 3 + 1], frame.rgb[i * 3 + 2]]
}

#[test]
fn a_track_gaussian_is_hidden_behind_a_wall_and_covers_it_in_front() {
    let dir = aha_testkit::scratch_dir("composite");
    let scene = wall(3.0);
    // A two-frame track: the blob behind the wall (z = 5), then in front of it (z = 1.5).
    let path = dir.join("track.bin");
    let b = blob(0.0);
    let mut w = TrackWriter::create(&path, ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &b.sh, 0, &b.opacity_logits, 2, 30.0).unwrap();
    for z in [5.0, 1.5] {
        w.write_frame(&TrackFrame { means: vec![[0.0, 0.0, z]], rotations: b.rotations.clone(), log_scales: b.log_scales.clone() })
            .unwrap();
    }
    w.finish().unwrap();
    let track = Track::open(&path).unwrap();
    let cam = camera(64);
    let mut r = Renderer::new();
    let opts = RenderOptions::default();
    let mut centres = Vec::new();
    for t in 0..2 {
        let f = track.frame_cloud(t).unwrap();
        // Sources in either order give the same image: only depth decides.
        let (a, _) = r.render(&cam, &[GaussianView::from(&scene), GaussianView::from(&f)], &opts).unwrap();
        let (b, _) = r.render(&cam, &[GaussianView::from(&f), GaussianView::from(&scene)], &opts).unwrap();
        assert_eq!(a, b);
        centres.push((centre_rgb(&a), a.depth[(32 * 64 + 32) as usize]));
    }
    let (behind, d_behind) = centres[0];
    let (front, d_front) = centres[1];
    assert!(behind[0] > 0.95 && behind[1] < 0.05, "blob behind the wall is hidden: {behind:?}");
    assert!(front[1] > 0.95 && front[0] < 0.05, "blob in front covers the wall: {front:?}");
    assert!((d_behind - 3.0).abs() < 0.05 && (d_front - 1.5).abs() < 0.1, "expected depths {d_behind} {d_front}");
}

#[test]
fn a_camera_looking_away_renders_the_background() {
    let k = Intrinsics::from_fov_y(32, 24, 50.0);
    let cam = Camera::look_at(DVec3::ZERO, DVec3::new(0.0, 0.0, -1.0), DVec3::new(0.0, -1.0, 0.0), k).unwrap();
    let opts = RenderOptions { background: [0.2, 0.4, 0.6], ..Default::default() };
    let f = render_cloud(&cam, &wall(3.0), &opts).unwrap();
    assert!(f.rgb.chunks(3).all(|p| p == [0.2, 0.4, 0.6]));
    assert!(f.alpha.iter().all(|&a| a == 0.0) && f.depth.iter().all(|&d| d == 0.0));
}

#[test]
fn bad_sizes_cameras_and_empty_clouds_are_errors() {
    let scene = wall(3.0);
    for (w, h) in [(0, 10), (10, 0), (100_000, 10)] {
        let k = Intrinsics { fx: 10.0, fy: 10.0, cx: 5.0, cy: 5.0, width: w, height: h };
        assert!(matches!(Camera::look_at(DVec3::ZERO, DVec3::Z, DVec3::Y, k), Err(RenderError::ImageSize { .. })));
    }
    let k = Intrinsics::from_fov_y(16, 16, 40.0);
    let nan = Camera::look_at(DVec3::new(f64::NAN, 0.0, 0.0), DVec3::Z, DVec3::Y, k);
    assert!(matches!(nan, Err(RenderError::InvalidCamera(_))));
    let e = render_cloud(&camera(16), &GaussianCloud::default(), &RenderOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no Gaussians"), "{e}");
    let mut broken = scene.clone();
    broken.sh.pop();
    assert!(render_cloud(&camera(16), &broken, &RenderOptions::default()).is_err());
    let bad_opts = RenderOptions { near: -1.0, ..Default::default() };
    assert!(render_cloud(&camera(16), &scene, &bad_opts).is_err());
}

#[test]
fn odd_image_sizes_and_tile_edges_render_every_pixel() {
    // 37x21 leaves partial tiles on the right and bottom; the wall covers the whole view.
    let k = Intrinsics::from_fov_y(37, 21, 20.0);
    let cam = Camera::look_at(DVec3::ZERO, DVec3::new(0.0, 0.0, 1.0), DVec3::new(0.0, -1.0, 0.0), k).unwrap();
    let f = render_cloud(&cam, &wall(3.0), &RenderOptions::default()).unwrap();
    assert_eq!(f.rgb.len(), 37 * 21 * 3);
    assert!(f.alpha.iter().all(|&a| a > 0.99), "min alpha {}", f.alpha.iter().fold(1.0f32, |a, &b| a.min(b)));
}
