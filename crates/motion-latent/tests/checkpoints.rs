//! DART's checkpoint formats, read through the real `.pt` and pickle paths and compared with the reference arrays.

use gs_core::Artifact;
use motion_latent::pt;

#[test]
fn tiny_checkpoints_match_the_golden_weights() {
    let golden_path = aha_testkit::shared_or_skip!("golden/dart/dart_tiny_golden.safetensors");
    let golden = Artifact::open(&golden_path).unwrap();
    for (file, prefix) in [
        ("golden/dart/tiny_checkpoints/mvae/tiny_vae/checkpoint_000001.pt", "vae."),
        ("golden/dart/tiny_checkpoints/mld_denoiser/tiny_den/checkpoint_000001.pt", "den."),
    ] {
        let path = aha_testkit::shared_or_skip!(file, continue);
        let ckpt = pt::read_pt(&path).unwrap();
        assert!(matches!(ckpt.get("num_steps"), Some(pt::Value::Int(1))), "{file}: num_steps");
        let sd = pt::state_dict(&ckpt).unwrap();
        let mut compared = 0;
        for name in golden.tensors.keys().filter(|k| k.starts_with(prefix)) {
            let key = &name[prefix.len()..];
            let t = sd.get(key).unwrap_or_else(|| panic!("{file}: missing {key}"));
            let want = golden.read_f32(name).unwrap();
            assert_eq!(t.shape, golden.tensors[name].shape, "{key}");
            assert_eq!(t.data, want, "{key}");
            compared += 1;
        }
        assert!(compared > 30, "{file}: {compared}");
    }
}

#[test]
fn mean_std_pickle_reads_to_the_expected_arrays() {
    let path = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mean_std_h2_f8.pkl");
    let expected = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mean_std_h2_f8.expected.npz");
    let v = pt::read_pickle(&path).unwrap();
    let pt::Value::Tuple(items) = v else { panic!("not a tuple: {v:?}") };
    let npz = aha_testkit::read_npz(&expected);
    for (item, key) in items.iter().zip(["mean", "std"]) {
        let pt::Value::Tensor(t) = item else { panic!("{key} is not a tensor") };
        assert_eq!(t.shape, vec![1, 1, 276]);
        let want: Vec<f32> = npz[key].data.iter().map(|&x| x as f32).collect();
        assert_eq!(t.data, want, "{key}");
    }
}

#[test]
fn damaged_checkpoints_are_errors() {
    let path = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mvae/tiny_vae/checkpoint_000001.pt");
    let bytes = std::fs::read(&path).unwrap();
    for cut in [10, bytes.len() / 2, bytes.len() - 30] {
        let e = pt::read_pt_bytes(&path, bytes[..cut].to_vec()).unwrap_err().to_string();
        assert!(e.starts_with(&path.display().to_string()), "cut at {cut}: {e}");
    }
    let e = pt::read_pt(std::path::Path::new("/nonexistent/ckpt.pt")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/ckpt.pt"), "{e}");
}

/// `golden/dart/dart_state_dicts.txt` / `dart_policy_state_dict.txt`: sections of `  key (d0, d1, ...)` lines.
fn read_listing(text: &str) -> Vec<Vec<(String, Vec<usize>)>> {
    let mut sections: Vec<Vec<(String, Vec<usize>)>> = vec![Vec::new()];
    for line in text.lines() {
        if line.starts_with("==") {
            if !sections.last().unwrap().is_empty() {
                sections.push(Vec::new());
            }
            continue;
        }
        let Some((key, shape)) = line.trim().split_once(" (") else { continue };
        let Some(shape) = shape.strip_suffix(')') else { continue };
        let dims: Vec<usize> = shape.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
        sections.last_mut().unwrap().push((key.to_string(), dims));
    }
    sections
}

#[test]
fn full_size_architecture_has_dart_keys_and_shapes() {
    use motion_latent::config::{denoiser_keys, policy_keys, vae_keys};
    use motion_latent::model::{DenoiserConfig, VaeConfig};
    let listing = std::fs::read_to_string(aha_testkit::shared_or_skip!("golden/dart/dart_state_dicts.txt")).unwrap();
    let sections = read_listing(&listing);
    assert_eq!(sections.len(), 2);
    let vae = VaeConfig::DART;
    let den = DenoiserConfig::DART;
    let sorted = |mut v: Vec<(String, Vec<usize>)>| {
        v.sort();
        v
    };
    assert_eq!(sorted(vae_keys(&vae)), sorted(sections[0].clone()));
    assert_eq!(sections[0].len(), 197);
    assert_eq!(sorted(denoiser_keys(&den)), sorted(sections[1].clone()));
    assert_eq!(sections[1].len(), 110);
    let policy = std::fs::read_to_string(aha_testkit::shared_or_skip!("golden/dart/dart_policy_state_dict.txt")).unwrap();
    let p = read_listing(&policy);
    assert_eq!(sorted(policy_keys(2, 276, 512, 512, 256)), sorted(p[0].clone()));
    let params: usize = p[0].iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    assert_eq!(params, 3_831_809);
}

#[test]
fn tiny_checkpoint_folders_load_strictly() {
    use motion_latent::config::{check_keys, denoiser_config, denoiser_keys, vae_config, vae_keys};
    let vae_yaml = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mvae/tiny_vae/args_read.yaml");
    let den_yaml = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mld_denoiser/tiny_den/args_read.yaml");
    let vc = vae_config(&vae_yaml).unwrap();
    assert_eq!((vc.h_dim, vc.ff_size, vc.num_layers, vc.num_heads, vc.latent_tokens, vc.latent_width), (32, 64, 3, 4, 1, 16));
    let dc = denoiser_config(&den_yaml).unwrap();
    assert_eq!((dc.h_dim, dc.ff_size, dc.num_layers, dc.num_heads, dc.history, dc.nfeats, dc.latent_width), (32, 64, 2, 4, 2, 276, 16));
    let vae_w = pt::state_dict(&pt::read_pt(&vae_yaml.with_file_name("checkpoint_000001.pt")).unwrap()).unwrap();
    let den_w = pt::state_dict(&pt::read_pt(&den_yaml.with_file_name("checkpoint_000001.pt")).unwrap()).unwrap();
    check_keys(&vae_w, &vae_keys(&vc), "vae").unwrap();
    check_keys(&den_w, &denoiser_keys(&dc), "denoiser").unwrap();
    // A mismatch names the key.
    let mut broken = vae_w.clone();
    broken.remove("final_layer.bias");
    broken.insert("extra.weight".into(), broken["latent_std"].clone());
    let e = check_keys(&broken, &vae_keys(&vc), "vae").unwrap_err().to_string();
    assert!(e.contains("missing `final_layer.bias`") && e.contains("unexpected `extra.weight`"), "{e}");
}
