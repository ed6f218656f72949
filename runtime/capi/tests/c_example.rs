//! Compiles `examples/controller.c` with gcc against the static library, runs it on a random
//! blob, and checks its actions and values against the Rust API on the same inputs.
//!
//! `cargo test` builds this crate as an rlib only: build the static library first with
//! `cargo build --release -p lavl-capi` (scripts/test.sh does).

use std::path::{Path, PathBuf};
use std::process::Command;

use lavl_runtime::random::RandomArch;
use lavl_runtime::{Model, Policy};

/// The directory holding `liblavl.a`: the test binary lives in `<profile>/deps/`.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

fn compile(out: &Path) {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lib = profile_dir().join("liblavl.a");
    assert!(
        lib.exists(),
        "{} not built: run cargo build --release -p lavl-capi first",
        lib.display()
    );
    let status = Command::new("gcc")
        .args([
            "-O2",
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
        ])
        .arg("-I")
        .arg(manifest.join("include"))
        .arg(manifest.join("examples/controller.c"))
        .arg(&lib)
        .args(["-lm", "-lpthread", "-ldl", "-o"])
        .arg(out)
        .status()
        .expect("gcc must be installed to build the C example");
    assert!(status.success(), "gcc failed");
}

fn check(arch: RandomArch, steps: usize) {
    let dir =
        std::env::temp_dir().join(format!("lavl-capi-{}-{}", std::process::id(), arch.obs_dim));
    std::fs::create_dir_all(&dir).unwrap();
    let exe = dir.join("controller");
    compile(&exe);
    let blob = arch.blob(42).unwrap();
    let path = dir.join("model.bin");
    std::fs::write(&path, &blob).unwrap();
    let out = Command::new(&exe)
        .arg(&path)
        .arg(steps.to_string())
        .output()
        .unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        out.status.success(),
        "controller failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let mut storage = vec![0.0f32; Model::weights_len(&blob).unwrap()];
    let model = Model::load_into(&blob, &mut storage).unwrap();
    let m = model.meta();
    let mut policy = Policy::new(&model);
    let lines: Vec<&str> = stdout.lines().filter(|l| l.starts_with("step ")).collect();
    assert_eq!(lines.len(), steps, "{stdout}");
    for (t, line) in lines.iter().enumerate() {
        let obs: Vec<f32> = (0..m.obs_dim)
            .map(|i| 0.01f32 * i as f32 * (t + 1) as f32 - 0.1)
            .collect();
        let goal: Vec<f32> = (0..m.goal_dim).map(|i| 0.5f32 - 0.02 * i as f32).collect();
        let mut action = vec![0.0f32; m.action_dim];
        policy.step(&obs, &goal, &mut action).unwrap();
        let nums: Vec<f32> = line
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect();
        // nums = [t, actions..., value?]
        for (i, a) in action.iter().enumerate() {
            assert!(
                (nums[1 + i] - a).abs() <= 1e-6,
                "step {t} action {i}: C {} Rust {a}",
                nums[1 + i]
            );
        }
        if m.has_value {
            let v = policy.value(&obs, &goal).unwrap();
            assert!((nums[1 + m.action_dim] - v).abs() <= 1e-5 * v.abs().max(1.0));
        }
    }
    assert!(
        stdout.contains("nan observation: non-finite observation or goal, action kept: 1"),
        "{stdout}"
    );
    assert!(
        stdout.contains("corrupted blob: invalid model blob: payload CRC-32 mismatch"),
        "{stdout}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn c_controller_matches_rust_on_antmaze_blob() {
    check(RandomArch::antmaze(), 5);
}

#[test]
fn c_controller_matches_rust_on_flat_policy_without_value() {
    let arch = RandomArch {
        flat: true,
        value: false,
        ..RandomArch::pointmaze_small()
    };
    check(arch, 3);
}
