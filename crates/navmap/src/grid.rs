//! The top-down grid: Gaussian footprints, the exact Euclidean distance transform, and bilinear sampling.
//!
//! Footprints: a cell is covered by a Gaussian for a height band `[a, b]` when some point of the cell's column
//! with height in the band is inside the Gaussian's 2σ ellipsoid, `(x-μ)ᵀ Σ⁻¹ (x-μ) ≤ 4`. For a fixed horizontal
//! point the Mahalanobis distance is a parabola in height, minimised at the conditional mean, so the test is exact
//! after clamping that height to the band. The horizontal point tested is the one of the cell nearest to the mean,
//! so a Gaussian smaller than a cell still marks the cell it sits in.
//!
//! Distance transform: Felzenszwalb and Huttenlocher, "Distance Transforms of Sampled Functions" (Theory of
//! Computing 8, 2012): the lower envelope of parabolas, one pass per axis, exact squared Euclidean distances.

use rayon::prelude::*;

/// Geometry of the grid: cell `(ix, iy)` covers `[x0 + ix·cell, x0 + (ix+1)·cell) x [y0 + iy·cell, ...)` in the nav
/// frame; arrays are row-major `[height, width]` (row `iy`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    pub origin: [f64; 2],
    pub cell: f64,
    pub width: usize,
    pub height: usize,
}

impl GridSpec {
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The cell containing nav point `(x, y)`, if inside the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fx = ((x - self.origin[0]) / self.cell).floor();
        let fy = ((y - self.origin[1]) / self.cell).floor();
        if fx >= 0.0 && fy >= 0.0 && (fx as usize) < self.width && (fy as usize) < self.height {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }

    pub fn centre(&self, ix: usize, iy: usize) -> [f64; 2] {
        [self.origin[0] + (ix as f64 + 0.5) * self.cell, self.origin[1] + (iy as f64 + 0.5) * self.cell]
    }

    /// The nav xy range covered: `([xmin, ymin], [xmax, ymax])`.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        (self.origin, [self.origin[0] + self.width as f64 * self.cell, self.origin[1] + self.height as f64 * self.cell])
    }
}

/// Gaussians in the nav frame, as needed by the footprint test: centre and the upper triangle of the covariance
/// (xx, xy, xz, yy, yz, zz), metres.
pub struct NavGaussians {
    pub centres: Vec<[f32; 3]>,
    pub covariances: Vec<[f32; 6]>,
}

/// Precision matrix and 2σ half-extents of one Gaussian; `None` when the covariance is not positive definite.
struct Footprint {
    mean: [f64; 3],
    precision: [f64; 6],
    half: [f64; 3],
}

fn footprint(c: [f32; 3], s: [f32; 6]) -> Option<Footprint> {
    let [xx, xy, xz, yy, yz, zz] = s.map(|v| v as f64);
    let c00 = yy * zz - yz * yz;
    let c01 = xz * yz - xy * zz;
    let c02 = xy * yz - xz * yy;
    let det = xx * c00 + xy * c01 + xz * c02;
    if det.is_nan() || det <= 0.0 || det.is_infinite() {
        return None;
    }
    let inv = 1.0 / det;
    let precision = [c00 * inv, c01 * inv, c02 * inv, (xx * zz - xz * xz) * inv, (xy * xz - xx * yz) * inv, (xx * yy - xy * xy) * inv];
    Some(Footprint { mean: c.map(|v| v as f64), precision, half: [2.0 * xx.sqrt(), 2.0 * yy.sqrt(), 2.0 * zz.sqrt()] })
}

impl Footprint {
    /// Whether the column at horizontal offset `(dx, dy)` from the mean meets the 2σ ellipsoid at a height
    /// offset within `[lo, hi]` (relative to the mean).
    #[inline]
    fn column_hits(&self, dx: f64, dy: f64, lo: f64, hi: f64) -> bool {
        let [pxx, pxy, pxz, pyy, pyz, pzz] = self.precision;
        let dz = (-(pxz * dx + pyz * dy) / pzz).clamp(lo, hi);
        let q = pxx * dx * dx + pyy * dy * dy + pzz * dz * dz + 2.0 * (pxy * dx * dy + pxz * dx * dz + pyz * dy * dz);
        q <= 4.0
    }
}

/// Per-cell counts of Gaussians whose 2σ footprint meets each height band: `(obstacle band, floor band)`.
pub fn footprints(spec: &GridSpec, g: &NavGaussians, obstacle_band: (f64, f64), floor_band: (f64, f64)) -> (Vec<u16>, Vec<u16>) {
    let cells = spec.len();
    let chunk = 16_384;
    let (blocked, floor) = g
        .centres
        .par_chunks(chunk)
        .zip(g.covariances.par_chunks(chunk))
        .fold(
            || (vec![0u16; cells], vec![0u16; cells]),
            |(mut blocked, mut floor), (cs, ss)| {
                for (c, s) in cs.iter().zip(ss) {
                    let Some(f) = footprint(*c, *s) else { continue };
                    let (zlo, zhi) = (f.mean[2] - f.half[2], f.mean[2] + f.half[2]);
                    let hits_obstacles = zhi >= obstacle_band.0 && zlo <= obstacle_band.1;
                    let hits_floor = zhi >= floor_band.0 && zlo <= floor_band.1;
                    if !hits_obstacles && !hits_floor {
                        continue;
                    }
                    let ix0 = ((f.mean[0] - f.half[0] - spec.origin[0]) / spec.cell).floor().max(0.0) as usize;
                    let iy0 = ((f.mean[1] - f.half[1] - spec.origin[1]) / spec.cell).floor().max(0.0) as usize;
                    let ix1 = ((f.mean[0] + f.half[0] - spec.origin[0]) / spec.cell).floor();
                    let iy1 = ((f.mean[1] + f.half[1] - spec.origin[1]) / spec.cell).floor();
                    if ix1 < 0.0 || iy1 < 0.0 {
                        continue;
                    }
                    let ix1 = (ix1 as usize).min(spec.width.saturating_sub(1));
                    let iy1 = (iy1 as usize).min(spec.height.saturating_sub(1));
                    for iy in iy0..=iy1 {
                        let y0 = spec.origin[1] + iy as f64 * spec.cell;
                        let dy = f.mean[1].clamp(y0, y0 + spec.cell) - f.mean[1];
                        for ix in ix0..=ix1 {
                            let x0 = spec.origin[0] + ix as f64 * spec.cell;
                            let dx = f.mean[0].clamp(x0, x0 + spec.cell) - f.mean[0];
                            let i = iy * spec.width + ix;
                            if hits_obstacles && f.column_hits(dx, dy, obstacle_band.0 - f.mean[2], obstacle_band.1 - f.mean[2]) {
                                blocked[i] = blocked[i].saturating_add(1);
                            }
                            if hits_floor && f.column_hits(dx, dy, floor_band.0 - f.mean[2], floor_band.1 - f.mean[2]) {
                                floor[i] = floor[i].saturating_add(1);
                            }
                        }
                    }
                }
                (blocked, floor)
            },
        )
        .reduce(
            || (vec![0u16; cells], vec![0u16; cells]),
            |(mut a, mut b), (c, d)| {
                for (x, y) in a.iter_mut().zip(&c) {
                    *x = x.saturating_add(*y);
                }
                for (x, y) in b.iter_mut().zip(&d) {
                    *x = x.saturating_add(*y);
                }
                (a, b)
            },
        );
    (blocked, floor)
}

/// "Infinite" distance inside the 1-D transform: large enough to lose to any real site, small enough that
/// differences of such values stay finite in f64.
const FAR: f64 = 1e20;

/// 1-D squared distance transform of `f` into `d` (Felzenszwalb-Huttenlocher lower envelope); `v`/`z` are scratch
/// of length `n` and `n + 1`.
pub(crate) fn edt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let fq = f[q] + (q * q) as f64;
        let mut s = (fq - (f[v[k]] + (v[k] * v[k]) as f64)) / (2.0 * (q - v[k]) as f64);
        while s <= z[k] {
            k -= 1;
            s = (fq - (f[v[k]] + (v[k] * v[k]) as f64)) / (2.0 * (q - v[k]) as f64);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    let mut k = 0usize;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let dq = q as f64 - v[k] as f64;
        *out = dq * dq + f[v[k]];
    }
}

/// Exact squared Euclidean distance, in cells², from every cell to the nearest cell where `mask` is true
/// (`f32::INFINITY` when there is none).
pub fn squared_distance_to(mask: &[bool], width: usize, height: usize) -> Vec<f32> {
    let mut cols = vec![0.0f64; width * height];
    // Column pass, on a transposed copy so each column is contiguous.
    cols.par_chunks_mut(height).enumerate().for_each_init(
        || (vec![0.0f64; height], vec![0usize; height], vec![0.0f64; height + 1]),
        |(f, v, z), (x, out)| {
            for y in 0..height {
                f[y] = if mask[y * width + x] { 0.0 } else { FAR };
            }
            edt_1d(f, out, v, z);
        },
    );
    let mut d = vec![0.0f32; width * height];
    d.par_chunks_mut(width).enumerate().for_each_init(
        || (vec![0.0f64; width], vec![0.0f64; width], vec![0usize; width], vec![0.0f64; width + 1]),
        |(f, row, v, z), (y, out)| {
            for x in 0..width {
                f[x] = cols[x * height + y];
            }
            edt_1d(f, row, v, z);
            for (o, r) in out.iter_mut().zip(row.iter()) {
                *o = if *r >= 0.5 * FAR { f32::INFINITY } else { *r as f32 };
            }
        },
    );
    d
}

/// Morphological closing of `mask` by a disc of `radius` cells (dilate, then erode), exact via the distance
/// transform; fills gaps and holes narrower than the disc.
pub fn close(mask: &[bool], width: usize, height: usize, radius: f64) -> Vec<bool> {
    if radius <= 0.0 {
        return mask.to_vec();
    }
    let r2 = (radius * radius) as f32;
    let dilated: Vec<bool> = squared_distance_to(mask, width, height).iter().map(|&d| d <= r2).collect();
    let outside: Vec<bool> = dilated.iter().map(|&b| !b).collect();
    squared_distance_to(&outside, width, height).iter().zip(mask).map(|(&d, &m)| m || d > r2).collect()
}

/// Signed distance (metres) from cell centres to the boundary of the `blocked` cells: positive outside, negative
/// inside, zero half-way between a free cell and a blocked neighbour. With no blocked cell at all, every cell gets
/// `far` (a distance longer than the grid).
pub fn signed_clearance(blocked: &[bool], width: usize, height: usize, cell: f64) -> Vec<f32> {
    let far = ((width + height) as f64 * cell) as f32;
    let to_blocked = squared_distance_to(blocked, width, height);
    let free: Vec<bool> = blocked.iter().map(|&b| !b).collect();
    let to_free = squared_distance_to(&free, width, height);
    let half = (0.5 * cell) as f32;
    blocked
        .iter()
        .zip(to_blocked.iter().zip(&to_free))
        .map(|(&b, (&db, &df))| {
            if b {
                if df.is_finite() { -(df.sqrt() * cell as f32 - half) } else { -far }
            } else if db.is_finite() {
                db.sqrt() * cell as f32 - half
            } else {
                far
            }
        })
        .collect()
}

/// Bilinear interpolation of a cell-centred field at nav `(x, y)`, with its gradient; points beyond the grid take
/// the value at the nearest edge (gradient zero across the edge).
pub fn bilinear(spec: &GridSpec, field: &[f32], x: f64, y: f64) -> (f64, [f64; 2]) {
    let (w, h) = (spec.width, spec.height);
    let fx = ((x - spec.origin[0]) / spec.cell - 0.5).clamp(0.0, (w - 1) as f64);
    let fy = ((y - spec.origin[1]) / spec.cell - 0.5).clamp(0.0, (h - 1) as f64);
    let x0 = (fx.floor() as usize).min(w.saturating_sub(2));
    let y0 = (fy.floor() as usize).min(h.saturating_sub(2));
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
    let at = |ix: usize, iy: usize| field[iy * w + ix] as f64;
    let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
    let v = a * (1.0 - tx) * (1.0 - ty) + b * tx * (1.0 - ty) + c * (1.0 - tx) * ty + d * tx * ty;
    let inside_x = (x - spec.origin[0]) / spec.cell - 0.5 > 0.0 && ((x - spec.origin[0]) / spec.cell - 0.5) < (w - 1) as f64;
    let inside_y = (y - spec.origin[1]) / spec.cell - 0.5 > 0.0 && ((y - spec.origin[1]) / spec.cell - 0.5) < (h - 1) as f64;
    let gx = if inside_x && x1 != x0 { ((b - a) * (1.0 - ty) + (d - c) * ty) / spec.cell } else { 0.0 };
    let gy = if inside_y && y1 != y0 { ((c - a) * (1.0 - tx) + (d - b) * tx) / spec.cell } else { 0.0 };
    (v, [gx, gy])
}

#[cfg(test)]
mod tests {
    use super::*;
    use gs_core::linalg::SplitMix64;

    #[test]
    fn distance_transform_is_exact() {
        let (w, h) = (37, 23);
        let mut rng = SplitMix64::new(5);
        for density in [0.002, 0.02, 0.2] {
            let mask: Vec<bool> = (0..w * h).map(|_| rng.unit() < density).collect();
            let d = squared_distance_to(&mask, w, h);
            let sites: Vec<(usize, usize)> = (0..w * h).filter(|&i| mask[i]).map(|i| (i % w, i / w)).collect();
            for (i, &di) in d.iter().enumerate() {
                let (x, y) = (i % w, i / w);
                let brute = sites
                    .iter()
                    .map(|&(sx, sy)| (sx as f32 - x as f32).powi(2) + (sy as f32 - y as f32).powi(2))
                    .fold(f32::INFINITY, f32::min);
                assert_eq!(di, brute, "cell ({x},{y}) density {density}");
            }
        }
        assert!(squared_distance_to(&[false; 12], 4, 3).iter().all(|d| d.is_infinite()));
    }

    #[test]
    fn footprint_test_matches_sampling() {
        // A tilted elongated Gaussian: the column test must agree with dense sampling of the column.
        let spec = GridSpec { origin: [-1.0, -1.0], cell: 0.05, width: 40, height: 40 };
        let r = glam::DMat3::from_euler(glam::EulerRot::XYZ, 0.7, -0.4, 0.3);
        let s = glam::DMat3::from_diagonal(glam::DVec3::new(0.3f64.powi(2), 0.05f64.powi(2), 0.12f64.powi(2)));
        let cov = r * s * r.transpose();
        let c6 = [cov.x_axis.x, cov.y_axis.x, cov.z_axis.x, cov.y_axis.y, cov.z_axis.y, cov.z_axis.z].map(|v| v as f32);
        let g = NavGaussians { centres: vec![[0.0, 0.0, 0.5]], covariances: vec![c6] };
        let (blocked, _) = footprints(&spec, &g, (0.55, 1.8), (-0.1, 0.1));
        let f = footprint(g.centres[0], c6).unwrap();
        let prec = cov.inverse();
        let mut mismatch = 0;
        for iy in 0..40 {
            for ix in 0..40 {
                let [x0, y0] = [spec.origin[0] + ix as f64 * 0.05, spec.origin[1] + iy as f64 * 0.05];
                let (dx, dy) = (0f64.clamp(x0, x0 + 0.05), 0f64.clamp(y0, y0 + 0.05));
                let sampled = (0..=2000).any(|k| {
                    let z = 0.55 + (1.8 - 0.55) * k as f64 / 2000.0;
                    let d = glam::DVec3::new(dx, dy, z - 0.5);
                    d.dot(prec * d) <= 4.0
                });
                assert_eq!(sampled, f.column_hits(dx, dy, 0.05, 1.3));
                if sampled != (blocked[iy * 40 + ix] > 0) {
                    mismatch += 1;
                }
            }
        }
        assert_eq!(mismatch, 0);
    }

    #[test]
    fn bilinear_gradient_matches_finite_differences() {
        let spec = GridSpec { origin: [0.0, 0.0], cell: 0.1, width: 8, height: 6 };
        let field: Vec<f32> = (0..48).map(|i| ((i % 8) as f32 * 0.3).sin() + (i / 8) as f32 * 0.2).collect();
        let (x, y) = (0.33, 0.27);
        let (_, g) = bilinear(&spec, &field, x, y);
        let e = 1e-5;
        let gx = (bilinear(&spec, &field, x + e, y).0 - bilinear(&spec, &field, x - e, y).0) / (2.0 * e);
        let gy = (bilinear(&spec, &field, x, y + e).0 - bilinear(&spec, &field, x, y - e).0) / (2.0 * e);
        assert!((g[0] - gx).abs() < 1e-6 && (g[1] - gy).abs() < 1e-6, "{g:?} vs {gx} {gy}");
        // At a cell centre the value is the cell's.
        let (v, _) = bilinear(&spec, &field, 0.25, 0.35);
        assert!((v - field[3 * 8 + 2] as f64).abs() < 1e-6);
    }
}
