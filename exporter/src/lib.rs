//! `lavl-export`: a lavl safetensors checkpoint in, the flat model blob of `lavl-runtime` out.
//!
//! Both formats are defined once, in the runtime ([`lavl_runtime::names`] for checkpoint tensor
//! names and metadata keys, [`lavl_runtime::blob`] for the blob; `runtime/FORMAT.md` documents
//! them). This crate only maps one onto the other and refuses anything it does not understand:
//! every error names the tensor or metadata key, what was expected and what was found.
//!
//! `lavl-export` writes the blob with [`write_atomic`]: a kill leaves the previous blob or the
//! whole new one, and a full disk or a read-only folder is an error naming the file, with the
//! previous blob intact (tests/crash.rs).
//!
//! ```no_run
//! let checkpoint = std::fs::read("runs/alm/checkpoint.safetensors")?;
//! let export = lavl_exporter::export(&checkpoint, &lavl_exporter::ExportOptions::default())?;
//! lavl_exporter::write_atomic("antmaze.bin".as_ref(), &export.blob)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

use lavl_runtime::blob::write::{BlobWriter, LayerF32, WriteError};
use lavl_runtime::blob::{self, Activation, DType, Header, Provenance};
use lavl_runtime::names::{
    CHECKPOINT_VERSION, Net, Param, TARGET_PREFIX, TRAIN_PREFIX, TensorName, meta, obs_norm,
};
use lavl_runtime::{LoadError, Model, PolicyKind};
use safetensors::{Dtype, SafeTensors};

/// What to put into the blob besides the policy networks.
#[derive(Clone, Copy, Debug)]
pub struct ExportOptions {
    /// Include `rep`, `value_state` and `value_goal`, so that the runtime can compute
    /// `encode_goal` and the LAN value. Acting needs neither.
    pub with_value: bool,
    /// How weight matrices are stored (biases, LayerNorm parameters and int8 scales stay f32):
    /// `F32` (exact), `F16`/`BF16` (half the bytes) or `I8` (symmetric per output row).
    pub dtype: DType,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            with_value: false,
            dtype: DType::F32,
        }
    }
}

/// Why a checkpoint could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The bytes are not a safetensors file.
    #[error("not a valid safetensors file: {0}")]
    Safetensors(String),
    /// A required metadata key is absent.
    #[error("metadata `{key}`: missing, expected {expected}")]
    MissingMetadata {
        /// The key.
        key: &'static str,
        /// What it should hold.
        expected: &'static str,
    },
    /// A metadata value does not parse or is out of range.
    #[error("metadata `{key}`: expected {expected}, found `{found}`")]
    BadMetadata {
        /// The key.
        key: &'static str,
        /// What it should hold.
        expected: String,
        /// What it holds.
        found: String,
    },
    /// A tensor name outside the naming convention (and not under `target.` / `train.`).
    #[error(
        "tensor `{name}`: not a lavl checkpoint name; expected `{{net}}.layers.{{i}}.{{weight|bias|ln.gamma|ln.beta}}` \
         with net one of high_actor, low_actor, actor, rep, value_state, value_goal, `obs_norm.mean`/`obs_norm.std`, \
         or a `target.`/`train.` prefix (runtime/FORMAT.md)"
    )]
    UnknownTensor {
        /// The name.
        name: String,
    },
    /// A tensor of another dtype than F32.
    #[error("tensor `{name}`: expected dtype F32, found {found}")]
    Dtype {
        /// The name.
        name: String,
        /// Its dtype.
        found: String,
    },
    /// A tensor of the wrong shape.
    #[error("tensor `{name}`: expected shape {expected}, found {found:?}")]
    Shape {
        /// The name.
        name: String,
        /// The expected shape, e.g. `[58, 512]`.
        expected: String,
        /// Its shape.
        found: Vec<usize>,
    },
    /// A tensor the network needs is absent.
    #[error("tensor `{name}`: missing ({why})")]
    MissingTensor {
        /// The name.
        name: String,
        /// Why it is needed.
        why: &'static str,
    },
    /// A NaN or infinite parameter.
    #[error("tensor `{name}`: element {index} is {value}, expected a finite number")]
    NonFinite {
        /// The name.
        name: String,
        /// Flat index of the first bad element.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// A network whose layers do not fit together.
    #[error("network `{net}`: {why}")]
    Network {
        /// The network.
        net: Net,
        /// What is wrong.
        why: String,
    },
    /// The observation standardisation is incomplete or out of range.
    #[error("tensor `{name}`: {why}")]
    ObsNorm {
        /// The tensor.
        name: &'static str,
        /// What is wrong.
        why: String,
    },
    /// The blob could not be laid out (over a capacity of the format).
    #[error("blob layout: {0}")]
    Write(#[from] WriteError),
    /// The blob given to [`convert`] does not load.
    #[error("the source blob is rejected: {0}")]
    Source(LoadError),
    /// [`convert`] re-encodes f32 weights only: requantising reduced-precision weights would
    /// add a second rounding.
    #[error(
        "{net} layer {layer} weight: expected F32 in the source blob, found {found:?} (convert the f32 export)"
    )]
    SourceDtype {
        /// The network.
        net: Net,
        /// The layer.
        layer: usize,
        /// The weight's dtype.
        found: DType,
    },
    /// The runtime's loader refuses the result (a check the exporter does not repeat).
    #[error("lavl-runtime rejects the exported blob: {0}")]
    Rejected(LoadError),
}

/// A finished export.
#[derive(Clone, Debug)]
pub struct Export {
    /// The blob.
    pub blob: Vec<u8>,
    /// Networks written, in blob order.
    pub nets: Vec<Net>,
    /// Networks present in the checkpoint but left out (value networks without `with_value`).
    pub left_out: Vec<Net>,
    /// Tensors under `target.` / `train.`, which never go into a blob.
    pub training_only: usize,
}

/// One tensor read from the checkpoint, as f32.
struct Tensor {
    name: String,
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// weight, bias, ln.gamma, ln.beta (the order of [`Param::ALL`]).
#[derive(Default)]
struct LayerTensors {
    params: [Option<Tensor>; 4],
}

/// A layer ready for [`BlobWriter`]: weight row-major `[out][in]`.
struct OwnedLayer {
    weight: Vec<f32>,
    bias: Vec<f32>,
    layer_norm: Option<(Vec<f32>, Vec<f32>)>,
}

const VALUE_NETS: [Net; 3] = [Net::Rep, Net::ValueState, Net::ValueGoal];

/// Converts checkpoint bytes (safetensors) into a validated blob.
pub fn export(checkpoint: &[u8], opts: &ExportOptions) -> Result<Export, ExportError> {
    let st = SafeTensors::deserialize(checkpoint)
        .map_err(|e| ExportError::Safetensors(e.to_string()))?;
    let (_, metadata) = SafeTensors::read_metadata(checkpoint)
        .map_err(|e| ExportError::Safetensors(e.to_string()))?;
    let empty = HashMap::new();
    let md = Metadata(metadata.metadata().as_ref().unwrap_or(&empty));

    let version = md.required(meta::CHECKPOINT, "the checkpoint naming version")?;
    if version != CHECKPOINT_VERSION {
        return Err(ExportError::BadMetadata {
            key: meta::CHECKPOINT,
            expected: format!("`{CHECKPOINT_VERSION}`"),
            found: version.to_string(),
        });
    }

    let mut layers: BTreeMap<Net, BTreeMap<usize, LayerTensors>> = BTreeMap::new();
    let mut norm: [Option<Tensor>; 2] = [None, None];
    let mut training_only = 0;
    for (name, view) in st.tensors() {
        if name.starts_with(TARGET_PREFIX) || name.starts_with(TRAIN_PREFIX) {
            training_only += 1;
            continue;
        }
        let norm_slot = [obs_norm::MEAN, obs_norm::STD]
            .iter()
            .position(|n| *n == name);
        let parsed = match norm_slot {
            Some(_) => None,
            None => Some(
                TensorName::parse(&name)
                    .ok_or_else(|| ExportError::UnknownTensor { name: name.clone() })?,
            ),
        };
        if view.dtype() != Dtype::F32 {
            return Err(ExportError::Dtype {
                name,
                found: format!("{:?}", view.dtype()),
            });
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ExportError::NonFinite { name, index, value });
        }
        let Some(parsed) = parsed else {
            norm[norm_slot.expect("a norm tensor")] = Some(Tensor {
                name,
                shape: view.shape().to_vec(),
                values,
            });
            continue;
        };
        // Param::ALL is what checkpoints may hold, in the order of `LayerTensors::params`.
        let Some(slot) = Param::ALL.iter().position(|&p| p == parsed.param) else {
            return Err(ExportError::UnknownTensor { name });
        };
        let tensor = Tensor {
            name,
            shape: view.shape().to_vec(),
            values,
        };
        layers
            .entry(parsed.net)
            .or_default()
            .entry(parsed.layer)
            .or_default()
            .params[slot] = Some(tensor);
    }

    let mut selected: Vec<Net> = Vec::new();
    let mut left_out = Vec::new();
    for net in Net::ALL {
        let present = layers.contains_key(&net);
        if VALUE_NETS.contains(&net) && !opts.with_value {
            if present {
                left_out.push(net);
            }
        } else if present {
            selected.push(net);
        } else if VALUE_NETS.contains(&net) {
            return Err(ExportError::MissingTensor {
                name: TensorName {
                    net,
                    layer: 0,
                    param: Param::Weight,
                }
                .to_string(),
                why: "--with-value asks for the LAN value networks rep, value_state and value_goal",
            });
        }
    }

    let header = header_from_metadata(&md, opts.with_value)?;
    let norm = obs_norm_of(norm, header.obs_dim as usize)?;
    let mut writer = BlobWriter::new(header.clone()).with_dtype(opts.dtype);
    for &net in &selected {
        let (input_dim, output_dim) = header.net_io(net);
        let mut owned = net_layers(net, &layers[&net], input_dim, output_dim)?;
        if let Some((mean, std)) = &norm {
            let (obs, goal) = (header.obs_dim as usize, header.goal_dim as usize);
            // Which input columns are observation or goal coordinates (and of which index).
            let columns: Vec<(usize, usize)> = match net {
                Net::HighActor | Net::Actor => (0..obs)
                    .map(|j| (j, j))
                    .chain((0..goal).map(|j| (obs + j, j)))
                    .collect(),
                Net::LowActor | Net::ValueState => (0..obs).map(|j| (j, j)).collect(),
                Net::Rep => (0..goal).map(|j| (j, j)).collect(),
                Net::ValueGoal => Vec::new(),
            };
            fold_standardisation(&mut owned[0], input_dim, &columns, mean, std);
        }
        let refs: Vec<LayerF32<'_>> = owned
            .iter()
            .map(|l| LayerF32 {
                weight: &l.weight,
                bias: &l.bias,
                layer_norm: l
                    .layer_norm
                    .as_ref()
                    .map(|(g, b)| (g.as_slice(), b.as_slice())),
            })
            .collect();
        writer.add_net(net, input_dim, &refs)?;
    }
    let blob = writer.finish()?;
    // The runtime has the last word: what it would refuse is never written.
    validate(&blob).map_err(ExportError::Rejected)?;
    Ok(Export {
        blob,
        nets: selected,
        left_out,
        training_only,
    })
}

/// Re-encodes the weight matrices of an f32 blob as `dtype`, keeping everything else (header,
/// networks, biases, LayerNorm parameters, provenance): the same blob that exporting the
/// blob's checkpoint with `dtype` gives, for when only the blob is at hand.
pub fn convert(source: &[u8], dtype: DType) -> Result<Vec<u8>, ExportError> {
    validate(source).map_err(ExportError::Source)?;
    let raw = blob::parse(source).map_err(ExportError::Source)?;
    // `validate` checked every tensor's bounds, alignment and dtype, so these reads succeed.
    let f32s = |t: &blob::TensorRef| -> Vec<f32> {
        let at = t.offset as usize;
        raw.data[at..at + 4 * t.len as usize]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    let mut writer = BlobWriter::new(raw.header.clone()).with_dtype(dtype);
    for spec in &raw.header.nets {
        let mut owned = Vec::new();
        for (layer, l) in spec.layers.iter().enumerate() {
            if l.weight.dtype != DType::F32 {
                return Err(ExportError::SourceDtype {
                    net: spec.net,
                    layer,
                    found: l.weight.dtype,
                });
            }
            owned.push(OwnedLayer {
                weight: f32s(&l.weight),
                bias: f32s(&l.bias),
                layer_norm: l.layer_norm.map(|ln| (f32s(&ln.gamma), f32s(&ln.beta))),
            });
        }
        let layers: Vec<LayerF32<'_>> = owned
            .iter()
            .map(|l| LayerF32 {
                weight: &l.weight,
                bias: &l.bias,
                layer_norm: l.layer_norm.as_ref().map(|(g, b)| (&g[..], &b[..])),
            })
            .collect();
        writer.add_net(spec.net, spec.input_dim as usize, &layers)?;
    }
    let blob = writer.finish()?;
    validate(&blob).map_err(ExportError::Rejected)?;
    Ok(blob)
}

/// Means and scales of the observation standardisation, `obs_dim` each.
type Standardisation = (Vec<f32>, Vec<f32>);

/// The checkpoint's observation standardisation: both tensors `[obs_dim]`, scales positive, or
/// neither.
fn obs_norm_of(
    norm: [Option<Tensor>; 2],
    obs_dim: usize,
) -> Result<Option<Standardisation>, ExportError> {
    let [mean, std] = norm;
    let (mean, std) = match (mean, std) {
        (None, None) => return Ok(None),
        (Some(m), Some(s)) => (m, s),
        (m, _) => {
            let (name, other) = if m.is_some() {
                (obs_norm::STD, obs_norm::MEAN)
            } else {
                (obs_norm::MEAN, obs_norm::STD)
            };
            return Err(ExportError::ObsNorm {
                name,
                why: format!("missing, expected beside `{other}` (they come in pairs)"),
            });
        }
    };
    for t in [&mean, &std] {
        if t.shape != [obs_dim] {
            return Err(ExportError::Shape {
                name: t.name.clone(),
                expected: format!("[{obs_dim}] (obs_dim)"),
                found: t.shape.clone(),
            });
        }
    }
    if let Some((i, v)) = std.values.iter().enumerate().find(|(_, v)| **v <= 0.0) {
        return Err(ExportError::ObsNorm {
            name: obs_norm::STD,
            why: format!("element {i} is {v}, expected a positive scale"),
        });
    }
    Ok(Some((mean.values, std.values)))
}

/// Folds `x' = (x - mean) / std` of the input columns `columns` (column, coordinate) into a first
/// layer (weight row-major `[out][in]`): `W'[o][c] = W[o][c] / std`, `b'[o] = b[o] - sum_c
/// W[o][c] mean / std`, in f64.
fn fold_standardisation(
    layer: &mut OwnedLayer,
    in_dim: usize,
    columns: &[(usize, usize)],
    mean: &[f32],
    std: &[f32],
) {
    for (row, b) in layer.weight.chunks_exact_mut(in_dim).zip(&mut layer.bias) {
        let mut shift = 0.0f64;
        for &(c, j) in columns {
            let w = row[c] as f64 / std[j] as f64;
            shift += w * mean[j] as f64;
            row[c] = w as f32;
        }
        *b = (*b as f64 - shift) as f32;
    }
}

/// Loads a blob the way a controller would (into owned, aligned storage).
pub fn validate(blob: &[u8]) -> Result<(), LoadError> {
    let mut storage = vec![0.0f32; Model::weights_len(blob)?];
    Model::load_into(blob, &mut storage).map(|_| ())
}

/// Checks the layers of one network and transposes its weights to the blob's `[out][in]`.
fn net_layers(
    net: Net,
    layers: &BTreeMap<usize, LayerTensors>,
    input_dim: usize,
    output_dim: usize,
) -> Result<Vec<OwnedLayer>, ExportError> {
    let name = |layer, param| TensorName { net, layer, param }.to_string();
    let count = layers.keys().next_back().map_or(0, |&last| last + 1);
    if let Some(gap) = (0..count).find(|i| !layers.contains_key(i)) {
        return Err(ExportError::MissingTensor {
            name: name(gap, Param::Weight),
            why: "layer indices must be contiguous from 0",
        });
    }
    let mut out_layers = Vec::with_capacity(count);
    let mut in_dim = input_dim;
    let mut hidden_ln = Vec::new();
    for (i, lt) in layers.values().enumerate() {
        let last = i + 1 == count;
        let [weight, bias, gamma, beta] = &lt.params;
        let weight = weight.as_ref().ok_or_else(|| ExportError::MissingTensor {
            name: name(i, Param::Weight),
            why: "every layer has a weight",
        })?;
        let out = match weight.shape[..] {
            [rows, cols] if rows == in_dim && (!last || cols == output_dim) => cols,
            _ => {
                let out = if last {
                    output_dim.to_string()
                } else {
                    "width".into()
                };
                return Err(ExportError::Shape {
                    name: weight.name.clone(),
                    expected: format!("[{in_dim}, {out}] ([in, out])"),
                    found: weight.shape.clone(),
                });
            }
        };
        if out == 0 {
            return Err(ExportError::Shape {
                name: weight.name.clone(),
                expected: format!("[{in_dim}, at least 1]"),
                found: weight.shape.clone(),
            });
        }
        let vector = |t: &Option<Tensor>, param: Param, why| -> Result<Vec<f32>, ExportError> {
            let t = t.as_ref().ok_or_else(|| ExportError::MissingTensor {
                name: name(i, param),
                why,
            })?;
            if t.shape != [out] {
                return Err(ExportError::Shape {
                    name: t.name.clone(),
                    expected: format!("[{out}]"),
                    found: t.shape.clone(),
                });
            }
            Ok(t.values.clone())
        };
        let bias = vector(bias, Param::Bias, "every layer has a bias")?;
        let layer_norm = match (gamma, beta) {
            (None, None) => None,
            _ => Some((
                vector(gamma, Param::LnGamma, "ln.gamma and ln.beta come in pairs")?,
                vector(beta, Param::LnBeta, "ln.gamma and ln.beta come in pairs")?,
            )),
        };
        if last && layer_norm.is_some() {
            return Err(ExportError::Network {
                net,
                why: format!("the output layer {i} has a LayerNorm; only hidden layers may"),
            });
        }
        if !last {
            hidden_ln.push(layer_norm.is_some());
        }
        // [in, out] -> row-major [out][in].
        let mut transposed = vec![0.0f32; in_dim * out];
        for (r, row) in weight.values.chunks_exact(out).enumerate() {
            for (c, &v) in row.iter().enumerate() {
                transposed[c * in_dim + r] = v;
            }
        }
        out_layers.push(OwnedLayer {
            weight: transposed,
            bias,
            layer_norm,
        });
        in_dim = out;
    }
    if hidden_ln.iter().any(|&h| h) && !hidden_ln.iter().all(|&h| h) {
        let with: Vec<String> = (0..hidden_ln.len())
            .filter(|&i| hidden_ln[i])
            .map(|i| i.to_string())
            .collect();
        return Err(ExportError::Network {
            net,
            why: format!(
                "LayerNorm on hidden layers {} but not on all {} hidden layers",
                with.join(", "),
                hidden_ln.len()
            ),
        });
    }
    Ok(out_layers)
}

/// The checkpoint's `__metadata__`.
struct Metadata<'m>(&'m HashMap<String, String>);

impl Metadata<'_> {
    fn optional(&self, key: &'static str) -> Option<&str> {
        self.0.get(key).map(String::as_str)
    }

    fn required(&self, key: &'static str, expected: &'static str) -> Result<&str, ExportError> {
        self.optional(key)
            .ok_or(ExportError::MissingMetadata { key, expected })
    }

    fn parse<T: std::str::FromStr>(
        &self,
        key: &'static str,
        expected: &'static str,
    ) -> Result<T, ExportError> {
        let raw = self.required(key, expected)?;
        raw.trim().parse().map_err(|_| ExportError::BadMetadata {
            key,
            expected: expected.into(),
            found: raw.into(),
        })
    }

    fn dim(&self, key: &'static str, required: bool) -> Result<u16, ExportError> {
        if !required && self.optional(key).is_none() {
            return Ok(0);
        }
        let d: usize = self.parse(key, "a dimension (integer)")?;
        if d == 0 || d > blob::MAX_DIM {
            return Err(ExportError::BadMetadata {
                key,
                expected: format!("a dimension in 1..={}", blob::MAX_DIM),
                found: d.to_string(),
            });
        }
        Ok(d as u16)
    }

    /// One number for every dimension, or a comma-separated list of `dim` numbers
    /// ([`meta::parse_bounds`], the one parser of this format).
    fn bounds(
        &self,
        key: &'static str,
        dim: usize,
    ) -> Result<heapless::Vec<f32, { blob::MAX_ACTION_DIM }>, ExportError> {
        let raw = self.required(key, "one number or a comma-separated list")?;
        meta::parse_bounds(raw, dim).map_err(|e| ExportError::BadMetadata {
            key,
            expected: match e {
                meta::BoundsError::NotANumber => "numbers separated by commas".into(),
                meta::BoundsError::Count { found } => {
                    format!("1 or {dim} numbers (action_dim), got {found}")
                }
            },
            found: raw.into(),
        })
    }
}

/// Copies a metadata string into the header's fixed-capacity string.
fn to_fixed<const N: usize>(
    key: &'static str,
    value: &str,
) -> Result<heapless::String<N>, ExportError> {
    value.try_into().map_err(|_| ExportError::BadMetadata {
        key,
        expected: format!("at most {N} bytes"),
        found: value.into(),
    })
}

fn header_from_metadata(md: &Metadata<'_>, with_value: bool) -> Result<Header, ExportError> {
    let activation = md.required(meta::ACTIVATION, "`gelu_tanh`")?;
    if activation != meta::ACTIVATION_GELU_TANH {
        return Err(ExportError::BadMetadata {
            key: meta::ACTIVATION,
            expected: format!("`{}`", meta::ACTIVATION_GELU_TANH),
            found: activation.into(),
        });
    }
    let action_dim = md.dim(meta::ACTION_DIM, true)?;
    let discount: f32 = md.parse(meta::DISCOUNT, "a number in (0, 1]")?;
    if !(discount > 0.0 && discount <= 1.0) {
        return Err(ExportError::BadMetadata {
            key: meta::DISCOUNT,
            expected: "a number in (0, 1]".into(),
            found: discount.to_string(),
        });
    }
    Ok(Header {
        env_id: to_fixed(
            meta::ENV_ID,
            md.required(meta::ENV_ID, "an OGBench environment id")?,
        )?,
        obs_dim: md.dim(meta::OBS_DIM, true)?,
        goal_dim: md.dim(meta::GOAL_DIM, true)?,
        action_dim,
        subgoal_dim: md.dim(meta::SUBGOAL_DIM, false)?,
        latent_dim: if with_value {
            md.dim(meta::LATENT_DIM, true)?
        } else {
            0
        },
        subgoal_steps: md.parse(meta::SUBGOAL_STEPS, "a positive integer")?,
        discount,
        activation: Activation::GeluTanh,
        action_low: md.bounds(meta::ACTION_LOW, action_dim as usize)?,
        action_high: md.bounds(meta::ACTION_HIGH, action_dim as usize)?,
        provenance: Provenance {
            agent: to_fixed(
                meta::AGENT,
                md.required(meta::AGENT, "the agent's name (e.g. lavl, hiql, gciql)")?,
            )?,
            dataset: to_fixed(
                meta::DATASET,
                md.required(meta::DATASET, "the dataset name")?,
            )?,
            train_steps: md.parse(meta::TRAIN_STEPS, "an integer")?,
            trainer_revision: to_fixed(
                meta::TRAINER_REVISION,
                md.required(meta::TRAINER_REVISION, "the trainer's revision")?,
            )?,
        },
        nets: heapless::Vec::new(),
    })
}

/// A human-readable description of a blob, or the loader's reason for rejecting it.
pub fn inspect(blob: &[u8]) -> Result<String, LoadError> {
    // Loading validates everything; the framing is parsed again only for its offsets.
    let mut storage = vec![0.0f32; Model::weights_len(blob)?];
    let model = Model::load_into(blob, &mut storage)?;
    let raw = blob::parse(blob)?;
    let h = &raw.header;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "lavl model blob, format version {}, {} bytes (header {} bytes, weights {} bytes)",
        blob::VERSION,
        blob.len(),
        raw.data_offset - blob::PRELUDE_LEN,
        raw.data.len()
    );
    let _ = writeln!(s, "crc32           {:#010x} (valid)", raw.crc);
    let _ = writeln!(s, "env_id          {}", h.env_id);
    let kind = match model.kind() {
        PolicyKind::Hierarchical => "hierarchical (high_actor -> subgoal -> low_actor)",
        PolicyKind::Flat => "flat (actor)",
    };
    let _ = writeln!(s, "policy          {kind}");
    let _ = writeln!(
        s,
        "dims            obs {}, goal {}, action {}, subgoal {}, latent {}",
        h.obs_dim, h.goal_dim, h.action_dim, h.subgoal_dim, h.latent_dim
    );
    let _ = writeln!(
        s,
        "training        subgoal_steps {}, discount {}, activation gelu_tanh (tanh-approximate)",
        h.subgoal_steps, h.discount
    );
    let _ = writeln!(s, "action_low      {}", list(&h.action_low));
    let _ = writeln!(s, "action_high     {}", list(&h.action_high));
    let p = &h.provenance;
    let _ = writeln!(
        s,
        "provenance      agent {}, dataset {}, train_steps {}, trainer_revision {}",
        p.agent, p.dataset, p.train_steps, p.trainer_revision
    );
    let _ = writeln!(
        s,
        "value           {}",
        if model.has(Net::ValueState) {
            "LAN value networks present (encode_goal, value)"
        } else {
            "absent (exported without --with-value)"
        }
    );
    let _ = writeln!(s, "networks:");
    for spec in h.nets.iter() {
        let mut widths = vec![spec.input_dim.to_string()];
        widths.extend(spec.layers.iter().map(|l| l.out_dim.to_string()));
        let params: u64 = spec
            .layers
            .iter()
            .map(|l| {
                let ln = l
                    .layer_norm
                    .as_ref()
                    .map_or(0, |n| n.gamma.len + n.beta.len);
                (l.weight.len + l.bias.len + ln) as u64
            })
            .sum();
        let dtype = spec.layers.first().map_or("-".to_string(), |l| {
            format!("{:?}", l.weight.dtype).to_lowercase()
        });
        let ln = spec
            .layers
            .iter()
            .filter(|l| l.layer_norm.is_some())
            .count();
        let _ = writeln!(
            s,
            "  {:<12} {:<28} {dtype:<4} layer_norm {}/{} layers  {params} params",
            spec.net.to_string(),
            widths.join(" -> "),
            ln,
            spec.layers.len(),
        );
    }
    let _ = write!(
        s,
        "per-step parameters read by step(): {} ({} bytes)",
        model.step_params(),
        model.step_bytes()
    );
    Ok(s)
}

fn list(v: &[f32]) -> String {
    if v.windows(2).all(|w| w[0] == w[1]) && !v.is_empty() {
        format!("{} (all {} dims)", v[0], v.len())
    } else {
        let items: Vec<String> = v.iter().map(f32::to_string).collect();
        format!("[{}]", items.join(", "))
    }
}

/// Writes `bytes` to `path` so that a reader never sees a partial file (the project's one atomic
/// write, `lavl_datafiles::write_atomic`).
pub use lavl_datafiles::write_atomic;
