//! Replays every file of the fuzz corpus through both targets' checks on stable Rust, as rustls
//! replays its fuzz corpora: what a fuzz run once found stays fixed.
//! `cargo test --manifest-path fuzz/Cargo.toml` (scripts/test.sh runs it).

#[test]
fn every_corpus_file_passes_both_checks() {
    let mut files = 0;
    for target in ["load", "load_resealed"] {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("corpus")
            .join(target);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            let data = std::fs::read(&path).unwrap();
            lavl_fuzz::check_blob(&data);
            lavl_fuzz::check_resealed(&data);
            files += 1;
        }
    }
    // The seed corpus alone has 7 files (fuzz/src/make_corpus.rs).
    assert!(files >= 7, "found {files} corpus files");
}

/// Every file of `corpus/NAME` through `check`; returns how many there were.
fn replay(name: &str, check: fn(&[u8])) -> usize {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(name);
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let data = std::fs::read(entry.unwrap().path()).unwrap();
        check(&data);
        files += 1;
    }
    files
}

#[test]
fn every_npz_corpus_file_passes_the_check() {
    // 7 seeds from make-corpus, plus what fuzz runs kept.
    let files = replay("npz", lavl_fuzz::check_npz);
    assert!(files >= 7, "found {files} corpus files");
}

#[test]
fn every_checkpoint_corpus_file_passes_the_check() {
    // 3 seeds from lavl-train (fuzz/README.md), plus what fuzz runs kept.
    let files = replay("checkpoint", lavl_fuzz::check_checkpoint);
    assert!(files >= 3, "found {files} corpus files");
}

#[test]
fn every_config_corpus_file_passes_the_check() {
    // 8 project TOMLs, 3 agents' JSON and 3 hand-written seeds, plus what fuzz runs kept.
    let files = replay("config", lavl_fuzz::check_config);
    assert!(files >= 14, "found {files} corpus files");
}

#[test]
fn the_checkpoint_seeds_export() {
    // The check must see real checkpoints, not only malformed bytes.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/checkpoint");
    for agent in ["lavl", "hiql", "gcivl"] {
        let b = std::fs::read(dir.join(format!("{agent}-tiny.safetensors"))).unwrap();
        let opts = lavl_exporter::ExportOptions::default();
        lavl_exporter::export(&b, &opts).unwrap_or_else(|e| panic!("{agent}: {e}"));
    }
}

#[test]
fn resealing_gets_a_mutated_blob_past_the_crc() {
    // A flipped byte in a valid blob's header: the raw blob fails on its CRC, the resealed one
    // on what the byte now says (or loads), never on the CRC.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/load");
    let mut blob = std::fs::read(dir.join("hierarchical-value.bin")).unwrap();
    blob[40] ^= 0x10;
    let raw = lavl_runtime::Model::weights_len(&blob)
        .map(|_| ())
        .unwrap_err();
    assert!(
        matches!(raw, lavl_runtime::LoadError::CrcMismatch { .. }),
        "{raw:?}"
    );
    lavl_runtime::blob::write::reseal(&mut blob);
    if let Err(e) = lavl_runtime::Model::weights_len(&blob) {
        assert!(
            !matches!(e, lavl_runtime::LoadError::CrcMismatch { .. }),
            "{e:?}"
        );
    }
}
