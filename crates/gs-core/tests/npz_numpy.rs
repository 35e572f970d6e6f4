//! numpy reads the `.npz` files gs-core writes, and gs-core reads numpy's (skipped without python3 + numpy).

use gs_core::npz::{NpyArray, NpyData, read_npz, write_npz};
use std::process::Command;

fn numpy_available() -> bool {
    Command::new("python3").args(["-c", "import numpy"]).status().is_ok_and(|s| s.success())
}

#[test]
fn numpy_round_trip() {
    if !numpy_available() {
        eprintln!("skipping: python3 with numpy is not available");
        return;
    }
    let dir = aha_testkit::scratch_dir("npz-numpy");
    let ours = dir.join("ours.npz");
    let arrays = [
        ("poses", NpyArray { shape: vec![2, 3], data: NpyData::F64(vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]) }),
        ("gender", NpyArray { shape: vec![], data: NpyData::Str(vec!["neutral".into()]) }),
        ("parents", NpyArray { shape: vec![3], data: NpyData::I64(vec![-1, 0, 1]) }),
    ];
    write_npz(std::fs::File::create(&ours).unwrap(), &arrays, true).unwrap();
    let theirs = dir.join("theirs.npz");
    let script = format!(
        "import numpy as np\nd=np.load(r'{}')\nassert d['poses'].shape==(2,3) and abs(d['poses'][1,2]-0.6)<1e-12\nassert str(d['gender'])=='neutral'\nassert list(d['parents'])==[-1,0,1]\nnp.savez_compressed(r'{}', a=np.arange(6,dtype='<i4').reshape(2,3), b=np.asfortranarray(np.arange(6.).reshape(2,3)), c=np.array('female'), d=np.ones(3,dtype='>f4'))\n",
        ours.display(),
        theirs.display()
    );
    let out = Command::new("python3").args(["-c", &script]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let back = read_npz(&theirs).unwrap();
    assert_eq!(back["a"].data, NpyData::I64(vec![0, 1, 2, 3, 4, 5]));
    assert_eq!(back["b"].data, NpyData::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]));
    assert_eq!(back["c"].data, NpyData::Str(vec!["female".into()]));
    assert_eq!(back["d"].data, NpyData::F32(vec![1.0; 3]));
}
