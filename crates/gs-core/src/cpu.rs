//! The one CPU-feature dispatch of the workspace: which instruction set the hand-vectorised kernels (the
//! renderer's blending, the motion model's matrix products, linear blend skinning) run with, detected once per
//! process.
//!
//! `AHA_KERNEL=portable|avx2|avx512` caps the choice (for comparisons and for bisecting a numerical difference);
//! a level the CPU lacks falls back to the best one it has. The older names still work: `AHA_RENDER_KERNEL` (the
//! same values) when `AHA_KERNEL` is unset, and `AHA_NO_AVX512` (any value) caps the choice at AVX2.

use std::sync::OnceLock;

/// An instruction-set level, ordered from the baseline up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Baseline x86-64 / any architecture: no FMA, no wide vectors.
    Portable,
    /// AVX2 with FMA (256-bit lanes).
    Avx2,
    /// AVX-512 F + VL with AVX2 and FMA (512-bit lanes).
    Avx512,
}

impl Isa {
    /// The name the override variable uses.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    fn parse(s: &str) -> Option<Isa> {
        match s.trim().to_ascii_lowercase().as_str() {
            "portable" => Some(Isa::Portable),
            "avx2" => Some(Isa::Avx2),
            "avx512" => Some(Isa::Avx512),
            _ => None,
        }
    }
}

/// The best level this CPU supports, ignoring the override.
pub fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::arch::is_x86_feature_detected!("fma");
        let avx2 = fma && std::arch::is_x86_feature_detected!("avx2");
        if avx2 && std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512vl") {
            return Isa::Avx512;
        }
        if avx2 {
            return Isa::Avx2;
        }
    }
    Isa::Portable
}

/// The level asked for by the environment, if any (see the module documentation).
fn requested(var: impl Fn(&str) -> Option<String>) -> Option<Isa> {
    let named = var("AHA_KERNEL").or_else(|| var("AHA_RENDER_KERNEL")).and_then(|v| Isa::parse(&v));
    let capped = var("AHA_NO_AVX512").map(|_| Isa::Avx2);
    match (named, capped) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// The level the kernels use: the detected one, capped by the override variables. Read once per process.
pub fn isa() -> Isa {
    static CHOICE: OnceLock<Isa> = OnceLock::new();
    *CHOICE.get_or_init(|| choose(detected(), requested(|k| std::env::var(k).ok())))
}

fn choose(best: Isa, asked: Option<Isa>) -> Isa {
    asked.map_or(best, |a| a.min(best))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    }

    #[test]
    fn the_override_caps_the_detected_level_and_the_old_names_still_work() {
        assert_eq!(choose(Isa::Avx512, requested(env(&[]))), Isa::Avx512);
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_KERNEL", "avx2")]))), Isa::Avx2);
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_KERNEL", "Portable")]))), Isa::Portable);
        // A level the CPU lacks is not granted.
        assert_eq!(choose(Isa::Avx2, requested(env(&[("AHA_KERNEL", "avx512")]))), Isa::Avx2);
        // Aliases: the renderer's variable, and the motion kernels' AVX-512 switch.
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_RENDER_KERNEL", "portable")]))), Isa::Portable);
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_NO_AVX512", "1")]))), Isa::Avx2);
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_KERNEL", "avx512"), ("AHA_NO_AVX512", "")]))), Isa::Avx2);
        // AHA_KERNEL wins over the renderer's old name; nonsense is ignored.
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_KERNEL", "avx2"), ("AHA_RENDER_KERNEL", "portable")]))), Isa::Avx2);
        assert_eq!(choose(Isa::Avx512, requested(env(&[("AHA_KERNEL", "sse9")]))), Isa::Avx512);
        assert!(detected() >= isa());
    }
}
