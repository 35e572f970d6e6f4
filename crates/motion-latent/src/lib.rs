//! `motion-latent`: the DART latent motion model (Zhao et al., "DartControl", ICLR 2025): 10-frame motion
//! primitives (2 history + 8 future frames of 12 + 12J features), a transformer VAE over them, a latent denoiser with
//! a 10-step cosine schedule and classifier-free guidance, and autoregressive rollout with re-canonicalisation.
//! Layouts and maths follow `shared/reference/dart_motion.md`, which cites DART's files line by line.
//!
//! Implemented so far: [`pt`], a reader for PyTorch checkpoints (zip `torch.save` archives and the legacy stream
//! format) that only builds tensors and dicts.

pub mod pt;
