//! The `lavl-export` binary: export, then `inspect` on the result and on damaged copies.

mod common;

use std::process::Command;

use common::{Arch, Ckpt};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lavl-export"))
}

fn stdout(c: &mut Command) -> (bool, String, String) {
    let out = c.output().unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn export_then_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("model.safetensors");
    let out = dir.path().join("antmaze.bin");
    std::fs::write(&ck, Ckpt::random(&Arch::antmaze_like(), 1).bytes()).unwrap();

    let (ok, _, err) = stdout(bin().arg(&ck).arg("--out").arg(&out));
    assert!(ok, "{err}");
    assert!(err.contains("high_actor, low_actor"), "{err}");
    assert!(err.contains("--with-value"), "{err}");
    let blob = std::fs::read(&out).unwrap();
    lavl_exporter::validate(&blob).unwrap();

    let (ok, text, err) = stdout(bin().arg("inspect").arg(&out));
    assert!(ok, "{err}");
    let crc = u32::from_le_bytes(blob[20..24].try_into().unwrap());
    for want in [
        "format version 1",
        &format!("{} bytes", blob.len()),
        &format!("{crc:#010x} (valid)"),
        "antmaze-medium-navigate-v0",
        "obs 29, goal 29, action 8, subgoal 10",
        "subgoal_steps 25, discount 0.99",
        "high_actor   58 -> 96 -> 64 -> 80 -> 10",
        "low_actor    39 -> 96 -> 64 -> 80 -> 8",
        "f32",
        "dataset antmaze-medium-navigate-v0.npz, train_steps 1000",
        "absent (exported without --with-value)",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }
    assert!(!text.contains("value_state"), "{text}");

    // With value networks.
    let (ok, _, err) = stdout(bin().arg(&ck).arg("-o").arg(&out).arg("--with-value"));
    assert!(ok, "{err}");
    let (_, text, _) = stdout(bin().arg("inspect").arg(&out));
    assert!(
        text.contains("value_state  29 -> 96 -> 64 -> 80 -> 16"),
        "{text}"
    );
    assert!(text.contains("layer_norm 3/4 layers"), "{text}");

    // Reduced precision: the dtype shows per network, the blob shrinks.
    let f32_len = std::fs::read(&out).unwrap().len();
    let (ok, _, err) =
        stdout(
            bin()
                .arg(&ck)
                .arg("-o")
                .arg(&out)
                .args(["--with-value", "--dtype", "i8"]),
        );
    assert!(ok, "{err}");
    assert!(err.contains("i8 weights"), "{err}");
    let (_, text, _) = stdout(bin().arg("inspect").arg(&out));
    assert!(
        text.contains("high_actor   58 -> 96 -> 64 -> 80 -> 10   i8"),
        "{text}"
    );
    assert!(std::fs::read(&out).unwrap().len() < f32_len / 2);
    let (ok, _, err) = stdout(bin().arg(&ck).arg("-o").arg(&out).args(["--dtype", "f64"]));
    assert!(!ok && err.contains("f32, f16, bf16, i8"), "{err}");
}

#[test]
fn inspect_names_the_error_of_malformed_blobs() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("model.safetensors");
    let out = dir.path().join("good.bin");
    std::fs::write(&ck, Ckpt::random(&Arch::antmaze_like(), 2).bytes()).unwrap();
    assert!(stdout(bin().arg(&ck).arg("--out").arg(&out)).0);
    let good = std::fs::read(&out).unwrap();

    let mut flipped = good.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 1;
    let mut magic = good.clone();
    magic[0] = b'X';
    let mut version = good.clone();
    version[8] = 9;
    let mut trailing = good.clone();
    trailing.push(0);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty", vec![], "empty"),
        ("truncated", good[..good.len() / 2].to_vec(), "truncated"),
        ("crc", flipped, "CRC"),
        ("magic", magic, "magic"),
        ("version", version, "version"),
        ("trailing", trailing, "trailing"),
    ];
    for (file, bytes, want) in cases {
        let path = dir.path().join(format!("{file}.bin"));
        std::fs::write(&path, bytes).unwrap();
        let (ok, text, _) = stdout(bin().arg("inspect").arg(&path));
        assert!(!ok, "{file}: inspect accepted a malformed blob");
        assert!(text.contains("rejected:"), "{file}: {text}");
        assert!(
            text.to_lowercase().contains(&want.to_lowercase()),
            "{file}: expected {want:?} in {text}"
        );
    }
}

#[test]
fn export_errors_name_the_problem_and_leave_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("model.safetensors");
    let out = dir.path().join("out.bin");
    let mut c = Ckpt::random(&Arch::antmaze_like(), 3);
    c.meta.remove("action_high");
    std::fs::write(&ck, c.bytes()).unwrap();
    let (ok, _, err) = stdout(bin().arg(&ck).arg("--out").arg(&out));
    assert!(!ok);
    assert!(
        err.contains("action_high") && err.contains("missing"),
        "{err}"
    );
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "temporary file left behind"
    );

    let (ok, _, err) = stdout(
        bin()
            .arg(dir.path().join("nope.safetensors"))
            .arg("-o")
            .arg(&out),
    );
    assert!(!ok && err.contains("nope.safetensors"), "{err}");
}

#[test]
fn convert_writes_the_dtype_asked_for_and_refuses_a_converted_source() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("model.safetensors");
    let f32_bin = dir.path().join("m.bin");
    let i8_bin = dir.path().join("m-i8.bin");
    std::fs::write(&ck, Ckpt::random(&Arch::antmaze_like(), 2).bytes()).unwrap();
    let (ok, _, err) = stdout(bin().arg(&ck).arg("--out").arg(&f32_bin));
    assert!(ok, "{err}");

    let (ok, _, err) = stdout(
        bin()
            .args(["convert", "--dtype", "i8", "--out"])
            .arg(&i8_bin)
            .arg(&f32_bin),
    );
    assert!(ok, "{err}");
    assert!(err.contains("i8 weights"), "{err}");
    let (ok, text, err) = stdout(bin().arg("inspect").arg(&i8_bin));
    assert!(ok, "{err}");
    assert!(text.contains("i8"), "{text}");

    let (ok, _, err) = stdout(
        bin()
            .args(["convert", "--dtype", "f16", "--out"])
            .arg(dir.path().join("again.bin"))
            .arg(&i8_bin),
    );
    assert!(!ok);
    assert!(
        err.contains("expected F32 in the source blob, found I8"),
        "{err}"
    );
    assert!(!dir.path().join("again.bin").exists());
}
