//! The Rust runtime's own outputs for the Python package's tests (`python/tests`): random blobs
//! of every dtype and kind, inputs, and what `lavl_runtime` computes from them on every kernel
//! set this CPU runs; plus malformed blobs with the loader's message for each.
//!
//! `cargo run --release -p lavl-python --example reference -- OUT_DIR` writes `OUT_DIR/manifest.json`
//! and the `.bin` / `.npy` files it names. The tests load each blob with `lavl.Policy` on the same
//! kernel set and compare every output bit for bit.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use lavl_runtime::blob::write::{assemble, reseal};
use lavl_runtime::blob::{self, DType, Header};
use lavl_runtime::random::{RandomArch, SplitMix64};
use lavl_runtime::{Kernels, LoadError, Model, Policy, StepError};

// The Python exceptions' `kind`, computed by the module's own code.
#[path = "../src/variant.rs"]
mod variant;
use variant::variant;

/// Rows of inputs per case.
const ROWS: usize = 64;

fn main() {
    let out = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            eprintln!("usage: reference OUT_DIR");
            std::process::exit(2);
        });
    if let Err(e) = run(&out) {
        eprintln!("reference: {e}");
        std::process::exit(1);
    }
}

/// Writes a float32 `.npy` (format 1.0, C order): what `numpy.load` reads.
fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    let a = lavl_datafiles::npy::Array {
        shape: shape.to_vec(),
        data: lavl_datafiles::npy::Data::F32(data.to_vec()),
    };
    lavl_datafiles::npy::write_npy(path, &a).map_err(std::io::Error::other)
}

/// A JSON string literal.
fn js(s: &str) -> String {
    let mut o = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(o, "\\u{:04x}", c as u32);
            }
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

fn random_rows(rng: &mut SplitMix64, rows: usize, cols: usize, scale: f32) -> Vec<f32> {
    (0..rows * cols)
        .map(|_| rng.uniform(-scale, scale))
        .collect()
}

/// Loads `blob` as the runtime's zero-copy loader does (`Model::from_bytes` on a 4-byte aligned
/// copy) and switches to `kernels`; None when this CPU cannot run them.
fn with_model<R>(blob: &[u8], kernels: Kernels, f: impl FnOnce(&Model<'_>) -> R) -> Option<R> {
    let mut words = vec![0u32; blob.len().div_ceil(4)];
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
    bytes[..blob.len()].copy_from_slice(blob);
    let mut model = Model::from_bytes(&bytes[..blob.len()]).expect("a valid random blob");
    model.use_kernels(kernels).then(|| f(&model))
}

/// One call over every row: its outputs, or the error of the first row that failed.
enum Outcome {
    Rows(Vec<f32>, usize),
    Error(StepError),
}

fn per_row(
    rows: usize,
    width: usize,
    mut f: impl FnMut(usize, &mut [f32]) -> Result<(), StepError>,
) -> Outcome {
    let mut out = vec![0.0f32; rows * width];
    for r in 0..rows {
        if let Err(e) = f(r, &mut out[r * width..(r + 1) * width]) {
            return Outcome::Error(e);
        }
    }
    Outcome::Rows(out, width)
}

fn run(dir: &Path) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    let kernel_sets: Vec<Kernels> = Kernels::ALL.into_iter().filter(|k| k.available()).collect();
    let mut cases = Vec::new();
    let mut seed = 100;
    for dtype in DType::ALL {
        for flat in [false, true] {
            for value in [true, false] {
                seed += 1;
                let arch = RandomArch {
                    env_id: "antmaze-medium-navigate-v0",
                    obs_dim: 29,
                    action_dim: 8,
                    subgoal_dim: 10,
                    latent_dim: 16,
                    // 96 = 3 blocks of 32 inputs: the second layer is a whole-group bf16 matrix
                    // (the grouped storage of `load_into` on AVX-512), the first is not.
                    hidden: vec![96, 64],
                    value,
                    flat,
                    dtype,
                };
                let name = format!(
                    "{}-{}-{}",
                    dtype.name(),
                    if flat { "flat" } else { "hier" },
                    if value { "value" } else { "novalue" }
                );
                cases.push(case(dir, &name, &arch, seed, &kernel_sets)?);
            }
        }
    }
    let rejects = rejects(dir)?;
    let kernels: Vec<String> = kernel_sets.iter().map(|k| js(k.name())).collect();
    let manifest = format!(
        "{{\n\"best\": {},\n\"kernels\": [{}],\n\"rows\": {ROWS},\n\"cases\": [\n{}\n],\n\"rejects\": [\n{}\n]\n}}\n",
        js(Kernels::best().name()),
        kernels.join(", "),
        cases.join(",\n"),
        rejects.join(",\n")
    );
    std::fs::write(dir.join("manifest.json"), manifest)?;
    Ok(())
}

/// Writes one random blob, its inputs and every kernel set's outputs; returns its manifest entry.
fn case(
    dir: &Path,
    name: &str,
    arch: &RandomArch,
    seed: u64,
    kernel_sets: &[Kernels],
) -> Result<String, Box<dyn std::error::Error>> {
    let blob = arch.blob(seed)?;
    std::fs::write(dir.join(format!("{name}.bin")), &blob)?;
    let h = blob::parse(&blob)?.header;
    let (obs_dim, goal_dim, act, sub) = (
        h.obs_dim as usize,
        h.goal_dim as usize,
        h.action_dim as usize,
        h.subgoal_dim as usize,
    );
    let mut rng = SplitMix64(seed ^ 0x5eed);
    // Wide enough that some actions reach the bounds (the clip is part of the output).
    let obs = random_rows(&mut rng, ROWS, obs_dim, 3.0);
    let goals = random_rows(&mut rng, ROWS, goal_dim, 3.0);
    let subgoals = random_rows(&mut rng, ROWS, sub, 1.5);
    write_npy(&dir.join(format!("{name}.obs.npy")), &[ROWS, obs_dim], &obs)?;
    write_npy(
        &dir.join(format!("{name}.goals.npy")),
        &[ROWS, goal_dim],
        &goals,
    )?;
    write_npy(
        &dir.join(format!("{name}.subgoals.npy")),
        &[ROWS, sub],
        &subgoals,
    )?;
    let o = |r: usize| &obs[r * obs_dim..(r + 1) * obs_dim];
    let g = |r: usize| &goals[r * goal_dim..(r + 1) * goal_dim];
    let s = |r: usize| &subgoals[r * sub..(r + 1) * sub];

    let mut per_kernels = Vec::new();
    for &k in kernel_sets {
        let outcomes = with_model(&blob, k, |model| {
            let mut p = Policy::new(model);
            let mut replan = Policy::new(model).with_replan_every(3);
            vec![
                ("step", per_row(ROWS, act, |r, d| p.step(o(r), g(r), d))),
                // A sequence of steps on one policy that plans every 3rd step.
                (
                    "step_replan3",
                    per_row(ROWS, act, |r, d| replan.step(o(r), g(r), d)),
                ),
                (
                    "subgoal",
                    per_row(ROWS, sub, |r, d| p.subgoal(o(r), g(r), d)),
                ),
                ("action", per_row(ROWS, act, |r, d| p.action(o(r), s(r), d))),
                (
                    "value",
                    per_row(ROWS, 1, |r, d| {
                        d[0] = p.value(o(r), g(r))?;
                        Ok(())
                    }),
                ),
                (
                    "encode_goal",
                    per_row(ROWS, sub, |r, d| p.encode_goal(g(r), d)),
                ),
            ]
        })
        .expect("a kernel set this CPU runs");
        let mut calls = Vec::new();
        for (call, outcome) in outcomes {
            match outcome {
                Outcome::Rows(data, width) => {
                    let file = format!("{name}.{}.{call}.npy", k.name());
                    let shape: Vec<usize> = if call == "value" {
                        vec![ROWS]
                    } else {
                        vec![ROWS, width]
                    };
                    write_npy(&dir.join(&file), &shape, &data)?;
                    calls.push(format!("{}: {{\"file\": {}}}", js(call), js(&file)));
                }
                Outcome::Error(e) => calls.push(format!(
                    "{}: {{\"error\": {}, \"kind\": {}}}",
                    js(call),
                    js(&e.to_string()),
                    js(&variant(&e))
                )),
            }
        }
        per_kernels.push(format!("{}: {{{}}}", js(k.name()), calls.join(", ")));
    }
    Ok(format!(
        "{{\"name\": {}, \"blob\": {}, \"dtype\": {}, \"flat\": {}, \"value\": {}, \"obs\": {}, \"goals\": {}, \"subgoals\": {}, \"outputs\": {{{}}}}}",
        js(name),
        js(&format!("{name}.bin")),
        js(arch.dtype.name()),
        arch.flat,
        arch.value,
        js(&format!("{name}.obs.npy")),
        js(&format!("{name}.goals.npy")),
        js(&format!("{name}.subgoals.npy")),
        per_kernels.join(", ")
    ))
}

/// Malformed blobs whose faults lie inside the header (the prelude's are made by the tests
/// themselves from a valid blob's bytes): each with the loader's message and variant.
fn rejects(dir: &Path) -> Result<Vec<String>, Box<dyn std::error::Error>> {
    let valid = RandomArch::pointmaze_small().blob(7)?;
    let i8_valid = RandomArch {
        dtype: DType::I8,
        ..RandomArch::pointmaze_small()
    }
    .blob(7)?;
    let f16_valid = RandomArch {
        dtype: DType::F16,
        ..RandomArch::pointmaze_small()
    }
    .blob(7)?;
    std::fs::write(dir.join("valid.bin"), &valid)?;
    let edit = |base: &[u8], f: &dyn Fn(&mut Header)| -> Vec<u8> {
        let raw = blob::parse(base).expect("valid");
        let mut h = raw.header.clone();
        f(&mut h);
        assemble(&h, raw.data).expect("assemble")
    };
    // A weight-section byte poked and the CRC recomputed.
    let poke = |base: &[u8], net: usize, layer: usize, bias: bool, at: usize, bytes: &[u8]| {
        let raw = blob::parse(base).expect("valid");
        let l = &raw.header.nets[net].layers[layer];
        let t = if bias { l.bias } else { l.weight };
        let pos = raw.data_offset + t.offset as usize + at;
        let mut b = base.to_vec();
        b[pos..pos + bytes.len()].copy_from_slice(bytes);
        reseal(&mut b);
        b
    };
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("capacity", edit(&valid, &|h| h.obs_dim = 257)),
        ("dim_mismatch", edit(&valid, &|h| h.obs_dim = 3)),
        (
            "action_bounds_length",
            edit(&valid, &|h| {
                h.action_low.pop();
            }),
        ),
        ("zero_dim", edit(&valid, &|h| h.action_dim = 0)),
        (
            "duplicate_network",
            edit(&valid, &|h| {
                let n = h.nets[1].clone();
                let _ = h.nets.push(n);
            }),
        ),
        (
            "missing_network",
            edit(&valid, &|h| {
                h.nets.remove(0);
            }),
        ),
        (
            "missing_rep",
            edit(&valid, &|h| {
                h.nets.remove(2);
            }),
        ),
        (
            "tensor_size",
            edit(&valid, &|h| h.nets[1].layers[0].out_dim -= 1),
        ),
        (
            "tensor_out_of_bounds",
            edit(&valid, &|h| h.nets[0].layers[0].bias.offset = 1 << 20),
        ),
        (
            "misaligned_tensor",
            edit(&valid, &|h| h.nets[0].layers[0].weight.offset += 4),
        ),
        (
            "unsupported_dtype",
            edit(&valid, &|h| h.nets[2].layers[0].bias.dtype = DType::F16),
        ),
        (
            "i8_without_scales",
            edit(&valid, &|h| h.nets[2].layers[0].weight.dtype = DType::I8),
        ),
        (
            "scales_on_float_weight",
            edit(&valid, &|h| {
                let b = h.nets[0].layers[0].bias;
                h.nets[0].layers[0].weight_scale = Some(b);
            }),
        ),
        (
            "i8_scales_length",
            edit(&i8_valid, &|h| {
                if let Some(s) = h.nets[1].layers[1].weight_scale.as_mut() {
                    s.len -= 1;
                }
            }),
        ),
        (
            "layer_norm_on_output",
            edit(&valid, &|h| {
                let ln = h.nets[3].layers[0].layer_norm;
                if let Some(last) = h.nets[3].layers.last_mut() {
                    last.layer_norm = ln;
                }
            }),
        ),
        (
            "bad_action_bounds",
            edit(&valid, &|h| h.action_low[1] = 2.0),
        ),
        ("bad_discount", edit(&valid, &|h| h.discount = 1.5)),
        ("bad_subgoal_steps", edit(&valid, &|h| h.subgoal_steps = 0)),
        (
            "non_finite_bias",
            poke(&valid, 0, 1, true, 12, &f32::NAN.to_le_bytes()),
        ),
        (
            "non_finite_f16_weight",
            poke(&f16_valid, 1, 0, false, 14, &0x7c00u16.to_le_bytes()),
        ),
    ];
    let mut entries = Vec::new();
    for (name, b) in cases {
        let mut storage = vec![0.0f32; Model::weights_len(&b).map_err(|e| format!("{name}: {e}"))?];
        let e: LoadError = match Model::load_into(&b, &mut storage) {
            Err(e) => e,
            Ok(_) => return Err(format!("reject case {name} loads").into()),
        };
        let file = format!("reject-{name}.bin");
        std::fs::write(dir.join(&file), &b)?;
        entries.push(format!(
            "{{\"name\": {}, \"blob\": {}, \"kind\": {}, \"message\": {}}}",
            js(name),
            js(&file),
            js(&variant(&e)),
            js(&e.to_string())
        ));
    }
    Ok(entries)
}
