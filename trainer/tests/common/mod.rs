//! Shared test helpers: npz writing, a small line dataset, the steps of a run's metrics, and a
//! plain-f64 reference MLP.
#![allow(dead_code)]

use std::path::Path;

use npyz::WriterBuilder;

/// One array to write into an npz file.
pub enum Arr<'a> {
    F32(&'a str, Vec<u64>, Vec<f32>),
    F64(&'a str, Vec<u64>, Vec<f64>),
    Bool(&'a str, Vec<u64>, Vec<bool>),
    U8(&'a str, Vec<u64>, Vec<u8>),
}

/// An empty folder of the system's temporary folder, `lavl-TAG-PID` (emptied if it exists).
pub fn fresh_dir(tag: &str) -> std::path::PathBuf {
    let root = std::env::temp_dir().join(format!("lavl-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

/// Writes a TOML config at `path` for quick runs on `data`: the pointmaze-medium preset with
/// 2 x 16 value and 1 x 16 actor networks, batch 32, plus the TOML lines `extra`.
pub fn write_small_config(path: &Path, data: &Path, extra: &str) {
    let text = format!(
        "preset = \"pointmaze-medium-navigate\"\ndataset = \"{}\"\nvalue_hidden = [16, 16]\n\
         actor_hidden = [16]\nbatch_size = 32\n{extra}",
        data.display()
    );
    std::fs::write(path, text).unwrap();
}

/// Rows per episode of [`write_line_dataset`].
pub const LINE_ROWS_PER_EPISODE: usize = 41;

/// `synthetic::point_line` written as an OGBench `.npz` (`qpos` of zeros included).
pub fn write_line_dataset(path: &Path, episodes: usize, seed: u64) {
    let d = lavl_trainer::synthetic::point_line(episodes, LINE_ROWS_PER_EPISODE, 5.0, seed);
    let rows = d.rows() as u64;
    let term = (0..d.rows())
        .map(|i| (i + 1) % LINE_ROWS_PER_EPISODE == 0)
        .collect();
    write_npz(
        path,
        vec![
            Arr::F32("observations", vec![rows, 2], d.observations),
            Arr::F32("actions", vec![rows, 2], d.actions),
            Arr::Bool("terminals", vec![rows], term),
            Arr::F32("qpos", vec![rows, 2], vec![0.0; 2 * rows as usize]),
        ],
    );
}

/// The `step` of every line of a run folder's metrics.jsonl, in file order.
pub fn logged_steps(run: &Path) -> Vec<u64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect()
}

impl Arr<'_> {
    /// The array's name in the archive.
    pub fn name(&self) -> &str {
        match self {
            Arr::F32(n, ..) | Arr::F64(n, ..) | Arr::Bool(n, ..) | Arr::U8(n, ..) => n,
        }
    }
}

pub fn write_npz(path: &Path, arrays: Vec<Arr<'_>>) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    for a in arrays {
        match a {
            Arr::F32(name, shape, data) => put(&mut npz, name, &shape, data),
            Arr::F64(name, shape, data) => put(&mut npz, name, &shape, data),
            Arr::Bool(name, shape, data) => put(&mut npz, name, &shape, data),
            Arr::U8(name, shape, data) => put(&mut npz, name, &shape, data),
        }
    }
    npz.zip_writer().finish().unwrap();
}

fn put<W: std::io::Write + std::io::Seek, T: npyz::AutoSerialize>(
    npz: &mut npyz::npz::NpzWriter<W>,
    name: &str,
    shape: &[u64],
    data: Vec<T>,
) {
    let mut w = npz
        .array::<T>(name, Default::default())
        .unwrap()
        .default_dtype()
        .shape(shape)
        .begin_nd()
        .unwrap();
    w.extend(data).unwrap();
    w.finish().unwrap();
}

/// tanh-approximate GELU.
pub fn gelu(x: f64) -> f64 {
    let c = (2.0 / std::f64::consts::PI).sqrt();
    0.5 * x * (1.0 + (c * (x + 0.044715 * x * x * x)).tanh())
}

/// A reference MLP layer in f64: weight `[in][out]`, bias, optional LN.
pub struct RefLayer {
    pub w: Vec<Vec<f64>>,
    pub b: Vec<f64>,
    pub ln: Option<(Vec<f64>, Vec<f64>)>,
}

pub fn ref_mlp(layers: &[RefLayer], x: &[f64]) -> Vec<f64> {
    let mut h = x.to_vec();
    for (l, layer) in layers.iter().enumerate() {
        let mut y = layer.b.clone();
        for (xi, row) in h.iter().zip(&layer.w) {
            for (yo, wo) in y.iter_mut().zip(row) {
                *yo += xi * wo;
            }
        }
        if l + 1 < layers.len() {
            y = y.into_iter().map(gelu).collect();
            if let Some((g, b)) = &layer.ln {
                let n = y.len() as f64;
                let mean = y.iter().sum::<f64>() / n;
                let var = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                y = y
                    .iter()
                    .enumerate()
                    .map(|(k, v)| (v - mean) / (var + 1e-6).sqrt() * g[k] + b[k])
                    .collect();
            }
        }
        h = y;
    }
    h
}

pub fn normalize(x: &[f64]) -> Vec<f64> {
    let n = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let d = (x.len() as f64).sqrt();
    x.iter().map(|v| v / n * d).collect()
}

pub fn log_prob(mean: &[f64], x: &[f64]) -> f64 {
    let d = mean.len() as f64;
    -0.5 * mean
        .iter()
        .zip(x)
        .map(|(m, v)| (v - m).powi(2))
        .sum::<f64>()
        - 0.5 * d * (2.0 * std::f64::consts::PI).ln()
}

pub fn assert_close(name: &str, got: f64, want: f64, tol: f64) {
    let scale = 1.0f64.max(want.abs());
    assert!(
        (got - want).abs() <= tol * scale,
        "{name}: got {got}, want {want} (tol {tol})"
    );
}

/// The layers of the MLP stored under `prefix` (e.g. `rep`, `train.value.psi`), read by name
/// (`{prefix}.layers.{i}.{weight,bias,ln.gamma,ln.beta}`, weights `[in, out]`).
pub fn ref_net_named(ck: &lavl_trainer::checkpoint::Checkpoint, prefix: &str) -> Vec<RefLayer> {
    let get = |layer: usize, suffix: &str| {
        ck.f32s
            .get(&format!("{prefix}.layers.{layer}.{suffix}"))
            .map(|(shape, v)| {
                (
                    shape.clone(),
                    v.iter().map(|&x| x as f64).collect::<Vec<_>>(),
                )
            })
    };
    let mut out = Vec::new();
    let mut layer = 0;
    while let Some((shape, w)) = get(layer, "weight") {
        let o = shape[1];
        let (_, b) = get(layer, "bias").expect("bias");
        let ln = get(layer, "ln.gamma").map(|(_, g)| (g, get(layer, "ln.beta").expect("beta").1));
        out.push(RefLayer {
            w: w.chunks(o).map(<[f64]>::to_vec).collect(),
            b,
            ln,
        });
        layer += 1;
    }
    assert!(!out.is_empty(), "net {prefix} missing");
    out
}

/// Union length of the intervals `[x_j, max(x_j, y_j)]`, by sorting and merging.
pub fn union_length(x: &[f64], y: &[f64]) -> f64 {
    let mut iv: Vec<(f64, f64)> = x.iter().zip(y).map(|(&a, &b)| (a, a.max(b))).collect();
    iv.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut total, mut cur) = (0.0, None::<(f64, f64)>);
    for (a, b) in iv {
        cur = match cur {
            Some((s, e)) if a <= e => Some((s, e.max(b))),
            Some((s, e)) => {
                total += e - s;
                Some((a, b))
            }
            None => Some((a, b)),
        };
    }
    total + cur.map_or(0.0, |(s, e)| e - s)
}
