//! Linear blend skinning of Gaussians.
//!
//! With per-joint rest-to-posed transforms `(R_j, t_j)` and a Gaussian's weights `w_j`, the blended map is affine:
//! `x ↦ A x + t`, `A = Σ w_j R_j`, `t = Σ w_j t_j`. It maps the Gaussian `N(μ, Σ)` exactly to `N(Aμ + t, AΣAᵀ)`.
//! `Σ' = AΣAᵀ` is re-factored as `V diag(σ'²) Vᵀ`: the eigen-solve starts from the predicted frame `P`
//! (`A·R(q)` orthonormalised), so a few Jacobi rotations converge and each output axis stays the one it came from
//! (scales do not swap between axes from frame to frame); `V` gets determinant +1 and the quaternion `w ≥ 0`.
//! Where the blend is a rotation (rigid bones) this reduces to `q' = q_A ⊗ q` with unchanged scales.

use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

/// Up to four bones per Gaussian, weights renormalised to sum to 1 (unused slots have weight 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SkinBinding {
    pub joints: [u16; 4],
    pub weights: [f32; 4],
}

impl SkinBinding {
    /// Keep the four largest weights of a dense per-joint row and renormalise.
    pub fn from_dense(row: &[f64]) -> SkinBinding {
        let mut idx: Vec<usize> = (0..row.len()).collect();
        idx.sort_by(|&a, &b| row[b].total_cmp(&row[a]).then(a.cmp(&b)));
        let mut out = SkinBinding::default();
        let total: f64 = idx.iter().take(4).map(|&i| row[i].max(0.0)).sum();
        for (slot, &i) in idx.iter().take(4).enumerate() {
            out.joints[slot] = i as u16;
            out.weights[slot] = if total > 0.0 {
                (row[i].max(0.0) / total) as f32
            } else if slot == 0 {
                1.0
            } else {
                0.0
            };
        }
        out
    }
}

fn quat_wxyz_to_mat(q: [f32; 4]) -> DMat3 {
    DMat3::from_quat(DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64).normalize())
}

fn orthonormalise(m: DMat3) -> DMat3 {
    let x = m.x_axis.normalize_or(DVec3::X);
    let y = (m.y_axis - x * x.dot(m.y_axis)).normalize_or(x.any_orthonormal_vector());
    let z = x.cross(y);
    DMat3::from_cols(x, y, z)
}

/// Jacobi eigen-decomposition of a symmetric 3x3 `d`, starting from (nearly) diagonal: returns `(eigenvalues, J)`
/// with `d = J diag(λ) Jᵀ`, columns of `J` in the order of `d`'s axes.
fn jacobi(mut d: [[f64; 3]; 3]) -> ([f64; 3], DMat3) {
    let mut j = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = d[0][0].abs() + d[1][1].abs() + d[2][2].abs();
    for _sweep in 0..12 {
        let off = d[0][1].abs() + d[0][2].abs() + d[1][2].abs();
        if off <= 1e-15 * scale {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if d[p][q].abs() <= 1e-300 {
                continue;
            }
            let theta = (d[q][q] - d[p][p]) / (2.0 * d[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // d ← Gᵀ d G with the rotation G in the (p, q) plane.
            for row in &mut d {
                let (dkp, dkq) = (row[p], row[q]);
                row[p] = c * dkp - s * dkq;
                row[q] = s * dkp + c * dkq;
            }
            let (rp, rq) = (d[p], d[q]);
            for k in 0..3 {
                d[p][k] = c * rp[k] - s * rq[k];
                d[q][k] = s * rp[k] + c * rq[k];
            }
            for row in &mut j {
                let (jp, jq) = (row[p], row[q]);
                row[p] = c * jp - s * jq;
                row[q] = s * jp + c * jq;
            }
        }
    }
    let jm = DMat3::from_cols(
        DVec3::new(j[0][0], j[1][0], j[2][0]),
        DVec3::new(j[0][1], j[1][1], j[2][1]),
        DVec3::new(j[0][2], j[1][2], j[2][2]),
    );
    ([d[0][0], d[1][1], d[2][2]], jm)
}

/// Pose one Gaussian under the blended affine map `(a, t)`: new centre, unit quaternion (w,x,y,z, w ≥ 0), log-scales.
pub fn pose_gaussian(a: DMat3, t: DVec3, mean: [f32; 3], rotation: [f32; 4], log_scale: [f32; 3]) -> ([f32; 3], [f32; 4], [f32; 3]) {
    let mu = a * DVec3::new(mean[0] as f64, mean[1] as f64, mean[2] as f64) + t;
    let rq = quat_wxyz_to_mat(rotation);
    let s = DVec3::new(log_scale[0] as f64, log_scale[1] as f64, log_scale[2] as f64).exp();
    let ar = a * rq;
    let rigid_dev = (a.transpose() * a - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (frame, scales) = if rigid_dev < 1e-9 && a.determinant() > 0.0 {
        (ar, s)
    } else {
        // Σ' = (A R S)(A R S)ᵀ expressed in the predicted frame P, then diagonalised.
        let p = orthonormalise(ar);
        let m = p.transpose() * ar * DMat3::from_diagonal(s);
        let sig = m * m.transpose();
        let d = [
            [sig.x_axis.x, sig.y_axis.x, sig.z_axis.x],
            [sig.x_axis.y, sig.y_axis.y, sig.z_axis.y],
            [sig.x_axis.z, sig.y_axis.z, sig.z_axis.z],
        ];
        let (lambda, jm) = jacobi(d);
        let mut v = p * jm;
        if v.determinant() < 0.0 {
            v.z_axis = -v.z_axis;
        }
        (v, DVec3::new(lambda[0].max(1e-300).sqrt(), lambda[1].max(1e-300).sqrt(), lambda[2].max(1e-300).sqrt()))
    };
    let q = DQuat::from_mat3(&orthonormalise(frame)).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    (
        [mu.x as f32, mu.y as f32, mu.z as f32],
        [q.w as f32, q.x as f32, q.y as f32, q.z as f32],
        [scales.x.ln() as f32, scales.y.ln() as f32, scales.z.ln() as f32],
    )
}

/// The blended affine map `(Σ w_j R_j, Σ w_j t_j)` of one binding.
#[inline(always)]
pub fn blend(b: &SkinBinding, transforms: &[(DMat3, DVec3)]) -> (DMat3, DVec3) {
    let (mut a, mut t) = (DMat3::ZERO, DVec3::ZERO);
    for k in 0..4 {
        let w = b.weights[k] as f64;
        if w != 0.0 {
            let (rj, tj) = transforms[b.joints[k] as usize];
            a += rj * w;
            t += tj * w;
        }
    }
    (a, t)
}

/// Pose a run of Gaussians, `LANES` at a time through the SIMD-friendly f32 kernel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pose_run(
    means: &[[f32; 3]],
    rotations: &[[f32; 4]],
    log_scales: &[[f32; 3]],
    skin: &[SkinBinding],
    transforms: &[(DMat3, DVec3)],
    out_means: &mut [[f32; 3]],
    out_rotations: &mut [[f32; 4]],
    out_log_scales: &mut [[f32; 3]],
) {
    use crate::lbs_lanes::{LANES, gather, pose_lanes};
    let mut blended = [(DMat3::IDENTITY, DVec3::ZERO); LANES];
    let n = means.len();
    let mut start = 0;
    while start < n {
        let m = LANES.min(n - start);
        for l in 0..m {
            blended[l] = blend(&skin[start + l], transforms);
        }
        let g = gather(&blended[..m], &means[start..start + m], &rotations[start..start + m], &log_scales[start..start + m]);
        let p = pose_lanes(&g);
        for l in 0..m {
            out_means[start + l] = [p.mean[0][l], p.mean[1][l], p.mean[2][l]];
            out_rotations[start + l] = [p.q[0][l], p.q[1][l], p.q[2][l], p.q[3][l]];
            out_log_scales[start + l] = [p.log_s[0][l], p.log_s[1][l], p.log_s[2][l]];
        }
        start += m;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn pose_run_avx2(
    means: &[[f32; 3]],
    rotations: &[[f32; 4]],
    log_scales: &[[f32; 3]],
    skin: &[SkinBinding],
    transforms: &[(DMat3, DVec3)],
    out_means: &mut [[f32; 3]],
    out_rotations: &mut [[f32; 4]],
    out_log_scales: &mut [[f32; 3]],
) {
    pose_run(means, rotations, log_scales, skin, transforms, out_means, out_rotations, out_log_scales)
}

/// Pose every Gaussian (in parallel) with per-joint transforms `(R_j, t_j)`; writes into the output slices.
/// Runs the f32 lane kernel of [`crate::lbs_lanes`] (compiled for AVX2 + FMA where the CPU has them); its results
/// agree with [`pose_gaussian`] to f32 precision.
#[allow(clippy::too_many_arguments)]
pub fn pose_gaussians(
    means: &[[f32; 3]],
    rotations: &[[f32; 4]],
    log_scales: &[[f32; 3]],
    skin: &[SkinBinding],
    transforms: &[(DMat3, DVec3)],
    out_means: &mut [[f32; 3]],
    out_rotations: &mut [[f32; 4]],
    out_log_scales: &mut [[f32; 3]],
) {
    const CHUNK: usize = 1024;
    #[cfg(target_arch = "x86_64")]
    let avx2 = gs_core::cpu::isa() >= gs_core::cpu::Isa::Avx2;
    out_means
        .par_chunks_mut(CHUNK)
        .zip(out_rotations.par_chunks_mut(CHUNK))
        .zip(out_log_scales.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(c, ((m, r), s))| {
            let range = c * CHUNK..c * CHUNK + m.len();
            let (mi, ri, si, sk) = (&means[range.clone()], &rotations[range.clone()], &log_scales[range.clone()], &skin[range]);
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: `gs_core::cpu::isa` found AVX2 and FMA (checked above).
                unsafe { pose_run_avx2(mi, ri, si, sk, transforms, m, r, s) };
                return;
            }
            pose_run(mi, ri, si, sk, transforms, m, r, s);
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cov(q: [f32; 4], ls: [f32; 3]) -> DMat3 {
        let r = quat_wxyz_to_mat(q);
        let s = DMat3::from_diagonal(DVec3::new(ls[0] as f64, ls[1] as f64, ls[2] as f64).exp());
        r * s * s * r.transpose()
    }

    fn max_abs(m: DMat3) -> f64 {
        m.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()))
    }

    #[test]
    fn blended_maps_give_the_exact_covariance_and_rigid_maps_keep_scales() {
        let q0 = {
            let q = DQuat::from_axis_angle(DVec3::new(0.3, -1.0, 0.5).normalize(), 0.9);
            [q.w as f32, q.x as f32, q.y as f32, q.z as f32]
        };
        let ls = [-2.0f32, -3.0, -4.5];
        // A blend of two rotations (shears and shrinks).
        let r1 = DMat3::from_axis_angle(DVec3::Z, 0.0);
        let r2 = DMat3::from_axis_angle(DVec3::new(1.0, 1.0, 0.0).normalize(), 1.2);
        let a = r1 * 0.4 + r2 * 0.6;
        let (_, q, s) = pose_gaussian(a, DVec3::ZERO, [0.0; 3], q0, ls);
        let want = a * cov(q0, ls) * a.transpose();
        let got = cov(q, s);
        assert!(max_abs(want - got) < 1e-6 * max_abs(want), "{:?} vs {:?}", want, got);
        let n: f32 = q.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-6 && q[0] >= 0.0);
        // Rigid: scales unchanged, rotation composed.
        let (_, q2, s2) = pose_gaussian(r2, DVec3::new(1.0, 2.0, 3.0), [0.0; 3], q0, ls);
        assert!(s2.iter().zip(&ls).all(|(a, b)| (a - b).abs() < 1e-6));
        assert!(max_abs(r2 * cov(q0, ls) * r2.transpose() - cov(q2, s2)) < 1e-7);
    }

    #[test]
    fn the_lane_kernel_agrees_with_the_f64_reference() {
        let mut seed = 42u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let n = 203; // not a multiple of the lane count
        let transforms: Vec<(DMat3, DVec3)> = (0..6)
            .map(|_| (DMat3::from_axis_angle(DVec3::new(rnd(), rnd(), rnd()).normalize(), rnd() * 3.0), DVec3::new(rnd(), rnd(), rnd())))
            .collect();
        let means: Vec<[f32; 3]> = (0..n).map(|_| [rnd() as f32, rnd() as f32, rnd() as f32]).collect();
        let rotations: Vec<[f32; 4]> = (0..n)
            .map(|_| {
                let q = DQuat::from_axis_angle(DVec3::new(rnd(), rnd(), rnd()).normalize(), rnd() * 6.0);
                [q.w as f32, q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        // Distinct scales, and flat discs with two equal ones.
        let log_scales: Vec<[f32; 3]> = (0..n).map(|i| if i % 2 == 0 { [-3.0, -3.5, -5.0] } else { [-3.0, -3.0, -6.0] }).collect();
        let skin: Vec<SkinBinding> =
            (0..n).map(|i| SkinBinding::from_dense(&[(i % 3) as f64 + 0.2, 1.0, 0.0, 0.5 * (i % 2) as f64, 0.0, 0.1])).collect();
        let (mut m, mut r, mut s) = (vec![[0.0; 3]; n], vec![[0.0; 4]; n], vec![[0.0; 3]; n]);
        pose_gaussians(&means, &rotations, &log_scales, &skin, &transforms, &mut m, &mut r, &mut s);
        for i in 0..n {
            let (a, t) = blend(&skin[i], &transforms);
            let (m64, q64, s64) = pose_gaussian(a, t, means[i], rotations[i], log_scales[i]);
            let want = cov(q64, s64);
            let got = cov(r[i], s[i]);
            let scale = max_abs(want);
            assert!(max_abs(want - got) < 2e-5 * scale, "Gaussian {i}: covariance differs by {}", max_abs(want - got) / scale);
            for c in 0..3 {
                assert!((m[i][c] - m64[c]).abs() < 1e-5);
            }
            let n2: f32 = r[i].iter().map(|v| v * v).sum();
            assert!((n2 - 1.0).abs() < 1e-5 && r[i][0] >= 0.0);
        }
    }

    #[test]
    fn jacobi_diagonalises() {
        let m = DMat3::from_cols(DVec3::new(4.0, 1.0, 0.5), DVec3::new(1.0, 3.0, 0.2), DVec3::new(0.5, 0.2, 1.0));
        let d = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 1.0]];
        let (l, j) = jacobi(d);
        let back = j * DMat3::from_diagonal(DVec3::from(l)) * j.transpose();
        assert!(max_abs(back - m) < 1e-12);
    }
}
