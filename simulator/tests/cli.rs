//! Bad input to the simulator's commands: a clear message and a non-zero exit, never a panic.

use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_simulator")).args(args).output().expect("runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn out_of_range_flags_are_refused_with_their_names() {
    let cases: [(&[&str], &str); 6] = [
        (&["rdm", "--theta-i", "2"], "error: --theta-i = 2 must lie in [-π/2, π/2] (radians)"),
        (&["rdm", "--rho", "0.9"], "error: bundle density ρ = 0.9 must lie in [0.001, 0.7]"),
        (&["rdm", "--n", "0"], "error: bundle fiber count N = 0 must be at least 1"),
        (&["rdm", "--preset", "wolf"], "error: unknown fiber preset `wolf`; known presets: red-fox, example-b, dark, light, lossless"),
        (&["fit", "--fiber", "kappa=1.5"], "error: fiber parameter `kappa` = 1.5 is outside its valid range [0, 0.999]"),
        (&["dataset", "--shard", "3/2"], "error: --shard `3/2` must be i/n with 0 ≤ i < n"),
    ];
    for (args, expect) in cases {
        let (code, err) = run(args);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.starts_with(expect), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}");
    }
}
