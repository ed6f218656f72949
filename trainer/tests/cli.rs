//! The `lavl-train` binary end to end: config file, run folder, metrics, `--resume`.

mod common;

use std::process::Command;

use common::{fresh_dir, logged_steps, write_line_dataset, write_small_config};
use lavl_trainer::checkpoint::Checkpoint;

fn train(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_lavl-train"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "lavl-train {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn config_file_run_folder_and_resume() {
    let root = fresh_dir("cli");
    let data = root.join("line.npz");
    write_line_dataset(&data, 8, 1);
    write_line_dataset(&root.join("line-val.npz"), 2, 2);
    let out = root.join("run");
    let config = root.join("config.toml");
    let extra = "val_batch_size = 16\nlog_interval = 5\ncheckpoint_interval = 10\nseed = 3\n";
    write_small_config(&config, &data, extra);
    let out_s = out.to_str().unwrap();
    let config_s = config.to_str().unwrap();
    train(&[
        "--config",
        config_s,
        "--out",
        out_s,
        "--steps",
        "20",
        "--no-progress",
    ]);
    assert_eq!(logged_steps(&out), vec![5, 10, 15, 20]);
    let line: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(out.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    for key in [
        "value/ivl_loss",
        "value/delta",
        "high_actor/adv_mean",
        "grad_norm",
        "val/value/loss",
        "steps_per_s",
    ] {
        assert!(line[key].is_number(), "metrics line lacks {key}: {line}");
    }
    let effective: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(effective["value_hidden"], serde_json::json!([16, 16]));
    assert_eq!(effective["lr"], serde_json::json!(1e-4), "the preset's lr");
    assert_eq!(
        effective["steps"],
        serde_json::json!(20),
        "the flag overrides"
    );

    train(&[
        "--dataset",
        data.to_str().unwrap(),
        "--out",
        out_s,
        "--resume",
        "--steps",
        "30",
        "--no-progress",
    ]);
    assert_eq!(logged_steps(&out), vec![5, 10, 15, 20, 25, 30]);
    let ck = Checkpoint::read(&out.join("checkpoint.safetensors")).unwrap();
    assert_eq!(ck.u64s["train.step"], vec![30]);
    assert_eq!(ck.config(&out).unwrap().value_hidden, vec![16, 16]);

    // Unknown config fields are refused by name.
    std::fs::write(&config, "value_hiden = [4]\n").unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_lavl-train"))
        .args([
            "--config",
            config_s,
            "--dataset",
            data.to_str().unwrap(),
            "--out",
            out_s,
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("value_hiden"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn backends_this_build_lacks_are_refused_by_name() {
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_lavl-train"))
            .args(args)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = run(&["bench", "--backend", "cuda"]);
    assert!(!ok);
    assert!(
        err.contains("expected flex or wgpu, found \"cuda\""),
        "{err}"
    );
    if !cfg!(feature = "wgpu") {
        let (ok, err) = run(&["bench", "--backend", "wgpu", "--size", "small"]);
        assert!(!ok);
        assert!(
            err.contains("backend") && err.contains("--features wgpu"),
            "{err}"
        );
    }
}

#[test]
fn config_errors_name_the_field_what_was_expected_and_found() {
    let root = fresh_dir("cfg");
    let data = root.join("d.npz");
    write_line_dataset(&data, 4, 1);
    let run = |config: &str, name: &str| {
        let path = root.join(name);
        std::fs::write(&path, config).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_lavl-train"))
            .arg("--dataset")
            .arg(&data)
            .args([
                "--agent",
                "lavl",
                "--steps",
                "1",
                "--no-progress",
                "--config",
            ])
            .arg(&path)
            .arg("--out")
            .arg(root.join("run"))
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = run("batch_size = \"big\"\n", "wrong-type.toml");
    assert!(
        err.contains("config field `batch_size`") && err.contains("\"big\""),
        "{err}"
    );
    let err = run("batch_sizee = 4\n", "unknown.toml");
    assert!(
        err.contains("config field `batch_sizee`: unknown") && err.contains("batch_size"),
        "{err}"
    );
    let err = run("{\"lr\": [1]}", "wrong-type.json");
    assert!(err.contains("config field `lr`"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}
