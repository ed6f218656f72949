//! Writes the seed corpus of the `load` target: small valid blobs of each policy kind and a few
//! near misses. `cargo run --manifest-path fuzz/Cargo.toml --bin make-corpus` regenerates it.

use lavl_runtime::random::RandomArch;

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/load");
    std::fs::create_dir_all(&dir).unwrap();
    let tiny = |flat: bool, value: bool| RandomArch {
        hidden: vec![8, 4],
        latent_dim: 4,
        subgoal_dim: 3,
        flat,
        value,
        ..RandomArch::pointmaze_small()
    };
    let seeds = [
        ("hierarchical-value", tiny(false, true).blob(1).unwrap()),
        ("hierarchical", tiny(false, false).blob(2).unwrap()),
        ("flat", tiny(true, false).blob(3).unwrap()),
    ];
    for (name, blob) in &seeds {
        std::fs::write(dir.join(format!("{name}.bin")), blob).unwrap();
        std::fs::write(dir.join(format!("{name}-truncated.bin")), &blob[..blob.len() / 2]).unwrap();
    }
    let mut flipped = seeds[0].1.clone();
    flipped[40] ^= 0x10;
    std::fs::write(dir.join("bad-crc.bin"), flipped).unwrap();
    println!("wrote {} seeds to {}", seeds.len() * 2 + 1, dir.display());
}
