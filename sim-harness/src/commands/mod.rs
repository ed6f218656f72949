//! One module per subcommand of the `sim-harness` binary: its arguments and what it runs.

pub(crate) mod common;
pub(crate) mod curves;
pub(crate) mod envs;
pub(crate) mod eval;
pub(crate) mod generate;
pub(crate) mod replay;
pub(crate) mod values;
