//! End-to-end runs of the `trainer` binary on tiny synthetic data.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("furlod-trainer-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer")).args(args).env("RUST_BACKTRACE", "0").output().unwrap()
}

fn ok(o: &Output) -> String {
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "failed: {out}\n{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn err(o: &Output) -> String {
    assert!(!o.status.success(), "unexpectedly succeeded: {}", String::from_utf8_lossy(&o.stdout));
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!e.contains("panicked"), "panicked: {e}");
    e
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn synth_train_eval_parity() {
    let d = tmpdir("e2e");
    let data = d.join("data.safetensors");
    let model = d.join("m.safetensors");
    ok(&trainer(&["synth", "--out", s(&data), "--count", "600", "--seed", "3"]));
    let out = ok(&trainer(&[
        "train", "--data", s(&data), "--out", s(&model), "--epochs", "3", "--batch-size", "64", "--seed", "5", "--quiet",
    ]));
    assert!(out.contains("3 epochs in"), "{out}");
    let csv = std::fs::read_to_string(d.join("m.loss.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "epoch,train_loss,val_loss,lr");
    assert_eq!(rows.len(), 4);
    for r in &rows[1..] {
        for v in r.split(',') {
            assert!(v.parse::<f64>().unwrap().is_finite());
        }
    }
    let png = image::open(d.join("m.loss.png")).unwrap();
    assert_eq!((png.width(), png.height()), (800, 500));

    let w = inference::Weights::from_bytes(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(w.metadata["seed"], "5");
    assert!(w.metadata["note"].starts_with("PLACEHOLDER"));
    assert!(w.metadata["training_data_hash"].starts_with("fnv1a64:"));

    let out = ok(&trainer(&["eval", "--model", s(&model), "--data", s(&data)]));
    assert!(out.contains("validation rows: 60"), "{out}");
    let out = ok(&trainer(&["eval", "--model", s(&model), "--data", s(&data), "--held-out"]));
    assert!(out.contains("validation rows: 600"), "{out}");

    // RDM-space error on one validation RDM of the dataset sequence (seed 1, sample 9); a flat map.
    let rdms = d.join("rdm");
    let k = 9;
    let point = simulator::dataset::map_point(&simulator::dataset::sequence(k, 1));
    let (nt, np) = (6, 12);
    let rdm = simulator::rdm::Rdm {
        data: ndarray::Array3::from_elem((3, nt, np), 0.02), a_d: 0.1, rays: 1,
        ..simulator::rdm::Rdm::zeros(nt, np, point.theta_i)
    };
    let info = serde_json::json!({ "sample": k, "a_d": 0.1, "rays": 1, "point": format!("{point:?}") });
    simulator::rdm::write(&rdms.join("sample-000009.safetensors"), &rdm, &info).unwrap();
    let out = ok(&trainer(&["eval", "--model", s(&model), "--rdm-dir", s(&rdms)]));
    assert!(out.contains("1 validation RDMs × 3 channels") && out.contains("all: network"), "{out}");
    let e = err(&trainer(&["eval", "--model", s(&model), "--rdm-dir", s(&rdms), "--rdm-seed", "2"]));
    assert!(e.contains("wrong --rdm-seed"), "{e}");
    let e = err(&trainer(&["eval", "--model", s(&model), "--rdm-dir", s(&d.join("none"))]));
    assert!(e.starts_with("error: cannot read RDM directory"), "{e}");

    let out = ok(&trainer(&["parity", "--model", s(&model), "--count", "9000"]));
    assert!(out.contains("on 9000 inputs") && out.contains("PASS"), "{out}");
    let out = ok(&trainer(&["parity", "--model", s(&model), "--count", "2000", "--portable"]));
    assert!(out.contains("portable path") && out.contains("PASS"), "{out}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn embedded_default_model_passes_parity() {
    let out = ok(&trainer(&["parity", "--count", "9000"]));
    assert!(out.contains("PASS"), "{out}");
}

#[test]
fn bad_inputs_give_clear_errors_and_nonzero_exit() {
    let d = tmpdir("bad");
    let junk = d.join("junk.safetensors");
    std::fs::write(&junk, b"definitely not safetensors").unwrap();
    let model = d.join("m.safetensors");
    let e = err(&trainer(&["train", "--data", s(&junk), "--out", s(&model), "--quiet"]));
    assert!(e.starts_with(&format!("error: dataset shard {}: not a safetensors file", s(&junk))), "{e}");
    assert!(!model.exists());

    let missing = d.join("missing.safetensors");
    let e = err(&trainer(&["train", "--data", s(&missing), "--out", s(&model), "--quiet"]));
    assert!(e.starts_with(&format!("error: dataset shard {}: cannot read", s(&missing))), "{e}");

    let e = err(&trainer(&["parity", "--model", s(&junk), "--count", "10"]));
    assert!(e.starts_with("error: weights file: not a safetensors file"), "{e}");

    // A dataset file given as a model: valid safetensors, wrong contents.
    let data = d.join("data.safetensors");
    ok(&trainer(&["synth", "--out", s(&data), "--count", "20"]));
    let e = err(&trainer(&["parity", "--model", s(&data), "--count", "10"]));
    assert_eq!(e.trim_end(), "error: weights file: metadata `format` is `furlod-aggregated-dataset`, expected `furlod-aggregated-mlp`");
    let e = err(&trainer(&["train", "--data", s(&data), "--out", s(&model), "--val-fraction", "1.5", "--quiet"]));
    assert_eq!(e.trim_end(), "error: validation fraction 1.5 must lie in (0, 1)");
    std::fs::remove_dir_all(&d).unwrap();
}
