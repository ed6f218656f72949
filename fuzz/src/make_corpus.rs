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
    config_seeds();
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

/// The project's own config files (docs/results/*.toml), each agent's defaults as JSON (a run's
/// `config.json`), and a few hand-written ones, among them nested fields and every flag-like key.
fn config_seeds() {
    use lavl_train_config::{AgentKind, Config};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("corpus/config");
    std::fs::create_dir_all(&dir).unwrap();
    let mut n = 0;
    for entry in std::fs::read_dir(root.join("../docs/results")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
            n += 1;
        }
    }
    for agent in [AgentKind::Lavl, AgentKind::Hiql, AgentKind::Gcivl] {
        let c = Config::preset(agent, "pointmaze-giant-stitch", false).unwrap();
        let json = serde_json::to_string_pretty(&c).unwrap();
        std::fs::write(dir.join(format!("{}.json", agent.as_str())), json).unwrap();
        n += 1;
    }
    let hand = [
        (
            "flags.toml",
            "preset = \"antmaze-large-stitch\"\nminimal_tuning = true\ndataset = \"d.npz\"\nout = \"run\"\nagent = \"hiql\"\n",
        ),
        (
            "nested.toml",
            "[value_goals]\np_cur = 0.2\np_traj = 0.3\np_rand = 0.5\ngeom = false\n\n[actor_goals]\np_cur = 0.0\np_traj = 1.0\np_rand = 0.0\ngeom = true\n",
        ),
        (
            "enums.json",
            "{\"continuity\": \"paper\", \"value_arch\": \"iqe\", \"subgoals\": \"xy_direction\", \"grad_clip\": null, \"goal_dims\": 2}",
        ),
    ];
    for (name, text) in hand {
        std::fs::write(dir.join(name), text).unwrap();
        n += 1;
    }
    println!("wrote {n} seeds to {}", dir.display());
}
