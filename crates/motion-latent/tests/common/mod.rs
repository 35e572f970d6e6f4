//! DART's tiny checkpoint and its golden outputs (`../shared/golden/dart`), for the tests of this folder.

use gs_core::Artifact;
use motion_latent::store::ModelFiles;

/// The tiny VAE and denoiser with their normalisation, and the golden file of their inputs and outputs; `None`
/// when `../shared` is absent.
pub fn tiny_checkpoint() -> Option<(ModelFiles, Artifact)> {
    let golden = Artifact::open(&aha_testkit::shared_file("golden/dart/dart_tiny_golden.safetensors")?).unwrap();
    let root = aha_testkit::shared_file("golden/dart/tiny_checkpoints")?;
    let files = ModelFiles::from_dart(
        &root.join("mvae/tiny_vae"),
        &root.join("mld_denoiser/tiny_den"),
        &root.join("mean_std_h2_f8.pkl"),
        [0.0; 3],
        30.0,
    )
    .unwrap();
    Some((files, golden))
}
