//! Motion-quality figures on world joints (z up, metres), following `dart_motion.md` §6.
//!
//! - **Skating ratio** (GMD / OmniControl `calculate_skating_ratio`, here z-up at the motion's frame rate): per foot
//!   joint, height `h` above its rest height (the foot joints sit inside the mesh, so a planted foot has `h ≈ 0`),
//!   horizontal speed `v = ‖Δf_xy‖·fps` and its 5-frame box average `v̄`; a frame skates when a foot is in contact
//!   (`h_t < 5 cm` and `h_{t+1} < 5 cm`) while `v > 0.5 m/s` and `v̄ > 0.5 m/s`; ratio = skating frames / (T − 1).
//! - **DART skate** (`evaluation/inbetween.py calc_skate`): `fps · mean ‖f_t − f_{t−1}‖·(2 − 2^{clamp(max h / 3 cm)})`.
//! - **Floor penetration**: per frame, how far the lowest joint is below z = 0 (0 when above); mean and max.
//! - **Lowest joint height**: the mean over frames of the lowest joint's height, which shows floating (a figure
//!   that rises off the floor has no foot contacts, so it neither skates nor penetrates).
//! - **Jerk** (DART `calc_jerk`): `mean_{t,j} ‖Δ³J‖·fps³`.
//! - **Speed**: mean horizontal pelvis speed.
//! - **Seams** (a rollout's primitives start at frames `H + F·k`; [`SEAM_FIRST`], [`SEAM_STRIDE`]): the mean joint
//!   speed over the frame steps that cross a seam (frame `H + F·k − 1` → `H + F·k`) against the mean over all other
//!   steps, and the mean joint jerk over the third differences that span a seam against the others. A real clip cut
//!   at the same stride has ratios near 1; a model whose primitives do not join the history jumps there.
//! - **Pelvis height range**: the pelvis's lowest and highest height (over several motions, the extremes), which
//!   shows whether a label sits down.
//!
//! [`primitive_feet`] looks at one primitive's future alone (features in its canonical frame), so the VAE's
//! reconstruction and one denoiser sample can be compared with the real primitive without a rollout: how often a
//! foot is planted (horizontal speed below 0.2 m/s, MDM's contact rule), the mean foot speed and the pelvis speed.

/// Quality figures of one motion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Quality {
    pub skating_ratio: f64,
    pub dart_skate: f64,
    pub penetration_mean: f64,
    pub penetration_max: f64,
    pub lowest_mean: f64,
    pub jerk: f64,
    pub speed: f64,
    /// The pelvis's lowest and highest height over the motion (a seated pelvis is ~0.5-0.6 m, a standing one ~0.9).
    pub pelvis_min: f64,
    pub pelvis_max: f64,
    /// Mean joint speed (m/s) over the steps across seams and over the others, and mean joint jerk (m/s³) over the
    /// third differences that span a seam and over the others (see the module notes).
    pub seam_speed: f64,
    pub within_speed: f64,
    pub seam_jerk: f64,
    pub interior_jerk: f64,
    pub frames: usize,
}

/// The first frame of a rollout's second primitive (`H + F` of DART's H = 2, F = 8 is the first seam's far side).
pub const SEAM_FIRST: usize = 10;
/// Frames per primitive.
pub const SEAM_STRIDE: usize = 8;

/// Figures for `joints` `[T, J, 3]` (frame-major) at `fps`; `feet` are joint indices and `rest_heights` their rest
/// heights; `pelvis` the pelvis joint.
pub fn quality(joints: &[[f64; 3]], nj: usize, fps: f64, feet: &[usize], rest_heights: &[f64], pelvis: usize) -> Quality {
    let t = joints.len() / nj.max(1);
    let at = |f: usize, j: usize| joints[f * nj + j];
    let mut q = Quality { frames: t, ..Quality::default() };
    if t < 2 {
        return q;
    }
    // Skating ratio.
    let mut skating = vec![false; t - 1];
    let mut dart = 0.0;
    for (k, &foot) in feet.iter().enumerate() {
        let h: Vec<f64> = (0..t).map(|f| at(f, foot)[2] - rest_heights[k]).collect();
        let v: Vec<f64> = (1..t)
            .map(|f| {
                let (a, b) = (at(f - 1, foot), at(f, foot));
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() * fps
            })
            .collect();
        let avg: Vec<f64> = (0..v.len())
            .map(|i| {
                let (s, e) = (i.saturating_sub(2), (i + 3).min(v.len()));
                v[s..e].iter().sum::<f64>() / (e - s) as f64
            })
            .collect();
        for i in 0..t - 1 {
            let contact = h[i] < 0.05 && h[i + 1] < 0.05;
            if contact && v[i] > 0.5 && avg[i] > 0.5 {
                skating[i] = true;
            }
            let (a, b) = (at(i, foot), at(i + 1, foot));
            let d = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            let w = 2.0 - 2f64.powf((h[i].max(h[i + 1]) / 0.03).clamp(0.0, 1.0));
            dart += d * w;
        }
    }
    q.skating_ratio = skating.iter().filter(|s| **s).count() as f64 / (t - 1) as f64;
    q.dart_skate = fps * dart / ((t - 1) * feet.len().max(1)) as f64;
    // Penetration.
    let pen: Vec<f64> = (0..t).map(|f| (0..nj).map(|j| -at(f, j)[2]).fold(0.0, f64::max)).collect();
    q.penetration_mean = pen.iter().sum::<f64>() / t as f64;
    q.penetration_max = pen.iter().copied().fold(0.0, f64::max);
    q.lowest_mean = (0..t).map(|f| (0..nj).map(|j| at(f, j)[2]).fold(f64::INFINITY, f64::min)).sum::<f64>() / t as f64;
    // Speed.
    let path: f64 = (1..t)
        .map(|f| {
            let (a, b) = (at(f - 1, pelvis), at(f, pelvis));
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        })
        .sum();
    q.speed = path / ((t - 1) as f64 / fps);
    // Seams (step f → f + 1 crosses one when f + 1 is a primitive's first frame) and jerk, the mean over every
    // third difference, which the seam split sums anyway.
    let seam = |f: usize| f + 1 >= SEAM_FIRST && (f + 1 - SEAM_FIRST).is_multiple_of(SEAM_STRIDE);
    let norm = |d: [f64; 3]| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let (mut sum, mut count) = ([0.0; 4], [0usize; 4]);
    for f in 0..t - 1 {
        let v: f64 = (0..nj).map(|j| norm(std::array::from_fn(|c| at(f + 1, j)[c] - at(f, j)[c]))).sum::<f64>() / nj as f64;
        let k = if seam(f) { 0 } else { 1 };
        (sum[k], count[k]) = (sum[k] + v * fps, count[k] + 1);
        if f + 3 < t {
            let jerk: f64 = (0..nj)
                .map(|j| norm(std::array::from_fn(|c| at(f + 3, j)[c] - 3.0 * at(f + 2, j)[c] + 3.0 * at(f + 1, j)[c] - at(f, j)[c])))
                .sum::<f64>()
                / nj as f64;
            let k = if seam(f) || seam(f + 1) || seam(f + 2) { 2 } else { 3 };
            (sum[k], count[k]) = (sum[k] + jerk * fps.powi(3), count[k] + 1);
        }
    }
    let avg = |k: usize| if count[k] == 0 { 0.0 } else { sum[k] / count[k] as f64 };
    (q.seam_speed, q.within_speed, q.seam_jerk, q.interior_jerk) = (avg(0), avg(1), avg(2), avg(3));
    if count[2] + count[3] > 0 {
        q.jerk = (sum[2] + sum[3]) / (count[2] + count[3]) as f64;
    }
    q.pelvis_min = (0..t).map(|f| at(f, pelvis)[2]).fold(f64::INFINITY, f64::min);
    q.pelvis_max = (0..t).map(|f| at(f, pelvis)[2]).fold(f64::NEG_INFINITY, f64::max);
    q
}

/// MDM's contact rule: a foot joint slower than this (horizontal, m/s) is planted.
pub const PLANTED_SPEED: f64 = 0.2;

/// Foot figures of one primitive's future (see the module notes).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PrimitiveFeet {
    pub planted: f64,
    pub foot_speed: f64,
    pub pelvis_speed: f64,
    /// Mean joint speed (3D, all joints) from the history's last frame to the future's first: the seam step.
    pub seam_speed: f64,
    /// Mean joint speed between consecutive future frames.
    pub joint_speed: f64,
}

/// Mean 3D speed of all joints from feature row `a` to row `b` (both `layout.width()` wide).
fn joint_step(a: &[f64], b: &[f64], layout: crate::geometry::Layout, fps: f64) -> f64 {
    let (ja, jb) = (&a[layout.joints_pos()], &b[layout.joints_pos()]);
    let sum: f64 = ja
        .chunks_exact(3)
        .zip(jb.chunks_exact(3))
        .map(|(p, q)| ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt())
        .sum();
    sum / layout.joints as f64 * fps
}

/// [`PrimitiveFeet`] of `features` (`[F, layout.width()]`, denormalised) at `fps` after the history row `last` (the
/// history's last frame, in the same canonical frame); `feet` are joint indices.
pub fn primitive_feet(last: &[f64], features: &[f64], layout: crate::geometry::Layout, feet: &[usize], fps: f64) -> PrimitiveFeet {
    let w = layout.width();
    let frames = features.len() / w;
    if frames < 2 || feet.is_empty() || last.len() != w {
        return PrimitiveFeet::default();
    }
    let at = |f: usize, j: usize| {
        let i = f * w + layout.joints_pos().start + 3 * j;
        (features[i], features[i + 1])
    };
    let row = |f: usize| &features[f * w..(f + 1) * w];
    let joint_speed = (0..frames - 1).map(|t| joint_step(row(t), row(t + 1), layout, fps)).sum::<f64>() / (frames - 1) as f64;
    let (mut planted, mut speed) = (0usize, 0.0);
    for t in 0..frames - 1 {
        for &j in feet {
            let (a, b) = (at(t, j), at(t + 1, j));
            let v = (b.0 - a.0).hypot(b.1 - a.1) * fps;
            planted += (v < PLANTED_SPEED) as usize;
            speed += v;
        }
    }
    let n = ((frames - 1) * feet.len()) as f64;
    let (p0, p1) = (at(0, 0), at(frames - 1, 0));
    PrimitiveFeet {
        planted: planted as f64 / n,
        foot_speed: speed / n,
        pelvis_speed: (p1.0 - p0.0).hypot(p1.1 - p0.1) * fps / (frames - 1) as f64,
        seam_speed: joint_step(last, row(0), layout, fps),
        joint_speed,
    }
}

/// The mean of several primitives' foot figures.
pub fn mean_feet(ps: &[PrimitiveFeet]) -> PrimitiveFeet {
    let n = ps.len().max(1) as f64;
    let w = |f: fn(&PrimitiveFeet) -> f64| ps.iter().map(f).sum::<f64>() / n;
    PrimitiveFeet {
        planted: w(|p| p.planted),
        foot_speed: w(|p| p.foot_speed),
        pelvis_speed: w(|p| p.pelvis_speed),
        seam_speed: w(|p| p.seam_speed),
        joint_speed: w(|p| p.joint_speed),
    }
}

/// The mean of several figures, weighted by frame count.
pub fn mean(qs: &[Quality]) -> Quality {
    let total: usize = qs.iter().map(|q| q.frames).sum();
    let w = |f: fn(&Quality) -> f64| qs.iter().map(|q| f(q) * q.frames as f64).sum::<f64>() / total.max(1) as f64;
    Quality {
        skating_ratio: w(|q| q.skating_ratio),
        dart_skate: w(|q| q.dart_skate),
        penetration_mean: w(|q| q.penetration_mean),
        penetration_max: qs.iter().map(|q| q.penetration_max).fold(0.0, f64::max),
        lowest_mean: w(|q| q.lowest_mean),
        jerk: w(|q| q.jerk),
        speed: w(|q| q.speed),
        pelvis_min: qs.iter().map(|q| q.pelvis_min).fold(f64::INFINITY, f64::min),
        pelvis_max: qs.iter().map(|q| q.pelvis_max).fold(f64::NEG_INFINITY, f64::max),
        seam_speed: w(|q| q.seam_speed),
        within_speed: w(|q| q.within_speed),
        seam_jerk: w(|q| q.seam_jerk),
        interior_jerk: w(|q| q.interior_jerk),
        frames: total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sliding_planted_foot_skates_and_lifted_one_does_not() {
        // Two joints: pelvis at 0.9 m moving 1 m/s, one foot on the floor sliding with it (skating) for 30 frames.
        let fps = 30.0;
        let mut j = Vec::new();
        for f in 0..30 {
            let x = f as f64 / fps;
            j.push([x, 0.0, 0.9]);
            j.push([x, 0.0, 0.0]);
        }
        let q = quality(&j, 2, fps, &[1], &[0.0], 0);
        assert!((q.skating_ratio - 1.0).abs() < 1e-12 && (q.speed - 1.0).abs() < 1e-9 && q.jerk < 1e-9, "{q:?}");
        // Lift the foot 10 cm: no contact, no skating; DART's weight is 0 above 3 cm.
        for f in 0..30 {
            j[2 * f + 1][2] = 0.1;
        }
        let q = quality(&j, 2, fps, &[1], &[0.0], 0);
        assert_eq!((q.skating_ratio, q.dart_skate), (0.0, 0.0));
        assert!((q.lowest_mean - 0.1).abs() < 1e-12);
        // Sink it 2 cm below the floor: penetration.
        for f in 0..30 {
            j[2 * f + 1][2] = -0.02;
        }
        let q = quality(&j, 2, fps, &[1], &[0.0], 0);
        assert!((q.penetration_mean - 0.02).abs() < 1e-12 && (q.penetration_max - 0.02).abs() < 1e-12);
        // Steady motion has no seams to see; a 3 cm jump of both joints at every primitive start doubles the speed
        // across seams (1 m/s + 0.9 m/s) and puts all the jerk on the third differences that span them.
        let q = quality(&j, 2, fps, &[1], &[0.0], 0);
        assert!((q.seam_speed - 1.0).abs() < 1e-9 && (q.within_speed - 1.0).abs() < 1e-9 && q.seam_jerk < 1e-6, "{q:?}");
        for f in 0..30 {
            let jumps = if f >= SEAM_FIRST { (f - SEAM_FIRST) / SEAM_STRIDE + 1 } else { 0 };
            for k in 0..2 {
                j[2 * f + k][0] += 0.03 * jumps as f64;
            }
        }
        let q = quality(&j, 2, fps, &[1], &[0.0], 0);
        assert!((q.seam_speed - 1.9).abs() < 1e-9 && (q.within_speed - 1.0).abs() < 1e-9, "{q:?}");
        assert!(q.seam_jerk > 100.0 && q.interior_jerk < 1e-6, "{q:?}");
    }

    #[test]
    fn primitive_feet_counts_planted_steps_and_speeds() {
        // 8 frames: the pelvis walks 1 m/s; foot 10 stands for 4 frames, then swings 6 cm a frame (1.8 m/s).
        let layout = crate::geometry::Layout::DART;
        let w = layout.width();
        let mut f = vec![0.0f64; 8 * w];
        for t in 0..8 {
            f[t * w + layout.joints_pos().start] = t as f64 / 30.0;
            f[t * w + layout.joints_pos().start + 30] = if t < 4 { 0.0 } else { 0.06 * (t - 3) as f64 };
        }
        // The history's last frame: every joint 3 cm behind the first future frame (0.9 m/s).
        let mut last = f[..w].to_vec();
        last[layout.joints_pos()].iter_mut().step_by(3).for_each(|x| *x -= 0.03);
        let p = primitive_feet(&last, &f, layout, &[10], 30.0);
        assert!((p.planted - 3.0 / 7.0).abs() < 1e-12, "{p:?}");
        assert!((p.seam_speed - 0.9).abs() < 1e-9, "{p:?}");
        assert!((p.joint_speed - (7.0 * 1.0 + 4.0 * 1.8) / 7.0 / 22.0).abs() < 1e-9, "{p:?}");
        assert!((p.foot_speed - 4.0 * 1.8 / 7.0).abs() < 1e-9 && (p.pelvis_speed - 1.0).abs() < 1e-9, "{p:?}");
    }
}
