//! `aha avatar` (build, bind, import, fit the pose correction) and `aha body` (import and summarise body models).

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use gs_avatar::avatar::{Avatar, BindingRule};
use gs_core::{ReadOptions, read_scene};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct AvatarArgs {
    #[command(subcommand)]
    pub action: Option<AvatarAction>,
    /// Output avatar.bin
    #[arg(long, value_name = "FILE", required = true)]
    pub out: Option<PathBuf>,
    /// Build the shipped default avatar
    #[arg(long, conflicts_with = "gaussians")]
    pub default: bool,
    /// Number of Gaussians of the default avatar
    #[arg(long, default_value_t = 45_000)]
    pub count: usize,
    /// Seed of the default avatar's surface sampling
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Canonical Gaussians to bind (a 3DGS scene file in the body's rest pose and frame)
    #[arg(long, value_name = "FILE", requires = "body", conflicts_with = "habitat")]
    pub gaussians: Option<PathBuf>,
    /// Import a Habitat-GS canonical avatar (canonical_gs.npz, with its own weights and inverse bind matrices);
    /// --body gives the skeleton (joint names, parents, rest joints)
    #[arg(long, value_name = "FILE", requires = "body", conflicts_with = "default")]
    pub habitat: Option<PathBuf>,
    /// Shape coefficients of the body (comma-separated; SMPL-family bodies): the canonical Gaussians are bound
    /// to the shaped body, and posing uses its shaped joints
    #[arg(long, value_name = "B1,B2,...", value_delimiter = ',', allow_hyphen_values = true)]
    pub betas: Vec<f64>,
    /// Body to bind to: a body .npz, or `default`
    #[arg(long, value_name = "FILE|default")]
    pub body: Option<String>,
    /// How weights are transferred: `face` (barycentric on the nearest triangle) or `vertex` (nearest vertex)
    #[arg(long, value_enum, default_value_t = BindingRule::NearestFace)]
    pub binding: BindingRule,
    /// Skip Gaussians with non-finite values instead of failing
    #[arg(long)]
    pub drop_invalid: bool,
}

#[derive(Subcommand)]
pub enum AvatarAction {
    /// Fit a linear pose-dependent correction from training frames and store it in the avatar
    #[command(long_about = "Fit the pose-dependent correction: PCA of the training poses' features vec(R_j - I) to \
--components components (10-20), coefficients clipped to ±2σ at test time, and a ridge-regularised linear map from \
the coefficients to canonical per-Gaussian centre offsets, fitted to the offsets that bring each training frame's \
posed Gaussians back through the inverse of their blended LBS map. --frames holds the posed Gaussians of each frame \
of --motion, in the avatar's Gaussian order: a Gaussian track, or a folder of per-frame PLYs. `aha pose` applies the \
correction before skinning.")]
    FitPoseCorrection(crate::pose_cmd::FitArgs),
}

#[derive(Subcommand)]
pub enum BodyCommand {
    /// Convert a MakeHuman base mesh with its CMU-MotionBuilder rig into an SMPL-topology body (.npz)
    #[command(long_about = "Convert the MakeHuman base mesh (base.obj, Y-up decimetres) with its CMU-MotionBuilder rig \
(rig.cmu_mb.json) and skin weights (weights.cmu_mb.json) into a body with SMPL's 24 joints, in metres, z up, feet on \
z = 0, written as an .npz (v_template, f, weights, kintree_table, J, joint_names). This is how the default body in \
data/body/ is made; the joint mapping is documented in gs-avatar's makehuman module.")]
    ImportMakehuman {
        #[arg(long, value_name = "FILE")]
        obj: PathBuf,
        #[arg(long, value_name = "FILE")]
        rig: PathBuf,
        #[arg(long, value_name = "FILE")]
        weights: PathBuf,
        /// Output .npz
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Summarise a body model file (SMPL/SMPL-H/SMPL-X .npz or an aha body .npz)
    Inspect {
        /// The body file
        file: PathBuf,
    },
}

/// A `--body` argument: `default` for the shipped body, else a body `.npz`.
fn load_body(arg: &str) -> Result<gs_avatar::BodyModel> {
    Ok(if arg == "default" { gs_avatar::BodyModel::default_body() } else { gs_avatar::BodyModel::load_npz(Path::new(arg))? })
}

fn import_habitat(out: &Path, file: &Path, body: &str) -> Result<()> {
    let body_model =
        if body == "default" { gs_avatar::BodyModel::default_body() } else { gs_avatar::BodyModel::load_npz(Path::new(body))? };
    let a = gs_avatar::import::import_habitat_npz(file, &body_model)?;
    let mut inputs = vec![file];
    if body != "default" {
        inputs.push(Path::new(body));
    }
    a.write(out, &inputs)?;
    eprintln!("aha: wrote {} ({} Gaussians from {}, {} joints)", out.display(), a.len(), file.display(), a.parents.len());
    Ok(())
}

pub fn run(args: &AvatarArgs) -> Result<()> {
    if let Some(AvatarAction::FitPoseCorrection(fit)) = &args.action {
        return crate::pose_cmd::fit(fit);
    }
    let out = args.out.as_deref().context("--out is required")?;
    if let Some(h) = &args.habitat {
        return import_habitat(out, h, args.body.as_deref().unwrap_or("default"));
    }
    let (default, count, seed, drop_invalid) = (args.default, args.count, args.seed, args.drop_invalid);
    let (gaussians, body, betas) = (args.gaussians.as_deref(), args.body.as_deref(), &args.betas);
    let mut inputs: Vec<&Path> = Vec::new();
    let avatar = if default {
        if count == 0 || count > 10_000_000 {
            bail!("--count {count} must be between 1 and 10,000,000");
        }
        gs_avatar::avatar::default_avatar(&gs_avatar::BodyModel::default_body(), count, seed)?
    } else if let Some(g) = gaussians {
        let b = body.context("--gaussians needs --body")?;
        let mut body_model = load_body(b)?;
        if !betas.is_empty() {
            // Bind to the shaped body: its vertices for the weights, its joints for posing.
            let shaped = body_model.shaped_vertices(betas)?;
            body_model.rest_joints = body_model.shaped_joints(betas)?;
            body_model.v_template = shaped;
        }
        let scene = read_scene(g, &ReadOptions { drop_invalid })?;
        if scene.dropped > 0 {
            eprintln!("aha: dropped {} Gaussians with invalid values from {}", scene.dropped, g.display());
        }
        if scene.cloud.is_empty() {
            bail!("{} holds no Gaussians", g.display());
        }
        inputs.push(g);
        if b != "default" {
            inputs.push(Path::new(b));
        }
        Avatar::bind(scene.cloud, &body_model, args.binding)?
    } else {
        bail!("give --default, or --gaussians FILE --body BODY");
    };
    avatar.write(out, &inputs)?;
    eprintln!("aha: wrote {} ({} Gaussians, {} joints)", out.display(), avatar.len(), avatar.parents.len());
    Ok(())
}

pub fn body(cmd: BodyCommand) -> Result<()> {
    match cmd {
        BodyCommand::ImportMakehuman { obj, rig, weights, out } => {
            let b = gs_avatar::makehuman::body_from_makehuman(&obj, &rig, &weights)?;
            gs_core::write_atomically(&out, |w| b.write_npz(w))?;
            eprintln!("aha: wrote {} ({} vertices, {} faces, {} joints)", out.display(), b.vertex_count(), b.faces.len(), b.joint_count());
            Ok(())
        }
        BodyCommand::Inspect { file } => {
            let b = gs_avatar::BodyModel::load_npz(&file)?;
            let (lo, hi) = b.bounds();
            println!("file:          {}", file.display());
            println!("kind:          {:?}", b.kind);
            println!("vertices:      {}   faces: {}", b.vertex_count(), b.faces.len());
            println!("bounds:        {lo:.4} .. {hi:.4}");
            println!("shape dirs:    {}", b.shapedirs.as_ref().map_or(0, |s| s.1));
            println!("pose dirs:     {}", if b.posedirs.is_some() { "yes" } else { "no" });
            println!("joints:        {}", b.joint_count());
            for (i, n) in b.joint_names.iter().enumerate() {
                let p = b.rest_joints[i];
                println!("  {i:>2} {n:<20} parent {:>3}  rest ({:.4}, {:.4}, {:.4})", b.parents[i], p.x, p.y, p.z);
            }
            Ok(())
        }
    }
}
