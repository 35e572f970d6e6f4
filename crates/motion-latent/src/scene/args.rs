//! [`SceneArgs`]: the scene options a command line offers, as clap arguments (the `clap` feature), so `aha motion`
//! and the `scene_table` example parse the same flags into [`SceneOptions`] instead of each copying them.

use super::{SceneOptions, SnippetLoss};
use crate::error::Result;

/// What `--iterations`, `--snippet` … set of [`SceneOptions`]; the rest keep their defaults.
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct SceneArgs {
    /// Motion in a scene: Adam steps of the latent optimisation per walking primitive
    #[arg(long, default_value_t = SceneOptions::default().iterations)]
    pub iterations: usize,
    /// Motion in a scene: Adam steps per transition primitive optimised alone (with --snippet 1) and per seated
    /// stay's primitive
    #[arg(long, default_value_t = SceneOptions::default().transition_iterations)]
    pub transition_iterations: usize,
    /// Motion in a scene: Adam steps per jointly optimised snippet of a transition (sit, stand, reach, turn, stop)
    #[arg(long, default_value_t = SceneOptions::default().snippet_iterations)]
    pub snippet_iterations: usize,
    /// Motion in a scene: primitives whose start noises a transition optimises jointly, through the history each
    /// hands the next (receding horizon: the first --snippet-commit are kept, the rest warm-start the next); 1 = one
    /// primitive at a time
    #[arg(long, default_value_t = SceneOptions::default().snippet, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=16))]
    pub snippet: usize,
    /// Motion in a scene: of each jointly optimised snippet, how many primitives are kept
    #[arg(long, default_value_t = SceneOptions::default().snippet_commit, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=16))]
    pub snippet_commit: usize,
    /// Motion in a scene: a jointly optimised snippet's loss — `each` (the transition loss on every primitive, the
    /// target at each one's end) or `whole` (on all its frames at once, the target at its last frame: the paper's)
    #[arg(long, value_enum, default_value_t = SceneOptions::default().snippet_loss)]
    pub snippet_loss: SnippetLoss,
    /// Motion in a scene: at most this many primitives for a sit down
    #[arg(long, default_value_t = SceneOptions::default().max_sit_primitives)]
    pub sit_primitives: usize,
    /// Motion in a scene: at most this many primitives for a reach
    #[arg(long, default_value_t = SceneOptions::default().max_reach_primitives)]
    pub reach_primitives: usize,
    /// Motion in a scene: leave the frames where the rollout put them, without the push-out that takes every joint
    /// out of the scene's φ by small smooth translations of the whole body (`motion_latent::scene::push`; for
    /// ablations)
    #[arg(long)]
    pub no_push_out: bool,
}

impl Default for SceneArgs {
    fn default() -> Self {
        let o = SceneOptions::default();
        SceneArgs {
            iterations: o.iterations,
            transition_iterations: o.transition_iterations,
            snippet_iterations: o.snippet_iterations,
            snippet: o.snippet,
            snippet_commit: o.snippet_commit,
            snippet_loss: o.snippet_loss,
            sit_primitives: o.max_sit_primitives,
            reach_primitives: o.max_reach_primitives,
            no_push_out: false,
        }
    }
}

impl SceneArgs {
    /// The options these arguments give, for a rollout of `seed` at guidance `guidance`, checked
    /// ([`SceneOptions::check`]).
    pub fn options(&self, seed: u64, guidance: f32) -> Result<SceneOptions> {
        let d = SceneOptions::default();
        let o = SceneOptions {
            seed,
            guidance,
            iterations: self.iterations,
            transition_iterations: self.transition_iterations,
            snippet_iterations: self.snippet_iterations,
            snippet: self.snippet,
            snippet_commit: self.snippet_commit,
            snippet_loss: self.snippet_loss,
            max_sit_primitives: self.sit_primitives,
            max_reach_primitives: self.reach_primitives,
            push: if self.no_push_out { None } else { d.push },
            ..d
        };
        o.check()?;
        Ok(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Words {
        #[command(flatten)]
        scene: SceneArgs,
    }

    #[test]
    fn no_flags_give_the_default_options_and_flags_set_theirs() {
        let w = Words::try_parse_from(["x"]).unwrap();
        assert_eq!(w.scene, SceneArgs::default());
        assert_eq!(w.scene.options(0, 5.0).unwrap(), SceneOptions::default());
        let w =
            Words::try_parse_from(["x", "--snippet", "1", "--snippet-loss", "whole", "--sit-primitives", "9", "--no-push-out"]).unwrap();
        let o = w.scene.options(3, 2.0).unwrap();
        assert_eq!((o.seed, o.guidance, o.snippet, o.snippet_loss, o.max_sit_primitives, o.push), (3, 2.0, 1, SnippetLoss::Whole, 9, None));
        // A snippet keeping more primitives than it has is refused, naming both.
        let w = Words::try_parse_from(["x", "--snippet", "2", "--snippet-commit", "3"]).unwrap();
        let e = w.scene.options(0, 5.0).unwrap_err().to_string();
        assert!(e.contains("snippet_commit 3") && e.contains("2 primitives"), "{e}");
        assert!(Words::try_parse_from(["x", "--snippet", "0"]).is_err());
    }
}
