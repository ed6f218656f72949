//! The `kind` of the Python exceptions, shared with `examples/reference.rs` (which includes this
//! file: an example cannot link the cdylib), so that the reference outputs name errors as the
//! module does.

use std::fmt::Debug;

/// The name of an error's variant: its `Debug` text up to the first non-identifier character.
pub fn variant(e: &impl Debug) -> String {
    format!("{e:?}")
        .split(|c: char| !c.is_ascii_alphanumeric())
        .next()
        .unwrap_or_default()
        .to_string()
}
