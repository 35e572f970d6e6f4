//! Small dense linear algebra shared by the stages: symmetric eigen-decomposition (PCA of point sets, pose-feature
//! bases) and a seeded random-number generator for the randomised fits (RANSAC), so results are reproducible.

/// Eigen-decomposition of a symmetric `n x n` matrix (row-major) by cyclic Jacobi; eigenvalues descending, with
/// eigenvectors as rows.
pub fn symmetric_eigen(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let norm: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
    for _sweep in 0..60 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum::<f64>()
            .sqrt();
        if off <= 1e-13 * norm {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = if theta == 0.0 { 1.0 } else { theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt()) };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| a[j * n + j].total_cmp(&a[i * n + i]));
    let values = order.iter().map(|&i| a[i * n + i]).collect();
    let vectors = order.iter().flat_map(|&i| (0..n).map(move |k| (i, k))).map(|(i, k)| v[k * n + i]).collect();
    (values, vectors)
}

/// SplitMix64 (Steele, Lea and Flood 2014): a tiny, seedable generator; the same seed gives the same stream on every
/// platform, which keeps randomised fits deterministic.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// A stream keyed by several numbers (e.g. seed, stage, step). Streams of `new(a)` and `new(a + γ)` are the same
    /// stream shifted by one draw (SplitMix64's state advances by its constant γ), so a key that steps by γ — or by
    /// anything close to it — gives overlapping streams; here each key part is mixed through one output before the
    /// next is folded in, and the stream starts from the mixed value.
    pub fn keyed(parts: &[u64]) -> Self {
        let mut state = 0x243f_6a88_85a3_08d3_u64;
        for &p in parts {
            state = SplitMix64(state ^ p).next_u64();
        }
        SplitMix64(state)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, n)` (`n > 0`), by the multiply-shift method.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn keyed_streams_of_neighbouring_keys_do_not_overlap() {
        use super::SplitMix64;
        // The pitfall keyed() avoids: new(k·γ) and new((k+1)·γ) are one stream shifted by a draw.
        let g = 0x9e37_79b9_7f4a_7c15u64;
        let (mut a, mut b) = (SplitMix64::new(5u64.wrapping_mul(g)), SplitMix64::new(6u64.wrapping_mul(g)));
        a.next_u64();
        assert_eq!(a.next_u64(), b.next_u64());
        let draws = |k: u64| {
            let mut r = SplitMix64::keyed(&[0, 1, k]);
            (0..64).map(|_| r.below(1000)).collect::<Vec<_>>()
        };
        for k in 0..50u64 {
            let (x, y) = (draws(k), draws(k + 1));
            let shared = x.iter().filter(|v| y.contains(v)).count();
            assert!(shared < 16, "steps {k} and {} share {shared} of 64 draws", k + 1);
        }
        assert_eq!(draws(3), draws(3));
    }

    use super::*;

    #[test]
    fn eigen_of_a_known_matrix() {
        // [[2,1],[1,2]] has eigenvalues 3 and 1 with eigenvectors (1,1)/sqrt2 and (1,-1)/sqrt2.
        let (vals, vecs) = symmetric_eigen(vec![2.0, 1.0, 1.0, 2.0], 2);
        assert!((vals[0] - 3.0).abs() < 1e-12 && (vals[1] - 1.0).abs() < 1e-12);
        assert!((vecs[0].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert!((vecs[0] - vecs[1]).abs() < 1e-12);
    }

    #[test]
    fn generator_is_reproducible_and_in_range() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        for _ in 0..1000 {
            let (x, y) = (a.below(13), b.below(13));
            assert_eq!(x, y);
            assert!(x < 13);
            let u = a.unit();
            b.unit();
            assert!((0.0..1.0).contains(&u));
        }
    }
}
