//! A config file (TOML or JSON) merged with the command line's flags: the effective config of a
//! run. Order: the agent's defaults, or the preset's settings when one is named (by flag or file),
//! then the file's fields, then the flags.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::config::{AgentKind, Config, Continuity, ValueArch};
use crate::error::{ConfigError, Result};

/// The syntax of a config file's text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// TOML (files ending in `.toml`).
    Toml,
    /// JSON (any other file).
    Json,
}

impl Format {
    /// The format a file's name implies.
    pub fn of_path(path: &Path) -> Format {
        if path.extension().is_some_and(|e| e == "toml") {
            Format::Toml
        } else {
            Format::Json
        }
    }
}

/// What the command line sets; each `Some` (or `true`) wins over the file.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    /// `--agent` (default: the file's `agent`, else lavl).
    pub agent: Option<AgentKind>,
    /// `--preset`.
    pub preset: Option<String>,
    /// `--minimal-tuning`.
    pub minimal_tuning: bool,
    /// `--dataset`.
    pub dataset: Option<PathBuf>,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// `--steps`.
    pub steps: Option<u64>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--batch-size`.
    pub batch_size: Option<usize>,
    /// `--lr`.
    pub lr: Option<f64>,
    /// `--continuity`.
    pub continuity: Option<Continuity>,
    /// `--value-arch`.
    pub value_arch: Option<ValueArch>,
    /// `--log-interval`.
    pub log_interval: Option<u64>,
    /// `--checkpoint-interval`.
    pub checkpoint_interval: Option<u64>,
}

/// The effective config and the paths a file or the flags named.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// Every hyperparameter (not yet range-checked: see [`Config::validate`]).
    pub config: Config,
    /// The dataset, from `--dataset` or the file's `dataset`.
    pub dataset: Option<PathBuf>,
    /// The run folder, from `--out` or the file's `out`.
    pub out: Option<PathBuf>,
}

/// Reads the config file at `path` (if any) and merges it with `flags`.
pub fn resolve_file(path: Option<&Path>, flags: &Overrides) -> Result<Resolved> {
    match path {
        None => resolve_fields(Map::new(), flags, Path::new("")),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| ConfigError::Io {
                path: p.to_path_buf(),
                source,
            })?;
            let fields = parse(&text, Format::of_path(p), p)?;
            resolve_fields(fields, flags, p)
        }
    }
}

/// [`resolve_file`] on a file's text (errors name the file `(text)`).
pub fn resolve_text(text: &str, format: Format, flags: &Overrides) -> Result<Resolved> {
    let path = Path::new("(text)");
    resolve_fields(parse(text, format, path)?, flags, path)
}

fn parse(text: &str, format: Format, path: &Path) -> Result<Map<String, Value>> {
    let syntax = |message: String| ConfigError::Syntax {
        path: path.to_path_buf(),
        message,
    };
    let value: Value = match format {
        Format::Toml => toml::from_str(text).map_err(|e| syntax(format!("TOML: {e}")))?,
        Format::Json => serde_json::from_str(text).map_err(|e| syntax(format!("JSON: {e}")))?,
    };
    match value {
        Value::Object(m) => Ok(m),
        other => Err(syntax(format!(
            "expected a table (object) at the top level, found {}",
            short(&other)
        ))),
    }
}

/// A value as the errors show it: at most 80 characters.
fn short(v: &Value) -> String {
    let s = v.to_string();
    match s.char_indices().nth(80) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s,
    }
}

fn take_string(m: &mut Map<String, Value>, key: &str) -> Result<Option<String>> {
    match m.remove(key) {
        None => Ok(None),
        Some(Value::String(s)) => Ok(Some(s)),
        Some(other) => Err(ConfigError::field(key, "a string", short(&other))),
    }
}

fn resolve_fields(
    mut file: Map<String, Value>,
    flags: &Overrides,
    path: &Path,
) -> Result<Resolved> {
    let preset = match take_string(&mut file, "preset")? {
        _ if flags.preset.is_some() => flags.preset.clone(),
        p => p,
    };
    let minimal = match file.remove("minimal_tuning") {
        None => false,
        Some(Value::Bool(b)) => b,
        Some(other) => {
            return Err(ConfigError::field(
                "minimal_tuning",
                "true or false",
                short(&other),
            ));
        }
    } || flags.minimal_tuning;
    let dataset = take_string(&mut file, "dataset")?.map(PathBuf::from);
    let out = take_string(&mut file, "out")?.map(PathBuf::from);
    let file_agent = match file.get("agent") {
        None => None,
        Some(v) => Some(
            serde_json::from_value::<AgentKind>(v.clone())
                .map_err(|_| ConfigError::field("agent", AgentKind::names(), short(v)))?,
        ),
    };
    let agent = flags.agent.or(file_agent).unwrap_or(AgentKind::Lavl);
    let base = match &preset {
        Some(p) => Config::preset(agent, p, minimal)?,
        None => Config::defaults(agent),
    };
    let Value::Object(defaults) = serde_json::to_value(&base).expect("a Config serialises") else {
        unreachable!("a Config serialises to an object")
    };
    let mut merged = defaults.clone();
    for (k, v) in &file {
        if !defaults.contains_key(k) {
            return Err(ConfigError::Unknown {
                field: k.clone(),
                known: defaults.keys().cloned().collect::<Vec<_>>().join(", "),
            });
        }
        merged.insert(k.clone(), v.clone());
    }
    let mut c: Config = match serde_json::from_value(Value::Object(merged)) {
        Ok(c) => c,
        Err(e) => return Err(name_the_refused_field(&file, &defaults, e, path)),
    };
    c.agent = agent;
    let f = flags;
    set(&mut c.steps, f.steps);
    set(&mut c.seed, f.seed);
    set(&mut c.batch_size, f.batch_size);
    set(&mut c.lr, f.lr);
    set(&mut c.continuity, f.continuity);
    set(&mut c.value_arch, f.value_arch);
    set(&mut c.log_interval, f.log_interval);
    set(&mut c.checkpoint_interval, f.checkpoint_interval);
    Ok(Resolved {
        config: c,
        dataset: f.dataset.clone().or(dataset),
        out: f.out.clone().or(out),
    })
}

fn set<T>(field: &mut T, flag: Option<T>) {
    if let Some(v) = flag {
        *field = v;
    }
}

/// serde's error names no field of a flattened map: the first of the file's fields that the
/// defaults refuse on its own is the one to name.
fn name_the_refused_field(
    file: &Map<String, Value>,
    defaults: &Map<String, Value>,
    whole: serde_json::Error,
    path: &Path,
) -> ConfigError {
    for (k, v) in file {
        let mut one = defaults.clone();
        one.insert(k.clone(), v.clone());
        if let Err(e) = serde_json::from_value::<Config>(Value::Object(one)) {
            return ConfigError::field(
                k.as_str(),
                format!("a value like {} (the default's)", short(&defaults[k])),
                format!("{} ({e})", short(v)),
            );
        }
    }
    ConfigError::Syntax {
        path: path.to_path_buf(),
        message: whole.to_string(),
    }
}
