//! Similarity transforms `p' = s R p + t` applied to whole clouds.
//!
//! A Gaussian with centre `μ`, rotation `Q` and scales `σ` becomes centre `sRμ + t`, rotation `R Q` and scales
//! `sσ` (so `Σ' = s² R Σ Rᵀ`). View-dependent colour is a function on directions; in the new frame the direction
//! `R d` must give the colour `d` gave, so SH bands 1..3 rotate with [`crate::sh::ShRotation`].

use crate::cloud::GaussianCloud;
use crate::sh::ShRotation;
use glam::{DMat3, DMat4, DQuat, DVec3, DVec4};

/// A signed coordinate axis written `x`, `+x`, `-x`, ... `-z` (case-insensitive) as a unit vector.
pub fn parse_signed_axis(s: &str) -> Option<DVec3> {
    Some(match s.trim().to_ascii_lowercase().as_str() {
        "x" | "+x" => DVec3::X,
        "-x" => -DVec3::X,
        "y" | "+y" => DVec3::Y,
        "-y" => -DVec3::Y,
        "z" | "+z" => DVec3::Z,
        "-z" => -DVec3::Z,
        _ => return None,
    })
}

/// A similarity: rotation (proper, orthonormal), uniform scale > 0, translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub rotation: DQuat,
    pub scale: f64,
    pub translation: DVec3,
}

/// Why a 4x4 matrix is not a similarity.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimilarityError {
    #[error("matrix holds non-finite values")]
    NonFinite,
    #[error("last row is not [0, 0, 0, 1]")]
    NotAffine,
    #[error("linear part has determinant {0:.3e} (a similarity needs a positive one)")]
    BadDeterminant(f64),
    #[error("linear part is not a rotation times a uniform scale (deviation {0:.2e})")]
    NotConformal(f64),
}

impl Default for Similarity {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Similarity {
    pub const IDENTITY: Self = Self { rotation: DQuat::IDENTITY, scale: 1.0, translation: DVec3::ZERO };

    pub fn new(rotation: DQuat, scale: f64, translation: DVec3) -> Self {
        Self { rotation: rotation.normalize(), scale, translation }
    }

    pub fn rotation_matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }

    pub fn apply_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p * self.scale + self.translation
    }

    /// `self` after `first`: `(self ∘ first)(p) = self(first(p))`.
    pub fn compose(&self, first: &Similarity) -> Similarity {
        Similarity {
            rotation: (self.rotation * first.rotation).normalize(),
            scale: self.scale * first.scale,
            translation: self.apply_point(first.translation),
        }
    }

    pub fn inverse(&self) -> Similarity {
        let inv_rot = self.rotation.conjugate();
        let inv_scale = 1.0 / self.scale;
        Similarity { rotation: inv_rot, scale: inv_scale, translation: -(inv_rot * self.translation) * inv_scale }
    }

    /// Row-major 4x4 matrix `M` with `p' = M · [p, 1]`.
    pub fn to_row_major(&self) -> [f64; 16] {
        let m = DMat4::from_scale_rotation_translation(DVec3::splat(self.scale), self.rotation, self.translation);
        m.transpose().to_cols_array()
    }

    /// Parse a row-major 4x4 matrix, checking that it is a similarity within `1e-6` relative.
    pub fn from_row_major(m: &[f64; 16]) -> Result<Similarity, SimilarityError> {
        if !m.iter().all(|v| v.is_finite()) {
            return Err(SimilarityError::NonFinite);
        }
        let mat = DMat4::from_cols_array(m).transpose();
        if (mat.row(3) - DVec4::new(0.0, 0.0, 0.0, 1.0)).abs().max_element() > 1e-12 {
            return Err(SimilarityError::NotAffine);
        }
        let lin = DMat3::from_mat4(mat);
        let det = lin.determinant();
        if det <= 0.0 {
            return Err(SimilarityError::BadDeterminant(det));
        }
        let scale = det.cbrt();
        let rot = lin * (1.0 / scale);
        let dev = (rot.transpose() * rot - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if dev > 1e-6 {
            return Err(SimilarityError::NotConformal(dev));
        }
        Ok(Similarity { rotation: DQuat::from_mat3(&rot).normalize(), scale, translation: mat.col(3).truncate() })
    }

    /// Apply to every Gaussian of `cloud`: centres, rotations, log-scales and SH bands 1..3.
    pub fn apply_to_cloud(&self, cloud: &mut GaussianCloud) {
        self.apply_to_geometry(&mut cloud.positions, &mut cloud.rotations, &mut cloud.log_scales);
        let degree = cloud.sh_degree;
        self.rotate_sh(&mut cloud.sh, degree);
    }

    /// Apply to centres, rotations (unit w,x,y,z; the result keeps w ≥ 0) and log-scales of Gaussians held in
    /// separate arrays (e.g. one frame of a track).
    pub fn apply_to_geometry(&self, positions: &mut [[f32; 3]], rotations: &mut [[f32; 4]], log_scales: &mut [[f32; 3]]) {
        let rot = self.rotation;
        let log_s = self.scale.ln() as f32;
        for p in positions {
            *p = self.apply_point(DVec3::from(p.map(f64::from))).as_vec3().to_array();
        }
        for q in rotations {
            let local = DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64);
            let r = (rot * local).normalize();
            let mut out = [r.w as f32, r.x as f32, r.y as f32, r.z as f32];
            // Keep the sign convention w >= 0 so equal rotations compare equal.
            if out[0] < 0.0 {
                out = out.map(|v| -v);
            }
            *q = out;
        }
        if log_s != 0.0 {
            for s in log_scales {
                *s = s.map(|v| v + log_s);
            }
        }
    }

    /// Turn SH coefficients `[N, K, 3]` of `degree` by this transform's rotation (bands 1..3; band 0 is unchanged).
    pub fn rotate_sh(&self, sh: &mut [f32], degree: u8) {
        if degree == 0 {
            return;
        }
        let shr = ShRotation::new(self.rotation_matrix());
        let k3 = crate::sh::coeff_count(degree) * 3;
        for block in sh.chunks_exact_mut(k3) {
            shr.apply(block, degree);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sh;

    fn test_cloud() -> GaussianCloud {
        let mut c = GaussianCloud::with_capacity(3, 3);
        for i in 0..3 {
            let f = i as f32;
            let shv: Vec<f32> = (0..48).map(|k| ((k as f32 + f) * 0.71).sin() * 0.5).collect();
            c.push([f, 2.0 - f, 0.5 * f], [0.9, 0.1 * f, 0.3, -0.2], [-2.0, -1.5, -3.0 + f], 0.3 * f, &shv);
        }
        c.normalise_rotations();
        c
    }

    #[test]
    fn matrix_round_trip_and_inverse() {
        let s = Similarity::new(DQuat::from_rotation_x(-1.2) * DQuat::from_rotation_z(0.4), 3.7, DVec3::new(1.0, -2.0, 0.5));
        let back = Similarity::from_row_major(&s.to_row_major()).unwrap();
        assert!((back.scale - 3.7).abs() < 1e-12);
        let p = DVec3::new(0.3, 0.2, -0.9);
        assert!((back.apply_point(p) - s.apply_point(p)).length() < 1e-12);
        assert!((s.inverse().apply_point(s.apply_point(p)) - p).length() < 1e-12);
        let shear = [1.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        assert!(matches!(Similarity::from_row_major(&shear), Err(SimilarityError::NotConformal(_))));
    }

    #[test]
    fn transformed_cloud_keeps_covariances_and_view_dependent_colour() {
        let orig = test_cloud();
        let s = Similarity::new(DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 2.1), 2.5, DVec3::new(4.0, 0.0, -1.0));
        let mut moved = orig.clone();
        s.apply_to_cloud(&mut moved);
        let r = s.rotation_matrix();
        for i in 0..orig.len() {
            let cov = |c: &GaussianCloud| {
                let q = c.rotations[i];
                let rq = DMat3::from_quat(DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64));
                let sc = DMat3::from_diagonal(DVec3::from(c.scale(i).map(f64::from)));
                let l = rq * sc;
                l * l.transpose()
            };
            let expect = r * cov(&orig) * r.transpose() * (s.scale * s.scale);
            let got = cov(&moved);
            let err = (expect - got).to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(err < 1e-5 * expect.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs())), "covariance error {err}");
            let camera = DVec3::new(-3.0, 5.0, 2.0);
            let mu = DVec3::from(orig.positions[i].map(f64::from));
            let d = (mu - camera).normalize();
            let before = sh::eval_colour(orig.sh_of(i), 3, d.to_array());
            let mu2 = DVec3::from(moved.positions[i].map(f64::from));
            let d2 = (mu2 - s.apply_point(camera)).normalize();
            let after = sh::eval_colour(moved.sh_of(i), 3, d2.to_array());
            for ch in 0..3 {
                assert!((before[ch] - after[ch]).abs() < 1e-4, "{before:?} vs {after:?}");
            }
        }
    }
}
