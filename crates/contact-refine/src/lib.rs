//! `contact-refine`: detects contact frames from joint kinematics, lifts the body contact points to Gaussians and
//! optimises small per-frame translations so contacts touch the scene (soft nearest-neighbour distance to scene
//! Gaussians) without penetration, with temporal smoothness (the AHA! contact refinement).
//!
//! Status: not implemented yet. This crate exposes nothing yet.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]
