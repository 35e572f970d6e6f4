//! DART's checkpoint formats, read through the real `.pt` and pickle paths and compared with the reference arrays.

use gs_core::Artifact;
use motion_latent::pt;

#[test]
fn tiny_checkpoints_match_the_golden_weights() {
    let golden_path = aha_testkit::shared_or_skip!("golden/dart/dart_tiny_golden.safetensors");
    let golden = Artifact::open(&golden_path).unwrap();
    for (file, prefix) in [("golden/dart/tiny_checkpoints/mvae/tiny_vae/checkpoint_000001.pt", "vae."), ("golden/dart/tiny_checkpoints/mld_denoiser/tiny_den/checkpoint_000001.pt", "den.")] {
        let path = aha_testkit::shared_or_skip!(file);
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
        let e = pt::read_pt_bytes(bytes[..cut].to_vec());
        assert!(e.is_err(), "cut at {cut}");
    }
    let e = pt::read_pt(std::path::Path::new("/nonexistent/ckpt.pt")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/ckpt.pt"), "{e}");
}
