//! `navmap`: scene alignment (up axis and floor from opacity-filtered Gaussian centres), floater filtering, a
//! top-down occupancy grid with an exact Euclidean distance transform, A* routes and the egocentric walkability grid
//! of the AHA! method (the paper's "Gaussian-aligned" navigation cues).
//!
//! Status: not implemented yet (issue 5). This crate exposes nothing yet.
