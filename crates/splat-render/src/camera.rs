//! Pinhole cameras in the OpenCV convention: camera x right, y down, z forward; `world_to_camera` maps world points
//! into that frame (`p_cam = R p_world + t`). Pixel `(i, j)` has its centre at `(i + 0.5, j + 0.5)`, and the
//! principal point `(cx, cy)` is in the same pixel coordinates (so a centred camera has `cx = W/2`), as in gsplat
//! and COLMAP.

use crate::RenderError;
use glam::{DMat3, DMat4, DVec3};

/// The largest image side accepted (a 16k frame is already 1 GiB of f32 RGBA).
pub const MAX_SIDE: u32 = 16384;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// A centred pinhole with the given vertical field of view in degrees.
    pub fn from_fov_y(width: u32, height: u32, fov_y_deg: f64) -> Intrinsics {
        let f = 0.5 * height as f64 / (0.5 * fov_y_deg.to_radians()).tan();
        Intrinsics { fx: f, fy: f, cx: width as f64 / 2.0, cy: height as f64 / 2.0, width, height }
    }

    /// The same camera at another resolution (focal lengths and principal point scale with the image).
    pub fn resized(&self, width: u32, height: u32) -> Intrinsics {
        let (sx, sy) = (width as f64 / self.width as f64, height as f64 / self.height as f64);
        Intrinsics { fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, width, height }
    }

    pub fn validate(&self) -> Result<(), RenderError> {
        if self.width == 0 || self.height == 0 || self.width > MAX_SIDE || self.height > MAX_SIDE {
            return Err(RenderError::ImageSize { width: self.width as u64, height: self.height as u64 });
        }
        let vals = [self.fx, self.fy, self.cx, self.cy];
        if !vals.iter().all(|v| v.is_finite()) || self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(RenderError::InvalidCamera(format!(
                "intrinsics fx={} fy={} cx={} cy={} (focal lengths must be positive and all values finite)",
                self.fx, self.fy, self.cx, self.cy
            )));
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Rigid world-to-camera transform (OpenCV axes).
    pub world_to_camera: DMat4,
    pub intrinsics: Intrinsics,
}

impl Camera {
    /// Build from a rotation and translation (`p_cam = R p + t`), checking that `R` is a rotation.
    pub fn new(rotation: DMat3, translation: DVec3, intrinsics: Intrinsics) -> Result<Camera, RenderError> {
        let mut m = DMat4::from_mat3(rotation);
        m.w_axis = translation.extend(1.0);
        Camera::from_matrix(m, intrinsics)
    }

    /// Build from a 4x4 world-to-camera matrix, checking it is finite and rigid.
    pub fn from_matrix(world_to_camera: DMat4, intrinsics: Intrinsics) -> Result<Camera, RenderError> {
        intrinsics.validate()?;
        let cols = world_to_camera.to_cols_array();
        if !cols.iter().all(|v| v.is_finite()) {
            return Err(RenderError::InvalidCamera("the view matrix holds non-finite values".into()));
        }
        let r = DMat3::from_mat4(world_to_camera);
        let dev = (r * r.transpose() - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if dev > 1e-4 || r.determinant() < 0.0 {
            return Err(RenderError::InvalidCamera(format!(
                "the view matrix's rotation is not orthonormal with determinant +1 (deviation {dev:.1e}, det {:.4})",
                r.determinant()
            )));
        }
        let row3 = world_to_camera.row(3);
        if (row3 - glam::DVec4::new(0.0, 0.0, 0.0, 1.0)).abs().max_element() > 1e-9 {
            return Err(RenderError::InvalidCamera("the view matrix's last row is not [0, 0, 0, 1]".into()));
        }
        Ok(Camera { world_to_camera, intrinsics })
    }

    /// A camera at `eye` looking at `target`, with `up` (world) appearing upwards in the image.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3, intrinsics: Intrinsics) -> Result<Camera, RenderError> {
        let forward = target - eye;
        if !(eye.is_finite() && target.is_finite() && up.is_finite()) || forward.length() < 1e-12 {
            return Err(RenderError::InvalidCamera(format!("look-at from {eye} to {target} has no direction")));
        }
        let z = forward.normalize();
        let x = z.cross(up);
        if x.length() < 1e-9 * up.length().max(1e-300) {
            return Err(RenderError::InvalidCamera(format!("the view direction {z} is parallel to the up vector {up}")));
        }
        let x = x.normalize();
        let y = z.cross(x);
        let r = DMat3::from_cols(x, y, z).transpose();
        Camera::new(r, -(r * eye), intrinsics)
    }

    pub fn rotation(&self) -> DMat3 {
        DMat3::from_mat4(self.world_to_camera)
    }

    pub fn translation(&self) -> DVec3 {
        self.world_to_camera.w_axis.truncate()
    }

    /// The camera centre in world coordinates.
    pub fn position(&self) -> DVec3 {
        -(self.rotation().transpose() * self.translation())
    }

    /// Pixel coordinates of a world point, and its depth (`None` behind the camera).
    pub fn project(&self, p: DVec3) -> Option<(f64, f64, f64)> {
        let c = self.rotation() * p + self.translation();
        if c.z <= 0.0 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_puts_the_target_in_the_centre_and_up_upwards() {
        let k = Intrinsics::from_fov_y(200, 100, 60.0);
        let cam = Camera::look_at(DVec3::new(5.0, 1.0, 2.0), DVec3::new(0.0, 0.0, 1.0), DVec3::Z, k).unwrap();
        let (u, v, d) = cam.project(DVec3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((u - 100.0).abs() < 1e-9 && (v - 50.0).abs() < 1e-9 && d > 0.0);
        let (_, v_up, _) = cam.project(DVec3::new(0.0, 0.0, 1.5)).unwrap();
        assert!(v_up < 50.0, "a point above the target is higher in the image (smaller v)");
        assert!((cam.position() - DVec3::new(5.0, 1.0, 2.0)).length() < 1e-12);
        assert!(Camera::look_at(DVec3::ZERO, DVec3::Z, DVec3::Z, k).is_err());
        assert!(Camera::look_at(DVec3::ZERO, DVec3::ZERO, DVec3::Z, k).is_err());
    }

    #[test]
    fn bad_intrinsics_and_matrices_are_refused() {
        assert!(Intrinsics::from_fov_y(0, 10, 60.0).validate().is_err());
        assert!(Intrinsics::from_fov_y(10, 100_000, 60.0).validate().is_err());
        let mut k = Intrinsics::from_fov_y(10, 10, 60.0);
        k.fx = f64::NAN;
        assert!(k.validate().is_err());
        let k = Intrinsics::from_fov_y(10, 10, 60.0);
        assert!(Camera::new(DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0)), DVec3::ZERO, k).is_err());
        assert!(Camera::new(DMat3::IDENTITY * 2.0, DVec3::ZERO, k).is_err());
        assert!(Camera::new(DMat3::IDENTITY, DVec3::new(f64::NAN, 0.0, 0.0), k).is_err());
    }
}
