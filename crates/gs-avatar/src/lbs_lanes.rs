//! The Gaussian LBS re-factorisation of [`crate::lbs::pose_gaussian`], for `LANES` Gaussians at once in f32 so the
//! compiler keeps every step in SIMD registers: same maths (blended map, predicted frame, Jacobi from that frame,
//! det +1, w ≥ 0), a fixed number of sweeps, and branch-free exp/log/quaternion extraction.

use glam::{DMat3, DVec3};

pub const LANES: usize = 8;
type L = [f32; LANES];

/// `[e(0), e(1), .., e(LANES - 1)]` as a plain loop: macros rather than closures, so every step is inlined into the
/// SIMD-compiled caller (closures were left out of line and lost the target features).
macro_rules! map {
    (|$l:ident| $e:expr) => {{
        let mut out = [0.0f32; LANES];
        for $l in 0..LANES {
            out[$l] = $e;
        }
        out
    }};
}

/// `[e(0), e(1), e(2)]`, written out.
macro_rules! arr3 {
    (|$i:ident| $e:expr) => {
        [
            {
                let $i = 0usize;
                $e
            },
            {
                let $i = 1usize;
                $e
            },
            {
                let $i = 2usize;
                $e
            },
        ]
    };
}

/// Cephes `expf` for any finite `x` (clamped to ±87), branch-free.
#[inline(always)]
fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 87.0);
    let t = x * std::f32::consts::LOG2_E + 12_582_912.0;
    let n = t - 12_582_912.0;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    (p * r * r + r + 1.0) * f32::from_bits(t.to_bits().wrapping_sub(0x4b40_0000).wrapping_add(127) << 23)
}

/// Cephes `logf` for positive normal `x`, branch-free.
#[inline(always)]
fn ln(x: f32) -> f32 {
    let x = x.max(f32::MIN_POSITIVE);
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000); // in [0.5, 1)
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    e -= small as i32;
    m = if small { m + m - 1.0 } else { m - 1.0 };
    let z = m * m;
    let mut y = 7.037_683_6e-2f32;
    for c in
        [-1.151_461e-1, 1.167_699_9e-1, -1.242_014_1e-1, 1.424_932_3e-1, -1.666_805_8e-1, 2.000_071_4e-1, -2.499_999_4e-1, 3.333_333e-1]
    {
        y = y * m + c;
    }
    y *= m * z;
    let ef = e as f32;
    y += -2.121_944_4e-4 * ef;
    y -= 0.5 * z;
    m + y + 0.693_359_4 * ef
}

/// One group of Gaussians: inputs and outputs in lane-major arrays.
pub struct Lanes {
    pub a: [[L; 3]; 3],
    pub t: [L; 3],
    pub mean: [L; 3],
    pub q: [L; 4],
    pub log_s: [L; 3],
}

/// Outputs of [`pose_lanes`].
pub struct Posed {
    pub mean: [L; 3],
    pub q: [L; 4],
    pub log_s: [L; 3],
}

type M3 = [[L; 3]; 3];

#[inline(always)]
fn mul(a: &M3, b: &M3) -> M3 {
    let mut o = [[[0.0f32; LANES]; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for l in 0..LANES {
                o[i][j][l] = a[i][0][l] * b[0][j][l] + a[i][1][l] * b[1][j][l] + a[i][2][l] * b[2][j][l];
            }
        }
    }
    o
}

#[inline(always)]
pub fn pose_lanes(g: &Lanes) -> Posed {
    let a = &g.a;
    let mean = arr3!(|i| map!(|l| a[i][0][l] * g.mean[0][l] + a[i][1][l] * g.mean[1][l] + a[i][2][l] * g.mean[2][l] + g.t[i][l]));
    // R(q), normalised.
    let n = map!(|l| 1.0 / (g.q[0][l] * g.q[0][l] + g.q[1][l] * g.q[1][l] + g.q[2][l] * g.q[2][l] + g.q[3][l] * g.q[3][l]).sqrt());
    let (w, x, y, z) = (map!(|l| g.q[0][l] * n[l]), map!(|l| g.q[1][l] * n[l]), map!(|l| g.q[2][l] * n[l]), map!(|l| g.q[3][l] * n[l]));
    let rq: M3 = [
        [
            map!(|l| 1.0 - 2.0 * (y[l] * y[l] + z[l] * z[l])),
            map!(|l| 2.0 * (x[l] * y[l] - w[l] * z[l])),
            map!(|l| 2.0 * (x[l] * z[l] + w[l] * y[l])),
        ],
        [
            map!(|l| 2.0 * (x[l] * y[l] + w[l] * z[l])),
            map!(|l| 1.0 - 2.0 * (x[l] * x[l] + z[l] * z[l])),
            map!(|l| 2.0 * (y[l] * z[l] - w[l] * x[l])),
        ],
        [
            map!(|l| 2.0 * (x[l] * z[l] - w[l] * y[l])),
            map!(|l| 2.0 * (y[l] * z[l] + w[l] * x[l])),
            map!(|l| 1.0 - 2.0 * (x[l] * x[l] + y[l] * y[l])),
        ],
    ];
    let s: [L; 3] = arr3!(|k| map!(|l| exp(g.log_s[k][l])));
    let ar = mul(a, &rq);
    // Predicted frame P: Gram-Schmidt of A·R(q)'s columns.
    let c0 = [ar[0][0], ar[1][0], ar[2][0]];
    let c1 = [ar[0][1], ar[1][1], ar[2][1]];
    let inv0 = map!(|l| 1.0 / (c0[0][l] * c0[0][l] + c0[1][l] * c0[1][l] + c0[2][l] * c0[2][l]).sqrt().max(1e-30));
    let px: [L; 3] = arr3!(|i| map!(|l| c0[i][l] * inv0[l]));
    let dot = map!(|l| px[0][l] * c1[0][l] + px[1][l] * c1[1][l] + px[2][l] * c1[2][l]);
    let yv: [L; 3] = arr3!(|i| map!(|l| c1[i][l] - px[i][l] * dot[l]));
    let inv1 = map!(|l| 1.0 / (yv[0][l] * yv[0][l] + yv[1][l] * yv[1][l] + yv[2][l] * yv[2][l]).sqrt().max(1e-30));
    let py: [L; 3] = arr3!(|i| map!(|l| yv[i][l] * inv1[l]));
    let pz: [L; 3] = [
        map!(|l| px[1][l] * py[2][l] - px[2][l] * py[1][l]),
        map!(|l| px[2][l] * py[0][l] - px[0][l] * py[2][l]),
        map!(|l| px[0][l] * py[1][l] - px[1][l] * py[0][l]),
    ];
    let p: M3 = arr3!(|i| [px[i], py[i], pz[i]]);
    // M' = Pᵀ (A R) S, D = M' M'ᵀ.
    let pt: M3 = arr3!(|i| arr3!(|j| p[j][i]));
    let mut mp = mul(&pt, &ar);
    for row in mp.iter_mut() {
        for (k, col) in row.iter_mut().enumerate() {
            *col = map!(|l| col[l] * s[k][l]);
        }
    }
    let mut d: M3 = arr3!(|i| arr3!(|j| map!(|l| mp[i][0][l] * mp[j][0][l] + mp[i][1][l] * mp[j][1][l] + mp[i][2][l] * mp[j][2][l])));
    let mut jm: M3 = arr3!(|i| arr3!(|j| [if i == j { 1.0 } else { 0.0 }; LANES]));
    for _ in 0..2 {
        for (pp, qq) in [(0usize, 1usize), (0, 2), (1, 2)] {
            let apq = d[pp][qq];
            let theta = map!(|l| (d[qq][qq][l] - d[pp][pp][l]) / (2.0 * apq[l]));
            let tt = map!(|l| {
                let th = theta[l];
                let v = th.signum() / (th.abs() + (th * th + 1.0).sqrt());
                // No rotation where the pair is already diagonal to f32 precision: otherwise rounding noise between
                // equal scales (flat discs) would spin the frame and break frame-to-frame consistency.
                let negligible = apq[l].abs() <= 1e-6 * (d[pp][pp][l].abs() + d[qq][qq][l].abs());
                if negligible || !v.is_finite() {
                    0.0
                } else if th == 0.0 {
                    1.0
                } else {
                    v
                }
            });
            let c = map!(|l| 1.0 / (tt[l] * tt[l] + 1.0).sqrt());
            let sn = map!(|l| tt[l] * c[l]);
            for row in d.iter_mut() {
                let (dp, dq) = (row[pp], row[qq]);
                row[pp] = map!(|l| c[l] * dp[l] - sn[l] * dq[l]);
                row[qq] = map!(|l| sn[l] * dp[l] + c[l] * dq[l]);
            }
            let (rp, rq) = (d[pp], d[qq]);
            for k in 0..3 {
                d[pp][k] = map!(|l| c[l] * rp[k][l] - sn[l] * rq[k][l]);
                d[qq][k] = map!(|l| sn[l] * rp[k][l] + c[l] * rq[k][l]);
            }
            for row in jm.iter_mut() {
                let (jp, jq) = (row[pp], row[qq]);
                row[pp] = map!(|l| c[l] * jp[l] - sn[l] * jq[l]);
                row[qq] = map!(|l| sn[l] * jp[l] + c[l] * jq[l]);
            }
        }
    }
    let mut v = mul(&p, &jm);
    let det = map!(|l| {
        v[0][0][l] * (v[1][1][l] * v[2][2][l] - v[1][2][l] * v[2][1][l]) - v[0][1][l] * (v[1][0][l] * v[2][2][l] - v[1][2][l] * v[2][0][l])
            + v[0][2][l] * (v[1][0][l] * v[2][1][l] - v[1][1][l] * v[2][0][l])
    });
    for row in v.iter_mut() {
        row[2] = map!(|l| if det[l] < 0.0 { -row[2][l] } else { row[2][l] });
    }
    let log_s = arr3!(|k| map!(|l| 0.5 * ln(d[k][k][l].max(1e-37))));
    // Quaternion of V (Shepperd): the largest of 4w², 4x², 4y², 4z² (from the diagonal) sets the formula; written
    // with selects so it stays vectorised.
    let q = {
        let m = &v;
        let mut out: [L; 4] = [[0.0; LANES]; 4];
        for l in 0..LANES {
            let (m00, m11, m22) = (m[0][0][l], m[1][1][l], m[2][2][l]);
            let tw = 1.0 + m00 + m11 + m22;
            let tx = 1.0 + m00 - m11 - m22;
            let ty = 1.0 - m00 + m11 - m22;
            let tz = 1.0 - m00 - m11 + m22;
            let (kx, ky, kz) = (tx > tw && tx >= ty && tx >= tz, ty > tw && ty > tx && ty >= tz, tz > tw && tz > tx && tz > ty);
            let t = if kx {
                tx
            } else if ky {
                ty
            } else if kz {
                tz
            } else {
                tw
            };
            let r = t.max(1e-30).sqrt();
            let inv = 0.5 / r;
            let (a21, a02, a10) = (m[2][1][l] - m[1][2][l], m[0][2][l] - m[2][0][l], m[1][0][l] - m[0][1][l]);
            let (s01, s02, s12) = (m[0][1][l] + m[1][0][l], m[0][2][l] + m[2][0][l], m[1][2][l] + m[2][1][l]);
            let w = if kx {
                a21 * inv
            } else if ky {
                a02 * inv
            } else if kz {
                a10 * inv
            } else {
                0.5 * r
            };
            let x = if kx {
                0.5 * r
            } else if ky {
                s01 * inv
            } else if kz {
                s02 * inv
            } else {
                a21 * inv
            };
            let y = if kx {
                s01 * inv
            } else if ky {
                0.5 * r
            } else if kz {
                s12 * inv
            } else {
                a02 * inv
            };
            let z = if kx {
                s02 * inv
            } else if ky {
                s12 * inv
            } else if kz {
                0.5 * r
            } else {
                a10 * inv
            };
            let n = 1.0 / (w * w + x * x + y * y + z * z).sqrt();
            let sign = if w < 0.0 { -n } else { n };
            out[0][l] = w * sign;
            out[1][l] = x * sign;
            out[2][l] = y * sign;
            out[3][l] = z * sign;
        }
        out
    };
    Posed { mean, q, log_s }
}

/// Gather a group of up to `LANES` Gaussians (missing lanes are filled with an identity dummy).
#[inline(always)]
pub fn gather(blend: &[(DMat3, DVec3)], means: &[[f32; 3]], rotations: &[[f32; 4]], log_scales: &[[f32; 3]]) -> Lanes {
    let n = blend.len();
    let mut g = Lanes {
        a: [[[0.0; LANES]; 3]; 3],
        t: [[0.0; LANES]; 3],
        mean: [[0.0; LANES]; 3],
        q: [[1.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]],
        log_s: [[0.0; LANES]; 3],
    };
    for l in 0..LANES {
        let (a, t) = if l < n { blend[l] } else { (DMat3::IDENTITY, DVec3::ZERO) };
        for i in 0..3 {
            for j in 0..3 {
                g.a[i][j][l] = a.col(j)[i] as f32;
            }
            g.t[i][l] = t[i] as f32;
        }
        if l < n {
            for i in 0..3 {
                g.mean[i][l] = means[l][i];
                g.log_s[i][l] = log_scales[l][i];
            }
            for (i, q) in rotations[l].iter().enumerate() {
                g.q[i][l] = *q;
            }
        }
    }
    g
}
