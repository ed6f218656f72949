#![no_std]
#![doc = "lavl-runtime (work in progress)"]
pub mod names;
