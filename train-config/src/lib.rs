//! `lavl-train-config`: what a training run of `lavl-train` is configured by.
//!
//! - [`Config`]: every hyperparameter, serialised as the run's effective config (the run folder's
//!   `config.json` and the checkpoint's metadata); unknown fields are refused.
//! - [`Config::defaults`] and [`Config::preset`]: OGBench's per-agent defaults and the published
//!   per-dataset settings of the LAVL repository's `impls/hyperparameters.sh` for the paper's 22
//!   [`DATASETS`] (the project's docs/lavl.md section 7 and docs/ogbench.md section 4.6).
//! - [`resolve_file`]: a TOML or JSON config file merged with command-line [`Overrides`]; every
//!   error names the field, what was expected and what was found.
//!
//! No tensor library: `lavl-train` builds on it, and so does the fuzz target of the config parser.
//!
//! ```
//! use lavl_train_config::{AgentKind, Format, Overrides, resolve_text};
//!
//! let flags = Overrides { steps: Some(1000), ..Overrides::default() };
//! let r = resolve_text(
//!     "preset = \"antmaze-medium-navigate\"\nbatch_size = 256\n",
//!     Format::Toml,
//!     &flags,
//! )
//! .unwrap();
//! assert_eq!(r.config.agent, AgentKind::Lavl);
//! assert_eq!((r.config.batch_size, r.config.steps), (256, 1000));
//! assert_eq!(r.config.discount, 0.999); // the preset's
//!
//! let err = resolve_text("batch_sise = 256", Format::Toml, &flags).unwrap_err();
//! assert!(err.to_string().starts_with("config field `batch_sise`: unknown"));
//! ```

mod config;
mod error;
mod file;
mod presets;

pub use config::{
    AgentKind, Config, Continuity, GoalMix, IQE_COMPONENT_DIM, SubgoalSpace, ValueArch, XY,
};
pub use error::{ConfigError, Result};
pub use file::{Format, Overrides, Resolved, resolve_file, resolve_text};
pub use presets::DATASETS;
