//! Writes the seed corpora of the `load` target (small valid blobs of each policy kind and a few
//! near misses) and of the `npz` target (small states, trajectories and dataset archives, stored
//! and deflated, and a bare `.npy`). `cargo run --manifest-path fuzz/Cargo.toml --bin
//! make-corpus` regenerates them; the `checkpoint` seeds come from `lavl-train` (fuzz/README.md).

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
        std::fs::write(
            dir.join(format!("{name}-truncated.bin")),
            &blob[..blob.len() / 2],
        )
        .unwrap();
    }
    let mut flipped = seeds[0].1.clone();
    flipped[40] ^= 0x10;
    std::fs::write(dir.join("bad-crc.bin"), flipped).unwrap();
    println!("wrote {} seeds to {}", seeds.len() * 2 + 1, dir.display());
    npz_seeds();
}

fn npz_seeds() {
    use lavl_datafiles::npy::{self, Array, Data};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/npz");
    std::fs::create_dir_all(&dir).unwrap();
    let obs = Array::f32_2d(3, 2, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    let sets: [(&str, Vec<(&str, Array)>); 3] = [
        (
            "states",
            vec![
                ("observations", obs.clone()),
                ("goal", Array::vector(Data::F64(vec![1.0, 2.0]))),
            ],
        ),
        (
            "trajectories",
            vec![
                ("observations", obs.clone()),
                ("goals", Array::f32_2d(3, 2, vec![9.0; 6])),
                ("episode_offsets", Array::vector(Data::I64(vec![0, 3]))),
                ("success", Array::vector(Data::Bool(vec![true]))),
            ],
        ),
        (
            "dataset",
            vec![
                ("observations", obs.clone()),
                ("actions", Array::f32_2d(3, 1, vec![0.5, -0.5, 0.0])),
                (
                    "terminals",
                    Array::vector(Data::Bool(vec![false, false, true])),
                ),
            ],
        ),
    ];
    for (name, arrays) in &sets {
        let refs: Vec<(&str, &Array)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
        npy::write_npz(&dir.join(format!("{name}-deflated.npz")), &refs).unwrap();
        // Stored members, as `np.savez` writes them: mutations hit the .npy headers directly.
        let mut z = zip::ZipWriter::new(
            std::fs::File::create(dir.join(format!("{name}-stored.npz"))).unwrap(),
        );
        let opts =
            zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Stored);
        for (n, a) in arrays {
            z.start_file(format!("{n}.npy"), opts).unwrap();
            std::io::Write::write_all(&mut z, &a.to_npy_bytes()).unwrap();
        }
        z.finish().unwrap();
    }
    std::fs::write(dir.join("bare.npy"), obs.to_npy_bytes()).unwrap();
    println!("wrote {} seeds to {}", 2 * sets.len() + 1, dir.display());
}
