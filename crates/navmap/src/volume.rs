//! φ, the 3D signed-distance proxy of the scene Gaussians (AHA's "differentiable signed-distance proxy to 3DGS
//! Gaussians"), on a voxel volume in the nav frame, with trilinear value and gradient.
//!
//! The floor is exact: the nav frame puts it at z = 0, so over the 2D map's floor cells φ is `min(φ_objects, z)`
//! (the union of the ground and the objects). The objects — the Gaussians that are not floor support (thin ones
//! lying in the floor band) — are voxelised:
//!
//! 1. Occupancy: a voxel is occupied where an object Gaussian's 2σ ellipsoid, `(x-μ)ᵀ Σ⁻¹ (x-μ) ≤ 4`, contains the
//!    point of the voxel nearest to the Gaussian's mean (so a Gaussian thinner than a voxel, such as a flat disc of
//!    a seat, still marks the voxel it lies in).
//! 2. Inside: occupied voxels, and free voxels that a 6-connected flood fill from the volume's top and sides cannot
//!    reach while the ground (voxels below z = 0 over floor cells) and a seal band over it (free voxels whose
//!    centre is below `seal` above floor cells, 8 cm by default) block it — the enclosed interior of a shell, e.g. a
//!    box of surface Gaussians standing on the floor. The ground is never inside; a band voxel is inside where the
//!    voxel just above the band is (the shell's base reaches down to the floor). The band closes the gap a shell's
//!    walls leave above the floor: the lowest wall splats of the default room's sofa lie in the floor band and count
//!    as floor support, so in φ its walls stop 6 cm above the floor, and without the band the fill ran in under
//!    them and made the base hollow (φ = +0.2 m at its centre, a two-voxel panel at −2 cm with no gradient): seated
//!    shins passed into it unseen, and refinement lifted a foot 24 cm to free a knee.
//! 3. Distance: the exact Euclidean distance transform (Felzenszwalb-Huttenlocher, one pass per axis) from outside
//!    voxels to the inside ones and back; `φ = d_out·h − h/2` outside, `−(d_in·h − h/2)` inside, so φ = 0 half-way
//!    between an inside voxel centre and an outside neighbour. Its resolution is the voxel (4 cm by default): away
//!    from the floor φ is a proxy for collisions of body points with radii, not a surface for millimetre contacts.

use rayon::prelude::*;

use crate::grid::{NavGaussians, edt_1d};

/// Geometry of the volume: voxel `(ix, iy, iz)` covers `origin + [i, i+1)·voxel` per axis in the nav frame; arrays
/// are `[nz, ny, nx]` (x fastest).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeSpec {
    pub origin: [f64; 3],
    pub voxel: f64,
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
}

impl VolumeSpec {
    pub fn len(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn index(&self, ix: usize, iy: usize, iz: usize) -> usize {
        (iz * self.ny + iy) * self.nx + ix
    }

    /// The centre of voxel `(ix, iy, iz)`.
    pub fn centre(&self, ix: usize, iy: usize, iz: usize) -> [f64; 3] {
        let o = self.origin;
        let h = self.voxel;
        [o[0] + (ix as f64 + 0.5) * h, o[1] + (iy as f64 + 0.5) * h, o[2] + (iz as f64 + 0.5) * h]
    }
}

/// The signed distance volume.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfVolume {
    pub spec: VolumeSpec,
    /// φ at voxel centres, metres (negative inside).
    pub values: Vec<f32>,
}

/// Precision matrix of a covariance `[xx, xy, xz, yy, yz, zz]`, or `None` when it is not positive definite.
fn precision(s: [f32; 6]) -> Option<[f64; 6]> {
    let [xx, xy, xz, yy, yz, zz] = s.map(|v| v as f64);
    let c00 = yy * zz - yz * yz;
    let c01 = xz * yz - xy * zz;
    let c02 = xy * yz - xz * yy;
    let det = xx * c00 + xy * c01 + xz * c02;
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    let inv = 1.0 / det;
    Some([c00 * inv, c01 * inv, c02 * inv, (xx * zz - xz * xz) * inv, (xy * xz - xx * yz) * inv, (xx * yy - xy * xy) * inv])
}

/// A Gaussian's mean, precision and 2σ half-extents.
type GaussianBox = ([f64; 3], [f64; 6], [f64; 3]);

/// Occupied voxels of the Gaussians `g` (see the module notes).
pub fn occupancy(spec: &VolumeSpec, g: &NavGaussians) -> Vec<bool> {
    let (nx, ny) = (spec.nx, spec.ny);
    let h = spec.voxel;
    let o = spec.origin;
    // Each layer of z is filled by one task, from the Gaussians whose 2σ box meets it.
    let mut occ = vec![false; spec.len()];
    let boxes: Vec<Option<GaussianBox>> = g
        .centres
        .par_iter()
        .zip(&g.covariances)
        .map(|(c, s)| {
            let p = precision(*s)?;
            let half = [2.0 * (s[0] as f64).sqrt(), 2.0 * (s[3] as f64).sqrt(), 2.0 * (s[5] as f64).sqrt()];
            Some((c.map(|v| v as f64), p, half))
        })
        .collect();
    occ.par_chunks_mut(nx * ny).enumerate().for_each(|(iz, layer)| {
        let z0 = o[2] + iz as f64 * h;
        let z1 = z0 + h;
        for (mean, p, half) in boxes.iter().flatten() {
            if mean[2] + half[2] < z0 || mean[2] - half[2] > z1 {
                continue;
            }
            let span = |axis: usize, n: usize| {
                let lo = ((mean[axis] - half[axis] - o[axis]) / h).floor();
                let hi = ((mean[axis] + half[axis] - o[axis]) / h).floor();
                if hi < 0.0 || lo >= n as f64 { None } else { Some((lo.max(0.0) as usize, (hi as usize).min(n - 1))) }
            };
            let (Some((ix0, ix1)), Some((iy0, iy1))) = (span(0, nx), span(1, ny)) else { continue };
            let dz = mean[2].clamp(z0, z1) - mean[2];
            for iy in iy0..=iy1 {
                let y0 = o[1] + iy as f64 * h;
                let dy = mean[1].clamp(y0, y0 + h) - mean[1];
                for ix in ix0..=ix1 {
                    let x0 = o[0] + ix as f64 * h;
                    let dx = mean[0].clamp(x0, x0 + h) - mean[0];
                    let [pxx, pxy, pxz, pyy, pyz, pzz] = *p;
                    let q = pxx * dx * dx + pyy * dy * dy + pzz * dz * dz + 2.0 * (pxy * dx * dy + pxz * dx * dz + pyz * dy * dz);
                    if q <= 4.0 {
                        layer[iy * nx + ix] = true;
                    }
                }
            }
        }
    });
    occ
}

/// Inside voxels: occupied ones and the free ones a 6-connected flood fill from the top face and the four sides
/// cannot reach.
pub fn inside(spec: &VolumeSpec, occupied: &[bool]) -> Vec<bool> {
    let (nx, ny, nz) = (spec.nx, spec.ny, spec.nz);
    let mut outside = vec![false; spec.len()];
    let mut stack = Vec::new();
    let seed = |ix: usize, iy: usize, iz: usize, outside: &mut Vec<bool>, stack: &mut Vec<usize>| {
        let i = spec.index(ix, iy, iz);
        if !occupied[i] && !outside[i] {
            outside[i] = true;
            stack.push(i);
        }
    };
    for iy in 0..ny {
        for ix in 0..nx {
            seed(ix, iy, nz - 1, &mut outside, &mut stack);
        }
    }
    for iz in 0..nz {
        for ix in 0..nx {
            seed(ix, 0, iz, &mut outside, &mut stack);
            seed(ix, ny - 1, iz, &mut outside, &mut stack);
        }
        for iy in 0..ny {
            seed(0, iy, iz, &mut outside, &mut stack);
            seed(nx - 1, iy, iz, &mut outside, &mut stack);
        }
    }
    while let Some(i) = stack.pop() {
        let (ix, rest) = (i % nx, i / nx);
        let (iy, iz) = (rest % ny, rest / ny);
        let mut visit = |j: usize| {
            if !occupied[j] && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        };
        if ix > 0 {
            visit(i - 1);
        }
        if ix + 1 < nx {
            visit(i + 1);
        }
        if iy > 0 {
            visit(i - nx);
        }
        if iy + 1 < ny {
            visit(i + nx);
        }
        if iz > 0 {
            visit(i - nx * ny);
        }
        if iz + 1 < nz {
            visit(i + nx * ny);
        }
    }
    outside.iter().map(|&o| !o).collect()
}

/// Exact squared Euclidean distance, in voxels², from every voxel to the nearest voxel where `mask` is true
/// (`f32::INFINITY` when there is none): three 1-D passes.
pub fn squared_distance_3d(spec: &VolumeSpec, mask: &[bool]) -> Vec<f32> {
    const FAR: f64 = 1e20;
    let (nx, ny, nz) = (spec.nx, spec.ny, spec.nz);
    let mut d: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { FAR }).collect();
    // Along x: rows are contiguous.
    d.par_chunks_mut(nx).for_each_init(
        || (vec![0.0f64; nx], vec![0usize; nx], vec![0.0f64; nx + 1]),
        |(f, v, z), row| {
            f.copy_from_slice(row);
            edt_1d(f, row, v, z);
        },
    );
    // Along y, then z: gather each line, transform, scatter (per z-layer for y; per column for z).
    d.par_chunks_mut(nx * ny).for_each_init(
        || (vec![0.0f64; ny], vec![0.0f64; ny], vec![0usize; ny], vec![0.0f64; ny + 1]),
        |(f, out, v, z), layer| {
            for ix in 0..nx {
                for iy in 0..ny {
                    f[iy] = layer[iy * nx + ix];
                }
                edt_1d(f, out, v, z);
                for iy in 0..ny {
                    layer[iy * nx + ix] = out[iy];
                }
            }
        },
    );
    let plane = nx * ny;
    let columns: Vec<Vec<f64>> = (0..plane)
        .into_par_iter()
        .map_init(
            || (vec![0.0f64; nz], vec![0usize; nz], vec![0.0f64; nz + 1]),
            |(f, v, z), c| {
                for iz in 0..nz {
                    f[iz] = d[iz * plane + c];
                }
                let mut out = vec![0.0f64; nz];
                edt_1d(f, &mut out, v, z);
                out
            },
        )
        .collect();
    let mut result = vec![0.0f32; spec.len()];
    for (c, col) in columns.iter().enumerate() {
        for (iz, &v) in col.iter().enumerate() {
            result[iz * plane + c] = if v >= 0.5 * FAR { f32::INFINITY } else { v as f32 };
        }
    }
    result
}

impl SdfVolume {
    /// φ of the object Gaussians `objects` on `spec` (see the module notes); `floor_column(ix, iy)` says whether
    /// there is floor under the voxel column; free voxels over floor whose centre is below `seal` (metres above the
    /// floor) close the flood fill, and are inside only under an inside voxel.
    pub fn build(spec: VolumeSpec, objects: &NavGaussians, floor_column: &(dyn Fn(usize, usize) -> bool + Sync), seal: f64) -> SdfVolume {
        let (nx, ny) = (spec.nx, spec.ny);
        let columns: Vec<bool> = (0..ny).flat_map(|iy| (0..nx).map(move |ix| (ix, iy))).map(|(ix, iy)| floor_column(ix, iy)).collect();
        let ground: Vec<bool> = (0..spec.len())
            .map(|i| {
                let iz = i / (nx * ny);
                columns[i % (nx * ny)] && spec.origin[2] + (iz + 1) as f64 * spec.voxel <= 0.0
            })
            .collect();
        let sealed: Vec<bool> = (0..spec.len())
            .map(|i| {
                let iz = i / (nx * ny);
                columns[i % (nx * ny)] && spec.origin[2] + (iz as f64 + 0.5) * spec.voxel < seal
            })
            .collect();
        let occupied = occupancy(&spec, objects);
        let blocked: Vec<bool> = occupied.iter().zip(&ground).zip(&sealed).map(|((&o, &g), &s)| o || g || s).collect();
        let mut inside: Vec<bool> = inside(&spec, &blocked).iter().zip(&ground).map(|(&v, &g)| v && !g).collect();
        // A band voxel is inside under an inside voxel (the base of a shell reaches the floor), else outside.
        let plane = nx * ny;
        for c in 0..plane {
            // The band is the column's lowest voxels (below `seal`), over the ground; with nothing above it (a seal
            // as high as the volume) it is outside.
            let column = (0..spec.nz).map(|iz| iz * plane + c);
            let under = column.clone().find(|&i| !ground[i] && !sealed[i]).is_some_and(|top| inside[top]);
            for i in column.filter(|&i| sealed[i] && !ground[i]) {
                inside[i] = under || occupied[i];
            }
        }
        let outside: Vec<bool> = inside.iter().map(|&b| !b).collect();
        let to_inside = squared_distance_3d(&spec, &inside);
        let to_outside = squared_distance_3d(&spec, &outside);
        let h = spec.voxel as f32;
        let far = ((spec.nx + spec.ny + spec.nz) as f64 * spec.voxel) as f32;
        let values = (0..spec.len())
            .map(|i| {
                let (di, dout) = (to_inside[i], to_outside[i]);
                let objects = if inside[i] {
                    if dout.is_finite() { -(dout.sqrt() * h - 0.5 * h) } else { -far }
                } else if di.is_finite() {
                    di.sqrt() * h - 0.5 * h
                } else {
                    far
                };
                let iz = i / (nx * ny);
                let z = (spec.origin[2] + (iz as f64 + 0.5) * spec.voxel) as f32;
                if columns[i % (nx * ny)] { objects.min(z) } else { objects }
            })
            .collect();
        SdfVolume { spec, values }
    }

    /// φ at nav point `p` by trilinear interpolation of the voxel-centre values, with its gradient. Points beyond
    /// the volume take the value at the nearest face (gradient zero across it) — below the volume's floor layer
    /// that is the solid ground.
    pub fn sample(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let s = &self.spec;
        let n = [s.nx, s.ny, s.nz];
        let mut base = [0usize; 3];
        let mut frac = [0.0f64; 3];
        let mut active = [true; 3];
        for a in 0..3 {
            let u = (p[a] - s.origin[a]) / s.voxel - 0.5;
            let hi = (n[a] - 1) as f64;
            if u <= 0.0 || u >= hi || n[a] == 1 {
                active[a] = false;
            }
            let u = u.clamp(0.0, hi);
            let b = (u.floor() as usize).min(n[a].saturating_sub(2));
            base[a] = b;
            frac[a] = if n[a] == 1 { 0.0 } else { u - b as f64 };
        }
        let at = |dx: usize, dy: usize, dz: usize| {
            let ix = (base[0] + dx).min(s.nx - 1);
            let iy = (base[1] + dy).min(s.ny - 1);
            let iz = (base[2] + dz).min(s.nz - 1);
            self.values[s.index(ix, iy, iz)] as f64
        };
        let [fx, fy, fz] = frac;
        let c = |dx, dy, dz| at(dx, dy, dz);
        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
        let c00 = lerp(c(0, 0, 0), c(1, 0, 0), fx);
        let c10 = lerp(c(0, 1, 0), c(1, 1, 0), fx);
        let c01 = lerp(c(0, 0, 1), c(1, 0, 1), fx);
        let c11 = lerp(c(0, 1, 1), c(1, 1, 1), fx);
        let c0 = lerp(c00, c10, fy);
        let c1 = lerp(c01, c11, fy);
        let value = lerp(c0, c1, fz);
        let h = s.voxel;
        let gx = {
            let y0 = lerp(c(1, 0, 0) - c(0, 0, 0), c(1, 1, 0) - c(0, 1, 0), fy);
            let y1 = lerp(c(1, 0, 1) - c(0, 0, 1), c(1, 1, 1) - c(0, 1, 1), fy);
            lerp(y0, y1, fz) / h
        };
        let gy = lerp(c10 - c00, c11 - c01, fz) / h;
        let gz = (c1 - c0) / h;
        let g = [gx, gy, gz];
        (value, [0, 1, 2].map(|a| if active[a] { g[a] } else { 0.0 }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_closed_box_is_solid_and_phi_is_a_signed_distance() {
        // A 0.4 m cube of surface discs at [0.3, 0.7]³ over a floor at z = 0, 4 cm voxels.
        let spec = VolumeSpec { origin: [-0.02, -0.02, -0.1], voxel: 0.04, nx: 26, ny: 26, nz: 30 };
        let mut g = NavGaussians { centres: Vec::new(), covariances: Vec::new() };
        let mut face = |c: [f32; 3], cov: [f32; 6]| {
            g.centres.push(c);
            g.covariances.push(cov);
        };
        let (t, n) = (0.03f32.powi(2), 0.004f32.powi(2));
        let mut u = 0.3f32;
        while u <= 0.7001 {
            let mut v = 0.3f32;
            while v <= 0.7001 {
                face([u, v, 0.7], [t, 0.0, 0.0, t, 0.0, n]);
                face([u, v, 0.3], [t, 0.0, 0.0, t, 0.0, n]);
                face([0.3, u, v], [n, 0.0, 0.0, t, 0.0, t]);
                face([0.7, u, v], [n, 0.0, 0.0, t, 0.0, t]);
                face([u, 0.3, v], [t, 0.0, 0.0, n, 0.0, t]);
                face([u, 0.7, v], [t, 0.0, 0.0, n, 0.0, t]);
                v += 0.02;
            }
            u += 0.02;
        }
        let vol = SdfVolume::build(spec, &g, &|_, _| true, 0.0);
        // The cube's centre is inside (the flood fill cannot reach it), about 0.2 m from its faces.
        let (c, _) = vol.sample([0.5, 0.5, 0.5]);
        assert!((-0.24..-0.14).contains(&c), "centre {c}");
        // Above the cube: outside, distance to the top face.
        let (above, grad) = vol.sample([0.5, 0.5, 0.9]);
        assert!((0.14..0.24).contains(&above), "above {above}");
        assert!(grad[2] > 0.7, "{grad:?}");
        // Free air beside the cube; over the floor φ is the exact height, below it negative.
        assert!(vol.sample([0.1, 0.1, 0.5]).0 > 0.05);
        assert!((vol.sample([0.1, 0.12, 0.013]).0 - 0.013).abs() < 1e-6);
        assert!((vol.sample([0.1, 0.1, -0.05]).0 + 0.05).abs() < 1e-6);
        // A box with no bottom standing on the floor is still solid: the ground closes it.
        let mut open = NavGaussians { centres: Vec::new(), covariances: Vec::new() };
        for (c, cov) in g.centres.iter().zip(&g.covariances) {
            if c[2] > 0.31 {
                open.centres.push([c[0], c[1], c[2] - 0.3]);
                open.covariances.push(*cov);
            }
        }
        let standing = SdfVolume::build(spec, &open, &|_, _| true, 0.0);
        assert!(standing.sample([0.5, 0.5, 0.2]).0 < -0.1, "{}", standing.sample([0.5, 0.5, 0.2]).0);
        // Without floor there is no ground: the same open box is hollow, reachable from below.
        let hollow = SdfVolume::build(spec, &open, &|_, _| false, 0.0);
        assert!(hollow.sample([0.5, 0.5, 0.2]).0 > 0.0);
        // The gradient is the derivative of the interpolant.
        let p = [0.52, 0.47, 0.83];
        let (v, g) = vol.sample(p);
        for a in 0..3 {
            let mut q = p;
            q[a] += 1e-5;
            let fd = (vol.sample(q).0 - v) / 1e-5;
            assert!((fd - g[a]).abs() < 1e-3, "axis {a}: {fd} vs {}", g[a]);
        }
    }

    /// A 0.4 m box of surface discs over x, y in [0.3, 0.7] whose walls rise from `z0` to a top at 0.4, and a
    /// table-like top alone at 0.4 (`walls: false`).
    fn shell(z0: f32, walls: bool) -> NavGaussians {
        let mut g = NavGaussians { centres: Vec::new(), covariances: Vec::new() };
        let (t, n) = (0.03f32.powi(2), 0.004f32.powi(2));
        let steps = |a: f32, b: f32| (0..).map(move |k| a + 0.02 * k as f32).take_while(move |v| *v <= b + 1e-4);
        for u in steps(0.3, 0.7) {
            for v in steps(0.3, 0.7) {
                g.centres.push([u, v, 0.4]);
                g.covariances.push([t, 0.0, 0.0, t, 0.0, n]);
            }
            for v in steps(z0, 0.4).filter(|_| walls) {
                for (c, cov) in [
                    ([0.3, u, v], [n, 0.0, 0.0, t, 0.0, t]),
                    ([0.7, u, v], [n, 0.0, 0.0, t, 0.0, t]),
                    ([u, 0.3, v], [t, 0.0, 0.0, n, 0.0, t]),
                    ([u, 0.7, v], [t, 0.0, 0.0, n, 0.0, t]),
                ] {
                    g.centres.push(c);
                    g.covariances.push(cov);
                }
            }
        }
        g
    }

    #[test]
    fn a_shell_whose_walls_stop_above_the_floor_is_sealed_and_a_table_stays_open() {
        let spec = VolumeSpec { origin: [-0.02, -0.02, -0.1], voxel: 0.04, nx: 26, ny: 26, nz: 20 };
        // Walls from 0.14 m: their 2σ discs reach 0.08 m, so the voxels centred at 0.00 and 0.04 m are free all
        // round, as under the default room's sofa.
        let raised = shell(0.14, true);
        let open = SdfVolume::build(spec, &raised, &|_, _| true, 0.0);
        let (hollow, _) = open.sample([0.5, 0.5, 0.22]);
        assert!(hollow > 0.05, "without the seal the fill runs in under the walls: {hollow}");
        let sealed = SdfVolume::build(spec, &raised, &|_, _| true, 0.08);
        let (solid, grad) = sealed.sample([0.5, 0.5, 0.22]);
        assert!(solid < -0.1, "sealed, the box is solid: {solid}");
        // Just inside a wall, φ points out through it (the gradient a seated shin needs).
        let (phi, g) = sealed.sample([0.5, 0.64, 0.22]);
        assert!(phi < 0.0 && g[1] > 0.7, "{phi} {g:?} (centre gradient {grad:?})");
        // Under the box the band is inside too (the base reaches the floor); beside it, φ is the floor's height.
        assert!(sealed.sample([0.5, 0.5, 0.05]).0 < -0.02, "{}", sealed.sample([0.5, 0.5, 0.05]).0);
        assert!((sealed.sample([0.1, 0.12, 0.013]).0 - 0.013).abs() < 1e-6, "{}", sealed.sample([0.1, 0.12, 0.013]).0);
        // A top on no walls (a table) stays open underneath: the fill reaches it from the sides above the band.
        let table = SdfVolume::build(spec, &shell(0.14, false), &|_, _| true, 0.08);
        assert!(table.sample([0.5, 0.5, 0.22]).0 > 0.1, "{}", table.sample([0.5, 0.5, 0.22]).0);
        // Over no floor there is no band: the raised box stays open.
        let unfloored = SdfVolume::build(spec, &raised, &|_, _| false, 0.08);
        assert!(unfloored.sample([0.5, 0.5, 0.22]).0 > 0.05);
        // A seal above the whole volume closes nothing it should not: the air beside the box stays outside.
        let high = SdfVolume::build(spec, &raised, &|_, _| true, 10.0);
        assert!(high.sample([0.1, 0.1, 0.5]).0 > 0.05, "{}", high.sample([0.1, 0.1, 0.5]).0);
    }

    #[test]
    fn the_3d_transform_is_exact() {
        let spec = VolumeSpec { origin: [0.0; 3], voxel: 1.0, nx: 7, ny: 5, nz: 4 };
        let mut mask = vec![false; spec.len()];
        mask[spec.index(1, 1, 1)] = true;
        mask[spec.index(5, 3, 2)] = true;
        let d = squared_distance_3d(&spec, &mask);
        for iz in 0..4 {
            for iy in 0..5 {
                for ix in 0..7 {
                    let a = ((ix as i64 - 1).pow(2) + (iy as i64 - 1).pow(2) + (iz as i64 - 1).pow(2)) as f32;
                    let b = ((ix as i64 - 5).pow(2) + (iy as i64 - 3).pow(2) + (iz as i64 - 2).pow(2)) as f32;
                    assert_eq!(d[spec.index(ix, iy, iz)], a.min(b));
                }
            }
        }
    }
}
